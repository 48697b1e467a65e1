"""The LNG cases: probe layout, presets, Froude scaling, sea-state generator, motion input."""

import math

import numpy as np
import pytest

from solver.case import CaseError
from solver.compressibility import limits
from solver.estimate import PAPER_TABLE2, estimate
from solver.library import load_case
from solver.motion import MotionError, motion_from_case
from solver.scaling import Froude
from solver.seastate import synthesize

GROUPS = {"BHD": 8, "LC": 15, "SW": 9, "T": 5, "UC": 3}


def test_probe_layout_has_the_40_probes_on_walls_with_inward_normals():
    """40 names; every probe within 1e-9 m of a wall plane; its normal is that plane's inward
    normal (so it points into the fluid): 5 mm along it the point is inside, 5 mm from its wall."""
    case = load_case("lng-iw")
    names = [p.name for p in case.probes]
    assert len(names) == 40 and len(set(names)) == 40
    for g, n in GROUPS.items():
        assert [x for x in names if x.split()[0] == g] == [f"{g} P{k}" for k in range(1, n + 1)]
    tank = case.tank_geometry()
    for p in case.probes:
        r = np.array(p.position)
        n = np.array(p.normal)
        s = tank.signed(r[None])[0]
        k = int(np.argmin(np.abs(s)))
        assert abs(s[k]) < 1e-9, p.name
        assert tank.outside(r[None])[0] <= 1e-9, p.name
        own = [w for w in np.flatnonzero(np.abs(s) < 1e-9) if np.allclose(n, tank.normals[w], atol=1e-6)]
        assert own, p.name
        inside = r + 0.005 * n
        assert tank.outside(inside[None])[0] <= 1e-12 and tank.signed(inside[None])[0][own[0]] > 0.004, p.name


def test_paper_facts_about_probe_heights():
    lam = 50.0
    z = {p.name: p.position[2] * lam for p in load_case("lng-iw").probes}
    x = {p.name: p.position[0] * lam for p in load_case("lng-iw").probes}
    assert z["LC P6"] == pytest.approx(6.22, abs=0.01)
    for n in ("LC P5", "LC P10", "LC P15"):
        assert z[n] == pytest.approx(12.44 + 1.6, abs=0.01)
    for n in ("SW P3", "SW P6", "SW P9"):
        assert z[n] == pytest.approx(18.66 + 0.55, abs=0.01)
    for n in ("UC P1", "UC P2", "UC P3"):
        assert z[n] == pytest.approx(18.66 + 0.88, abs=0.01)
    assert [x["T P2"], x["T P3"], x["T P4"]] == pytest.approx([0.0, 4.93, 9.86])


def test_2d_section_keeps_the_probes_on_it():
    names = [p.name for p in load_case("lng-sw-2d").probes]
    assert names == [f"LC P{k}" for k in range(6, 11)] + ["SW P4", "SW P5", "SW P6", "T P3", "UC P2"]


#: the paper's h/dr (sec. 4.4); the presets run the 3D default, Table 2's dt follows from these
PAPER_H_OVER_DR = {"lng-sw": 1.05, "lng-iw": 1.05, "lng-dw": 1.1}


@pytest.mark.parametrize("name", sorted(PAPER_TABLE2))
def test_presets_near_the_papers_table_2(name):
    """Particle counts within 5% and, at the paper's h/dr (the count does not depend on it), dt within
    0.5% of Table 2 (ship scale)."""
    e = estimate(load_case(name, [f"resolution.h_over_dr={PAPER_H_OVER_DR[name]}"]))
    n, dt_ms, iters, _ = PAPER_TABLE2[name]
    assert e["particles"] == pytest.approx(n, rel=0.05)
    assert e["dt_ship_ms"] == pytest.approx(dt_ms, rel=0.005)
    assert e["steps"] / 1e6 == pytest.approx(iters, rel=0.05)


def test_table_3_limits():
    """P(drho/rho = 1%) and the water hammer at ship scale: 1.4 / 18 bar (SW), 2 / 23 bar (IW, DW)."""
    for name, p1, ham in (("lng-sw", 1.4, 18.0), ("lng-iw", 2.0, 23.0), ("lng-dw", 2.0, 23.0)):
        d = limits(load_case(name)).as_dict(50.0)
        assert d["p_reliable_ship"] / 1e5 == pytest.approx(p1, rel=0.05)
        assert d["p_hammer_ship"] / 1e5 == pytest.approx(ham, rel=0.05)
        assert d["c0_criterion_met"]


def test_c0_criterion_warns(tmp_path):
    from tests.conftest import slosh

    r = slosh("run", "lng-sw-2d-quick", "--set", "fluid.c0=5.0", "--dry-run")
    assert r.returncode == 0 and "below the weakly-compressible bound of eq. (3)" in r.stderr


def test_froude_round_trips():
    fr = Froude(50.0)
    for kind, factor in (("length", 50.0), ("time", math.sqrt(50.0)), ("velocity", math.sqrt(50.0)), ("pressure", 50.0)):
        assert fr.to_ship(1.0, kind) == pytest.approx(factor)
        assert fr.to_model(fr.to_ship(0.123, kind), kind) == pytest.approx(0.123, rel=1e-15)
    # a model-scale 2.5 kPa is 1.25 bar at ship scale (the POT threshold of sec. 4.7)
    assert fr.to_ship(2.5e3, "pressure") == pytest.approx(1.25e5)


@pytest.mark.parametrize("seed", [1, 7, 42])
def test_generated_wave_matches_the_spectrum(seed):
    """The spectral moment m0 of the generated elevation is within 5% of Hs^2/16."""
    t, zeta, _ = synthesize(11.1, 9.5, 90.0, seed, 11800.0, 0.1, {})
    assert np.var(zeta) == pytest.approx(11.1**2 / 16, rel=0.05)
    assert abs(np.mean(zeta)) < 0.05


def test_same_seed_same_history_bit_for_bit():
    case = load_case("lng-dw")
    a = motion_from_case(case)(123.456)
    b = motion_from_case(load_case("lng-dw"))(123.456)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    c = motion_from_case(load_case("lng-dw", ["motion.seed=2"]))(123.456)
    assert not np.array_equal(a[0], c[0])
    # the history does not depend on the run length (a resumed, extended run sees the same motion)
    d = motion_from_case(load_case("lng-dw", ["time.t_end=200"]))(123.456)
    assert np.array_equal(a[0], d[0])


def test_dw_motion_looks_like_section_2():
    """Heave up to ~18 m, sway within +-5 m, roll within +-2 deg, surge/pitch/yaw much smaller."""
    m = load_case("lng-dw").motion
    raos = {k: (r.gain, r.period, r.damping, r.phase) for k, r in m.rao.items()}
    _, _, q = synthesize(m.hs, m.tz, m.heading, m.seed, m.record, m.sample_dt, raos)
    ship = q * np.array([50, 50, 50, 1, 1, 1])
    assert 14.0 < np.abs(ship[:, 2]).max() < 21.0
    assert np.abs(ship[:, 1]).max() < 5.0 and np.abs(ship[:, 3]).max() < 2.0
    assert max(np.abs(ship[:, k]).max() for k in (0, 4, 5)) < 0.2 * np.abs(ship[:, 1]).max()


def test_rao_table(tmp_path):
    (tmp_path / "rao.csv").write_text("omega,heave_amp,heave_phase,sway_amp,sway_phase\n0.0,1,0,0.5,90\n1000.0,1,0,0.5,90\n")
    case = load_case("lng-dw", ["motion.rao_table=\"%s\"" % (tmp_path / "rao.csv"), "time.t_end=10"])
    m = case.motion
    t, zeta, q = synthesize(m.hs, m.tz, m.heading, m.seed, m.record, m.sample_dt, {}, tmp_path / "rao.csv")
    assert np.allclose(q[:, 2], zeta, atol=1e-12)  # unit heave RAO, no phase: heave = wave
    assert np.var(q[:, 1]) == pytest.approx(0.25 * np.var(zeta), rel=1e-4)  # the Nyquist bin aside


def test_record_too_short_is_a_clear_error():
    with pytest.raises(MotionError, match="motion.record"):
        motion_from_case(load_case("lng-dw", ["motion.record=100"]))


def test_probe_layout_errors(tmp_path):
    (tmp_path / "p.csv").write_text("# lambda = 40\nname,x,y,z,nx,ny,nz\nA,0,0.5,0,0,0,1\n")
    with pytest.raises(CaseError, match="declares lambda = 40"):
        load_case("lng-dw", [f"probe_layout.path=\"{tmp_path / 'p.csv'}\""])

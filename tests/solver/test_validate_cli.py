"""`slosh validate --quick` as a user runs it: the report, the JSON and the plots it writes,
and whether the physics passes at the defaults."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(scope="module")
def quick(request):
    """The run ``tests/conftest.py`` started when these tests were collected: the 2D standing wave
    and the dam break quick, one thread (not the 3D standing wave: 412 CPU-s even at its coarsest,
    docs/validation/quick-defaults-3d/; not martin-moyce, which tests/solver/test_validation.py runs
    through the same function)."""
    from tests.conftest import QUICK_KEY

    out, proc = request.config.stash[QUICK_KEY]
    proc.wait(timeout=1800)
    return out / "report", subprocess.CompletedProcess(proc.args, proc.returncode, (out / "stdout.txt").read_text(),
                                                       (out / "stderr.txt").read_text())


def test_validate_writes_report_json_and_plots(quick):
    out, proc = quick
    assert proc.returncode in (0, 1), proc.stderr
    data = json.loads((out / "validation.json").read_text())
    assert data["meta"]["mode"] == "quick"
    wave, p1 = data["cases"]
    assert wave["name"] == "standing-wave-2d" and [r["H_over_dr"] for r in wave["runs"]] == [40]
    assert p1["name"] == "buchner-p1" and [r["H_over_dr"] for r in p1["runs"]] == [40]
    for case in (wave, p1):
        for c in case["checks"]:
            assert set(c) >= {"figure", "value", "reference", "tolerance", "passed"}
        png = (out / case["plot"]).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
        run = case["runs"][0]
        assert run["cpu_s"] > 0 and run["pair_evaluations_per_simulated_s"] > 0
    assert proc.returncode == (0 if wave["passed"] and p1["passed"] else 1)
    assert len(wave["runs"][0]["per_period_error"]) >= 8
    assert 2.3 < p1["runs"][0]["arrival_t_star"] < 3.0 and 0.0 < p1["runs"][0]["plateau"] < 1.5
    assert all(0.0 < p1["runs"][0][f"rms_vs_de_courcy_{z}mm"] < 1.0 for z in (6, 30, 60, 160))
    assert len(p1["runs"][0]["rms_vs_delta_sph_band"]) == 4 and p1["runs"][0]["impact_peak_6mm"] > 0.0
    # decisions 1 and 2 of issue 34: at the quick H/dr 40 the wave's period and amplitude, the dam
    # break's arrival (against converged 2D solutions), plateau and no dry reading; De Courcy's RMS
    # and peaks are H/dr 80 criteria
    assert [c["figure"] for c in wave["checks"]] == ["period error at H/dr 40", "amplitude after 10 periods at H/dr 40"]
    assert [c["figure"] for c in p1["checks"]] == [
        "arrival t* at 0.12 m at H/dr 40", "arrival t* at De Courcy's four sensors at H/dr 40 (largest difference)",
        "plateau mean P* (t* 3-5.5) at H/dr 40",
        "zero readings while a particle within h presses on the wall, H/dr 40"]
    report = (out / "report.md").read_text()
    assert all(name in report for name in ("standing-wave-2d", "buchner-p1", wave["plot"], p1["plot"]))


def test_validate_quick_passes_at_the_defaults(quick):
    out, proc = quick
    assert proc.returncode == 0, proc.stdout


def test_a_missing_reference_file_is_named_with_its_source(tmp_path):
    """The reference data is read from a directory, not from the package: a directory without
    it is refused before anything runs, the file and where it comes from named."""
    proc = subprocess.run([sys.executable, "-m", "services.cli", "validate", "--quick", "--case", "martin-moyce",
                           "--reference", str(tmp_path), "--out", str(tmp_path / "v")], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 2
    assert "martin-moyce-1952-front.csv is missing" in proc.stderr and "Martin & Moyce (1952)" in proc.stderr
    assert not (tmp_path / "v" / "validation.json").exists()


def test_long_validation_resumes_an_interrupted_run_and_keeps_one_series(tmp_path, monkeypatch):
    """`slosh validate --long`'s machinery on a small case: paused after its first snapshots (as
    SIGTERM or a lost session would), run again it resumes from the checkpoint, and the series
    has one row per snapshot of the whole run, the spacing, volume and energy in each, with the
    issue's checks in long.json."""
    from solver.run import Control
    from solver.validation import long

    monkeypatch.setattr(long, "SNAPSHOT_EVERY", 0.02)
    monkeypatch.setattr(long, "SETTLE_FOR", 0.05)
    cases = {"tiny": long.LongCase("tiny", "sloshing-2d", ("resolution.H_over_dr=10", "time.t_end=0.2"), "tiny")}

    class PauseAtSecondSnapshot(long.SeriesSink):
        def on_snapshot(self, snap):
            super().on_snapshot(snap)
            if len(self.rows) == 3:
                control.pause = True

    control = Control()
    monkeypatch.setattr(long, "SeriesSink", PauseAtSecondSnapshot)
    first = long.run_long(tmp_path, cases=cases, control=control, log=lambda m: None)
    assert first["tiny"]["state"] == "paused" and first["tiny"]["snapshots"] == 3
    monkeypatch.setattr(long, "SeriesSink", long.SeriesSink)
    again = long.run_long(tmp_path, cases=cases, control=Control(), log=lambda m: None)
    r = again["tiny"]
    assert r["state"] == "completed" and r["t_end_s"] == pytest.approx(0.2, abs=0.005)
    rows = (tmp_path / "tiny" / "series.csv").read_text().splitlines()
    steps = [int(line.split(",")[1]) for line in rows[1:]]
    assert rows[0].startswith("t,step,paired_share,closest_dr,sum_V,volume_drift,cloud,cloud_drift,cells,cells_drift,"
                              "kinetic_J")
    snapshots = sorted((tmp_path / "tiny" / "run" / "snapshots").glob("snapshot_*.h5"))
    assert steps == sorted(set(steps)) == [int(p.stem.split("_")[1]) for p in snapshots] and len(steps) == 11
    assert {c["figure"] for c in r["checks"]} >= {"max paired share", "max |sum V drift|, running mean over 20 snapshots",
                                                   "max |cells drift| (Voronoi), running mean over 20 snapshots"}
    assert set(r["reported"]) == {"max_abs_sum_V_drift", "max_abs_cloud_drift", "max_abs_cells_drift"}
    assert json.loads((tmp_path / "tiny" / "long.json").read_text())["state"] == "completed"
    assert (tmp_path / "tiny" / "series.png").read_bytes()[:4] == b"\x89PNG"
    # item 3: the completed run settled (motion off) and its still level and floor pressure read
    settled = json.loads((tmp_path / "tiny" / "settle.json").read_text())
    assert settled["from_t_s"] == pytest.approx(0.2, abs=0.005) and settled["settled_for_s"] == 0.05
    assert {"still level after settling, against the still water of the t = 0 volume [of H]",
            "floor pressure after settling, against the still water of the t = 0 volume [of rho g H]"} <= {
        c["figure"] for c in r["checks"]}
    assert settled["level_fill_m"] < settled["level_t0_m"] and "level_change_from_t0_of_H" in settled


def test_the_still_reading_of_a_field_at_rest_is_its_fill():
    """long.still_reading on the t = 0 lattice of a still_case: the level is H (top centres dr/2
    below it), the floor transducer the hydrostatic pressure at the bottom within 1 %."""
    from solver.library import load_case
    from solver.simulation import Simulation
    from solver.validation import long

    for name, H_over_dr in (("lng-sw-2d", 20), ("sloshing-2d", 20), ("sloshing-3d", 8)):
        sim = Simulation(long.still_case(load_case(name, [f"resolution.H_over_dr={H_over_dr}"])))
        c = sim.case
        level, floor = long.still_reading(sim)
        assert level == pytest.approx(sim.tank.zmin + c.water_depth, abs=1e-9)
        assert floor == pytest.approx(c.fluid.rho0 * c.fluid.g * c.water_depth, rel=0.01)
        if c.dims == 3:  # one particle raised 0.5 dr: the level of one 2 dr square column of the many moves, not a strip's
            pos = sim.p.pos[: sim.n]
            i = int(np.argmax(pos[:, 2] - 1e-6 * np.abs(pos[:, 1] - pos[:, 1].mean())))
            pos[i, 2] += 0.5 * c.dr
            raised, _ = long.still_reading(sim)
            y = pos[:, 1][pos[:, 2] > pos[:, 2].max() - 0.6 * c.dr]
            strips = (0.5 * (y.max() - y.min())) / (2.0 * c.dr)  # 2 dr strips across the middle half
            assert 0.0 < raised - level < 0.5 * (0.5 * c.dr / strips)  # a strip's reading moves 0.5 dr / strips


def test_the_still_reference_is_the_still_water_of_the_t0_volume():
    """long.still_reference: the level at which the tank holds the t = 0 field's sum V, and the
    floor pressure moved by rho0 g times its difference from the t = 0 reading. A lattice fills a
    rectangle (hydrostatic-2d: no difference), not a chamfer: lng-sw-2d's t = 0 level reads about
    1.5 % of H above its volume's at H/dr 20 and 0.45 % at 40 (28 and 33 dr^2 left empty)."""
    from solver.library import load_case
    from solver.simulation import Simulation
    from solver.validation import long

    for name, H_over_dr, lo, hi in (("hydrostatic-2d", 15, -1e-9, 1e-9), ("lng-sw-2d", 20, 0.014, 0.017),
                                    ("lng-sw-2d", 40, 0.0035, 0.0055)):
        sim = Simulation(long.still_case(load_case(name, [f"resolution.H_over_dr={H_over_dr}"])))
        c, ref = sim.case, long.still_reference(sim)
        assert sim.tank.volume_below(ref["level_fill_m"]) == pytest.approx(sim.p.vol[: sim.n].sum(), rel=1e-9)
        assert lo <= (ref["level_t0_m"] - ref["level_fill_m"]) / c.water_depth <= hi
        assert ref["floor_p_t0_pa"] - ref["floor_fill_pa"] == pytest.approx(
            c.fluid.rho0 * c.fluid.g * (ref["level_t0_m"] - ref["level_fill_m"]), rel=1e-12, abs=1e-9)
        e = long.still_errors(sim, ref)  # the t = 0 field against itself: its changes are zero
        assert e["level_change_from_t0_of_H"] == 0.0 and e["floor_change_from_t0_of_rho_g_H"] == 0.0


@pytest.mark.parametrize("name,H_over_dr", [("lng-sw-2d", 20), ("sloshing-3d", 8)])
def test_the_voronoi_cells_read_the_lattice_and_a_spread_field(name, H_over_dr):
    """long.cells_size, the geometric volume of the long runs: on the t = 0 lattice it is sum m/rho
    (every closed cell is the particle's own dr^d); with every particle moved 5 % further from the
    centre at unchanged volumes it reads the inside cells' (1.05^d - 1) more, and nothing else."""
    from solver.library import load_case
    from solver.simulation import Simulation
    from solver.validation import long

    sim = Simulation(load_case(name, [f"resolution.H_over_dr={H_over_dr}"]))
    c, n = sim.case, sim.n
    pos, vol = sim.p.pos[:n].copy(), sim.p.vol[:n].copy()
    size, inside = long.cells_size(pos, vol, c.dr, c.dims)
    assert size == pytest.approx(vol.sum(), rel=1e-9) and inside > 0.5
    centre = pos.mean(axis=0)
    spread, inside2 = long.cells_size(centre + 1.05 * (pos - centre), vol, c.dr, c.dims)
    assert inside2 == inside
    # the lattice's volumes are dr^d up to the hydrostatic compression (p / (rho0 c0^2) < 1e-3)
    assert spread / size - 1 == pytest.approx((1.05**c.dims - 1) * inside, rel=2e-3)

"""Physics validation against analytical results and published data (tolerances stated)."""

import math

import numpy as np
import pytest

from solver.case import build_case
from solver.initial import initial_particles
from solver.library import load_case
from solver.simulation import Simulation
from solver.validation.dam_break import martin_moyce_front
from solver.validation.standing_wave import fit_decay
from tests.solver.helpers import run_steps



def test_dam_break_front_against_martin_moyce():
    """Surge front Z = x/a vs T = t sqrt(2g/a) against Martin & Moyce (1952) Table 2, up to T = 2.5:
    RMS relative error of Z within 10%, at a/dr = 20 (a = 1 m, h/dr = 1.5, c0 = 45 m/s).

    The front is the farthest particle within 2 dr of the floor. At this resolution the RMS
    is 8.5%; at a/dr = 40 and 60 it is 12% and 14%: with free-slip walls the front converges
    to the inviscid solution, which runs ahead of the measured one (as inviscid BEM results
    do); see the issue note. The same function is the martin-moyce case of `slosh validate`.
    """
    _, _, rms = martin_moyce_front(20)
    assert rms < 0.10, f"RMS relative front error {rms:.3f}"


def test_linear_sloshing_period():
    """First-mode free oscillation in a 2D tank L = 1 m, depth 0.5 m: the period, fitted to
    the free-surface elevation at the left wall over 3.4 periods, within 3% of
    2 pi / sqrt(g k tanh(k h)), k = pi / L. H/dr = 25, h/dr = 1.5, amplitude 1 cm (kA = 0.03).
    Measured: -1.8% (H/dr = 25 and 40 alike)."""
    L, h = 1.0, 0.5
    case = build_case({"name": "linear-sloshing", "dims": 2, "tank": {"breadth": L, "height": 1.0},
                       "water": {"H": h, "mode1_amplitude": 0.01}, "fluid": {"c0": 25.0},
                       "resolution": {"H_over_dr": 25, "h_over_dr": 1.5}, "time": {"t_end": 4.0}})
    g = case.fluid.g
    k = math.pi / L
    T_th = 2 * math.pi / math.sqrt(g * k * math.tanh(k * h))
    t, eta = [], []

    def surface(sim):
        near = sim.p.pos[:, 1] < 2 * case.dr
        t.append(sim.t)
        eta.append(sim.p.pos[near, 2].max())

    run_steps(case, every=surface)
    T = fit_decay(np.array(t), np.array(eta), T_th).period
    assert T == pytest.approx(T_th, rel=0.03)


def test_volume_drift_of_a_still_tank():
    """Total volume sum V_i of the still 2D tank drifts by less than 1e-4 (relative) over 4 s
    (5,500 steps); the mass sum m_i stays exactly what it was at the start."""
    case = load_case("hydrostatic-2d", ["time.t_end=4.0", "resolution.H_over_dr=15"])
    start = initial_particles(case, case.tank_geometry())
    sim = run_steps(case)
    d = sim.diagnostics()
    assert abs(d.volume / start.vol.sum() - 1.0) < 1e-4
    assert d.mass == float(start.mass.sum())


def test_momentum_conserved_without_gravity_and_walls():
    """A blob with a random velocity field, g = 0, far from every wall: total linear momentum
    is constant to round-off (1e-12 of sum m |u|) over 200 steps."""
    case = build_case({"dims": 2, "fluid": {"g": 0.0, "c0": 20.0}, "tank": {"breadth": 4.0, "height": 4.0},
                       "water": {"kind": "column", "y": [1.6, 2.4], "z": [1.6, 2.4]},
                       "resolution": {"dr": 0.04, "h_over_dr": 1.5}, "time": {"t_end": 1.0}})
    sim = Simulation(case)
    rng = np.random.default_rng(3)
    sim.p.vel[:, 1:] = rng.normal(0.0, 0.2, (sim.n, 2))
    p0 = (sim.p.mass[:, None] * sim.p.vel).sum(axis=0)
    scale = float((sim.p.mass * np.linalg.norm(sim.p.vel, axis=1)).sum())
    for _ in range(200):
        sim.advance(1.0)
        assert sim.diagnostics().outside == 0 and len(sim.fw_list) == 0  # no wall in reach
    p1 = (sim.p.mass[:, None] * sim.p.vel).sum(axis=0)
    assert np.all(np.abs(p1 - p0) < 1e-12 * scale)


def test_the_dam_break_measures_of_decision_2():
    """The uniform-grid RMS reads the reference as 0 before its first row (an early rise counts),
    and the impact peak is the moving average's: a 0.01-wide box of height 1 reads 0.5 over 0.02."""
    from solver.validation.dam_break import impact_peak, rms_uniform

    tr = np.linspace(2.5, 5.5, 3001)
    pr = np.minimum(1.0, (tr - 2.5) / 0.01)  # the digitisations start at 0, at the impact
    t = np.linspace(2.0, 6.0, 4001)
    assert rms_uniform(t, np.interp(t, tr, pr, left=0.0), tr, pr, (2.3, 5.5)) == pytest.approx(0.0, abs=1e-6)
    early = np.where(t >= 2.3, 1.0, 0.0)  # rises 0.2 before the reference: 0.2 of 3.2 of the window reads 1 against 0
    assert rms_uniform(t, early, tr, pr, (2.3, 5.5)) == pytest.approx(math.sqrt(0.2 / 3.0), rel=0.02)
    box = np.where((t >= 2.800) & (t < 2.810), 1.0, 0.0)
    assert impact_peak(t, box) == pytest.approx(0.5, rel=0.05)
    assert impact_peak(t, np.where(t >= 2.5, 0.7, 0.0)) == pytest.approx(0.7, rel=1e-9)

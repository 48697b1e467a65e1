"""Still water in 2D and 3D tanks (validation; tolerances in each test)."""

import numpy as np
import pytest

from solver.library import load_case
from solver.names import KERNELS, LIMITERS, RIEMANN_SOLVERS, SHIFTING, WALL_MODELS
from tests.solver.helpers import run_steps


#: the settling runs at H/dr 25 (2D) and 10 (3D), coarser than the cases' validated 40 and 16
#: (those cost 5x and 20x here): a still tank is the one case whose error falls with dr
@pytest.mark.parametrize("name,t_end,hdr", [("hydrostatic-2d", 2.0, 25), ("hydrostatic-3d", 1.0, 10)])
def test_hydrostatic_pressure_after_settling(name, t_end, hdr):
    """Bottom probe within 2% of rho g H (averaged over the last 10% of the run), max speed
    below 1% of sqrt(g H) (the scale of any spurious current), no particle lost."""
    case = load_case(name, [f"time.t_end={t_end}", f"resolution.H_over_dr={hdr}"])
    samples = []
    sim = run_steps(case, every=lambda s: samples.append(s.probe_pressures()[0]) if s.t > 0.9 * t_end else None)
    f, H = case.fluid, case.water.H
    p_bottom = float(np.mean(samples))
    assert p_bottom == pytest.approx(f.rho0 * f.g * H, rel=0.02)
    d = sim.diagnostics()
    assert d.max_mach * f.c0 < 0.01 * np.sqrt(f.g * H)
    assert d.outside == 0 and sim.n == len(np.unique(sim.p.gid))


def test_side_probe_reads_hydrostatic_pressure():
    """A side-wall probe 0.25 m under the surface reads rho g (H - z) within 3% after 1 s."""
    case = load_case("hydrostatic-2d", ["time.t_end=1.0", "resolution.H_over_dr=25"])
    sim = run_steps(case)
    p = sim.probe_pressures()[1]
    assert p == pytest.approx(case.fluid.rho0 * case.fluid.g * 0.25, rel=0.03)


SCHEMES = ([("kernel", k) for k in sorted(KERNELS)] + [("riemann", r) for r in sorted(RIEMANN_SOLVERS)]
           + [("limiter", lim) for lim in sorted(LIMITERS)] + [("wall", w) for w in sorted(WALL_MODELS)]
           + [("shifting", s) for s in sorted(SHIFTING)])


@pytest.mark.parametrize("field,value", SCHEMES, ids=[f"{f}={v}" for f, v in SCHEMES])
def test_every_scheme_keeps_still_water_still(field, value):
    """Each kernel, Riemann solver, limiter, wall model and shifting keeps a still tank still for 0.5 s: no
    divergence, no particle lost, max speed under 5% of sqrt(g H); with MUSCL
    reconstruction the bottom probe is within 3% of rho g H.

    Without reconstruction ("first-order") the pressure jump p_i - p_j of the hydrostatic
    field drives a spurious interface velocity in the volume equation and the column
    relaxes away from hydrostatic (measured: -9% at the bottom): the reason MUSCL is on.
    """
    case = load_case("hydrostatic-2d", ["time.t_end=0.5", "resolution.H_over_dr=15", f"resolution.{field}=\"{value}\""])
    sim = run_steps(case)
    f, H = case.fluid, case.water.H
    d = sim.diagnostics()
    assert d.max_mach * f.c0 < 0.05 * np.sqrt(f.g * H) and d.outside == 0
    if value != "first-order":
        assert sim.probe_pressures()[0] == pytest.approx(f.rho0 * f.g * H, rel=0.03)

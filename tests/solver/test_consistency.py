"""The volume consistency (``resolution.consistency``, ``physics.volume_consistency``) on a still
tank: what it corrects, where it leaves the volumes alone."""

import numpy as np
import pytest

from solver import physics
from solver.library import load_case
from solver.simulation import Simulation


def _still(consistency: float = 600.0) -> Simulation:
    return Simulation(load_case("hydrostatic-2d", ["resolution.H_over_dr=15", f"resolution.consistency={consistency}"]))


def _interior(sim: Simulation) -> np.ndarray:
    """Particles farther than 2h + 2 dr from every wall plane and from the free surface."""
    pos, n = sim.p.pos[: sim.n], sim.n
    reach = 2.0 * sim.case.h + 2.0 * sim.case.dr
    walls = (pos @ sim.tank.normals.T - sim.tank.offsets).min(axis=1)
    return (walls > reach) & (pos[:, 2] < pos[:, 2].max() - reach)


def test_the_lattice_kernel_sum_is_the_interior_sum_of_the_t0_field():
    """s0 (a square lattice's sum_j W_ij dr^2) equals the sum the kernel makes inside the t = 0
    field, and is near 1 (the kernel's normalisation, on a lattice of h/dr 2)."""
    sim = _still()
    prm = sim.prm
    assert sim.s0 == pytest.approx(1.0, abs=0.01)
    i = int(np.flatnonzero(_interior(sim))[0])
    pos = sim.p.pos[: sim.n]
    r = np.linalg.norm(pos - pos[i], axis=1) / prm.h
    s = sum(physics.kernel_w(prm.kernel, q, prm.alpha) for q in r) * sim.case.dr**2
    assert s == pytest.approx(sim.s0, rel=1e-12)


def test_the_surface_knots_are_the_rows_of_the_t0_field_under_its_free_surface():
    """The table the free-surface particles are compared with (``physics.surface_kernel_sums``)
    is what the t = 0 field's rows read: lambda and the kernel sum of the top row (0.50, 0.69 at
    h/dr 2), the next rows', and the interior's s0 at full support."""
    sim = _still()
    sim._support_field()
    pos, vol, n, dr = sim.p.pos[: sim.n], sim.p.vol[: sim.n], sim.n, sim.case.dr
    assert sim.knot_lam[0] == pytest.approx(0.50, abs=0.01) and sim.knot_s[0] == pytest.approx(0.69, abs=0.01)
    assert np.all(np.diff(sim.knot_lam) > 0) and np.all(np.diff(sim.knot_s) > 0) and sim.knot_s[-1] == sim.s0
    walls = (pos @ sim.tank.normals.T - sim.tank.offsets).min(axis=1)
    top = pos[:, 2].max()
    prm = sim.prm
    for row in range(len(sim.knot_lam) - 1):
        i = int(np.flatnonzero((walls > 2.0 * sim.case.h + dr) & (np.abs(pos[:, 2] - (top - row * dr)) < 0.1 * dr))[0])
        assert sim.lam[i] == pytest.approx(sim.knot_lam[row], abs=1e-9)
        r = np.linalg.norm(pos - pos[i], axis=1) / prm.h
        s = sum(physics.kernel_w(prm.kernel, q, prm.alpha) * v for q, v in zip(r, vol))
        assert s == pytest.approx(sim.knot_s[row], rel=1e-9)


def test_a_consistent_lattice_is_left_alone_and_a_spread_or_packed_one_is_pulled_back():
    """On the t = 0 lattice no volume changes, the free surface's included; with every volume 2 %
    small (the particles stand wider apart than their volumes say), the interior's grow by 85-100 %
    of rate (1/0.98 - 1) (lambda scales with the volumes as S does, so the target reads a depth a
    little nearer the surface: 92 % at h/dr 2) and those within 2h of a wall keep theirs; with the
    top row's volumes 5 % large (the row packed along the surface against its volumes: its kernel
    sums above a flat surface's, less the target's rise with lambda), the top row's shrink."""
    sim = _still()
    sim._consist()
    assert np.allclose(sim.vfac, 1.0, rtol=0, atol=1e-12)
    vol0 = sim.p.vol.copy()
    sim.p.vol *= 0.98
    sim._consist()
    inner = _interior(sim)
    assert inner.sum() > 20
    full = sim.consistency_rate * (1.0 / 0.98 - 1.0)
    assert np.all(sim.vfac[inner] - 1.0 >= 0.85 * full) and np.all(sim.vfac[inner] - 1.0 <= full)
    pos = sim.p.pos[: sim.n]
    walls = (pos @ sim.tank.normals.T - sim.tank.offsets).min(axis=1)
    assert np.all(sim.vfac[walls < 2.0 * sim.case.h] == 1.0)
    sim.p.vol[:] = vol0
    top = (pos[:, 2] > pos[:, 2].max() - 0.1 * sim.case.dr)
    sim.p.vol[top] *= 1.05
    sim._consist()
    free = top & (walls > 2.0 * sim.case.h)
    assert free.sum() > 5 and np.all(sim.vfac[free] < 1.0 - 0.01 * sim.consistency_rate)  # 2.6 % of the rate


def test_on_by_default_and_the_rate_is_cfl_over_the_relaxation_time():
    """600 h/c0 in 2D and 3D (the storm's field kept from spreading, issue 34), a case's own value
    kept (0 too)."""
    sim = Simulation(load_case("hydrostatic-2d", ["resolution.H_over_dr=15"]))
    assert sim.case.resolution.consistency == 600.0
    assert sim.consistency_rate == pytest.approx(sim.case.resolution.cfl / 600.0)
    assert _still(300.0).consistency_rate == pytest.approx(sim.case.resolution.cfl / 300.0)
    off = Simulation(load_case("hydrostatic-2d", ["resolution.H_over_dr=15", "resolution.consistency=0"]))
    assert off.case.resolution.consistency == 0.0 and off.consistency_rate == 0.0 and off.knot_s.size == 0
    assert load_case("sloshing-3d").resolution.consistency == 600.0

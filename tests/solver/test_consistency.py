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


def test_a_consistent_lattice_is_left_alone_and_a_spread_one_is_pulled_back():
    """On the t = 0 lattice no volume changes; with every volume 2 % small (the particles stand
    wider apart than their volumes say), the interior's grow by rate (1/0.98 - 1) and those at
    the free surface or within 2h of a wall keep theirs."""
    sim = _still()
    sim._consist()
    assert np.all(sim.vfac == 1.0)
    sim.p.vol *= 0.98
    sim._consist()
    inner = _interior(sim)
    assert inner.sum() > 20
    assert np.allclose(sim.vfac[inner], 1.0 + sim.consistency_rate * (1.0 / 0.98 - 1.0), rtol=0, atol=1e-12)
    pos = sim.p.pos[: sim.n]
    walls = (pos @ sim.tank.normals.T - sim.tank.offsets).min(axis=1)
    edge = (walls < 2.0 * sim.case.h) | (pos[:, 2] > pos[:, 2].max() - sim.case.dr)
    assert np.all(sim.vfac[edge] == 1.0)


def test_off_by_default_and_the_rate_is_cfl_over_the_relaxation_time():
    sim = Simulation(load_case("hydrostatic-2d", ["resolution.H_over_dr=15"]))
    assert sim.case.resolution.consistency == 0.0 and sim.consistency_rate == 0.0
    assert _still(300.0).consistency_rate == pytest.approx(sim.case.resolution.cfl / 300.0)

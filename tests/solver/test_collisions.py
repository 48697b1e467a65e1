"""Close-pair collisions (``resolution.collisions``, ``physics.close_pair_collisions``) on a still tank."""

import numpy as np
import pytest

from solver.library import load_case
from solver.simulation import Simulation


def _still(collisions: float, part: float = 0.0) -> Simulation:
    return Simulation(load_case("hydrostatic-2d", ["resolution.H_over_dr=15", 'resolution.shifting="none"',
                                                   f"resolution.collisions={collisions}",
                                                   f"resolution.collisions_part={part}"]))


def _pair(sim: Simulation) -> tuple[int, int]:
    """Two neighbours in the middle of the water, moved to 0.3 dr apart along y."""
    pos = sim.p.pos
    centre = np.array([0.0, np.median(pos[:, 1]), 0.5 * sim.case.water.H])
    i = int(np.argmin(((pos - centre) ** 2).sum(axis=1)))
    d = pos - pos[i]
    j = int(np.argmin(np.where((np.abs(d[:, 2]) < 1e-9) & (d[:, 1] > 0), d[:, 1], np.inf)))
    pos[j] = pos[i] + np.array([0.0, 0.3 * sim.case.dr, 0.0])
    return i, j


def _collide_pair(sim: Simulation, i: int, j: int, vi, vj) -> tuple[np.ndarray, np.ndarray]:
    """Velocities before and after one collision pass with only i and j moving (vi, vj); no other
    particle changes and the pair's momentum is kept to 1e-15."""
    sim.p.vel[:] = 0.0
    sim.p.vel[i], sim.p.vel[j] = vi, vj
    before = sim.p.vel.copy()
    sim._collide()
    after = sim.p.vel
    others = np.ones(sim.n, bool)
    others[[i, j]] = False
    assert np.array_equal(after[others], before[others])
    np.testing.assert_allclose(after[i] + after[j], before[i] + before[j], atol=1e-15)
    return before, after


@pytest.mark.parametrize("approach", [True, False])
def test_an_approaching_close_pair_loses_its_normal_relative_velocity_and_keeps_its_momentum(approach):
    """Two particles 0.3 dr apart (collisions at 0.5 dr): approaching at 0.1 m/s along their
    line, with 0.05 m/s across it each way, they end with no relative normal velocity, the
    tangential parts as they were, the pair's momentum kept to 1e-15, and no other particle
    changed; separating, nothing changes."""
    sim = _still(0.5)
    i, j = _pair(sim)
    sign = 1.0 if approach else -1.0
    before, after = _collide_pair(sim, i, j, [0.0, 0.05 * sign, 0.03], [0.0, -0.05 * sign, -0.02])
    if approach:
        assert abs(after[i, 1] - after[j, 1]) < 1e-15
        np.testing.assert_allclose(after[:, 2][[i, j]], before[:, 2][[i, j]], atol=1e-15)
    else:
        assert np.array_equal(after, before)


def test_on_by_default_in_2d_only_and_beyond_the_radius_nothing_changes():
    """``collisions`` defaults to 0.4 dr in 2D, parting over 10 h/c0, and 0 (off) in 3D, a case's own
    value kept (0 too); a pair 0.3 dr apart is untouched at 0.25 dr, parting or not."""
    default = load_case("hydrostatic-2d", ["resolution.H_over_dr=15"]).resolution
    assert default.collisions == 0.4 and default.collisions_part == 10.0
    assert load_case("hydrostatic-2d", ["resolution.H_over_dr=15", "resolution.collisions=0"]).resolution.collisions == 0.0
    assert load_case("sloshing-3d").resolution.collisions == 0.0
    sim = _still(0.25, part=10.0)
    i, j = _pair(sim)
    sim.p.vel[:] = 0.0
    sim.p.vel[i, 1], sim.p.vel[j, 1] = 0.05, -0.05
    before = sim.p.vel.copy()
    sim._collide()
    assert np.array_equal(sim.p.vel, before)


@pytest.mark.parametrize("rel_over_target", [-0.1, 0.0, 0.01, 2.0])
def test_a_pair_inside_the_radius_is_parted_toward_it(rel_over_target):
    """With parting (collisions at 0.5 dr over 10 h/c0) a pair 0.3 dr apart whose relative normal
    velocity (separation positive) is below (rc - r) c0 / (10 h), approaching or at rest or parting
    slowly, leaves at exactly that target, its tangential velocities and momentum kept and no other
    particle changed; one parting faster is left alone."""
    sim = _still(0.5, part=10.0)
    i, j = _pair(sim)
    target = (0.5 - 0.3) * sim.case.dr * sim.case.fluid.c0 / (10.0 * sim.case.h)
    assert sim.collision_part == pytest.approx(sim.case.fluid.c0 / (10.0 * sim.case.h))
    # j is at +y of i: the pair's separation speed is v_j - v_i along +y (negative: approaching)
    rel = rel_over_target * target
    before, after = _collide_pair(sim, i, j, [0.0, -0.5 * rel, 0.03], [0.0, 0.5 * rel, -0.02])
    np.testing.assert_allclose(after[:, 2][[i, j]], before[:, 2][[i, j]], atol=1e-15)
    if rel < target:
        assert after[j, 1] - after[i, 1] == pytest.approx(target, rel=1e-9)
    else:
        assert np.array_equal(after, before)

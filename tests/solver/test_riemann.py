"""Riemann solvers and limiters: exact states, symmetry, conservation, TVD bounds."""

import numpy as np
import pytest

from solver.names import LIMITERS, RIEMANN_SOLVERS
from solver.riemann import limit, limit_fraction, riemann

C0, RHO = 40.0, 1000.0


@pytest.mark.parametrize("solver", sorted(RIEMANN_SOLVERS))
def test_equal_states_are_returned_exactly(solver):
    k = RIEMANN_SOLVERS[solver]
    for p, u in [(0.0, 0.0), (1234.5, 0.7), (-50.0, -2.5)]:
        pe, ue = riemann(k, p, u, RHO, p, u, RHO, C0)
        assert pe == pytest.approx(p, abs=1e-9) and ue == pytest.approx(u, abs=1e-12)


@pytest.mark.parametrize("solver", sorted(RIEMANN_SOLVERS))
def test_mirror_symmetry(solver):
    """Swapping left/right and reversing the axis gives the same P_E and the opposite U_E.

    Together with grad_i W_ij = -grad_j W_ji this makes the pair forces equal and
    opposite, so linear momentum is conserved by construction.
    """
    k = RIEMANN_SOLVERS[solver]
    rng = np.random.default_rng(1)
    for _ in range(100):
        pL, pR = rng.uniform(-1e3, 1e4, 2)
        uL, uR = rng.uniform(-3, 3, 2)
        rL, rR = RHO * (1 + rng.uniform(-0.01, 0.01, 2))
        pe1, ue1 = riemann(k, pL, uL, rL, pR, uR, rR, C0)
        pe2, ue2 = riemann(k, pR, -uR, rR, pL, -uL, rL, C0)
        assert pe1 == pytest.approx(pe2, rel=1e-12, abs=1e-9)
        assert ue1 == pytest.approx(-ue2, rel=1e-12, abs=1e-12)


def test_acoustic_solver_is_the_linearized_one():
    """P_E and U_E of the spec's formula, and compression raises the interface pressure."""
    pL, uL, pR, uR, rL, rR = 1000.0, 1.0, 3000.0, -0.5, 1001.0, 999.0
    zl, zr = rL * C0, rR * C0
    pe, ue = riemann(RIEMANN_SOLVERS["acoustic"], pL, uL, rL, pR, uR, rR, C0)
    assert pe == pytest.approx((zr * pL + zl * pR + zl * zr * (uL - uR)) / (zl + zr), rel=1e-14)
    assert ue == pytest.approx((zl * uL + zr * uR + pL - pR) / (zl + zr), rel=1e-14)
    assert pe > 0.5 * (pL + pR)


def test_low_dissipation_solver_drops_dissipation_in_expansion():
    k = RIEMANN_SOLVERS["acoustic-lowdiss"]
    pe, _ = riemann(k, 100.0, -1.0, RHO, 100.0, 1.0, RHO, C0)  # separating: no dissipation
    assert pe == pytest.approx(100.0)


@pytest.mark.parametrize("limiter", sorted(LIMITERS))
def test_limiter_is_tvd(limiter):
    """Zero at extrema; otherwise same sign and no larger than twice the smaller slope."""
    k = LIMITERS[limiter]
    rng = np.random.default_rng(2)
    for a, b in rng.uniform(-5, 5, (500, 2)):
        s = limit(k, a, b)
        if a * b <= 0 or limiter == "first-order":
            assert s == 0.0
        else:
            assert np.sign(s) == np.sign(a)
            assert abs(s) <= 2 * min(abs(a), abs(b)) + 1e-12
    if limiter != "first-order":
        assert limit(k, 2.0, 2.0) == pytest.approx(2.0)


@pytest.mark.parametrize("limiter", sorted(LIMITERS))
def test_limit_fraction_is_limit(limiter):
    """The pair kernels' ``limit_fraction`` (numerator and denominator, for one shared division)
    gives ``limit`` to round-off, extrema, equal slopes and scales from 1e-150 to 1e150 included."""
    k = LIMITERS[limiter]
    rng = np.random.default_rng(3)
    cases = [tuple(x) for x in rng.uniform(-5, 5, (500, 2))]
    cases += [(0.0, 1.0), (1.0, -1.0), (2.0, 2.0), (-3.0, 0.0), (0.0, 0.0)]
    cases += [tuple(s * x for x in rng.uniform(-5, 5, 2)) for s in (1e-150, 1e-100, 1e100, 1e150)]
    for a, b in cases:
        num, den = limit_fraction(k, a, b)
        assert num / den == pytest.approx(limit(k, a, b), rel=1e-12, abs=0.0)

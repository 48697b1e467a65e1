"""Interface states for Riemann-SPH: MUSCL slope limiters and Riemann solvers.

Along e = (r_j - r_i)/|r_ij| the left state comes from particle i and the right state
from particle j (Parshikov & Medin 2002; sec. 4.1 of the paper).
"""

from numba import njit


@njit(cache=True, inline="always")
def limit(kind, a, b):
    """Limited slope from the gradient estimate ``a`` and the central difference ``b``."""
    if kind == 3 or a * b <= 0.0:  # first order, or an extremum: no reconstruction
        return 0.0
    if kind == 0:  # minmod
        return a if abs(a) < abs(b) else b
    if kind == 1:  # van Leer (harmonic mean)
        return 2.0 * a * b / (a + b)
    # van Albada
    return (a * b * (a + b)) / (a * a + b * b)


@njit(cache=True, inline="always")
def limit_fraction(kind, a, b):
    """``limit(kind, a, b)`` as (numerator, denominator), the denominator 1 where the limiter needs
    no division: for a caller that shares one division among several fractions."""
    if kind == 3 or a * b <= 0.0:
        return 0.0, 1.0
    if kind == 0:
        return (a if abs(a) < abs(b) else b), 1.0
    if kind == 1:
        return 2.0 * a * b, a + b
    return a * b * (a + b), a * a + b * b


@njit(cache=True, inline="always")
def riemann(kind, pL, uL, rhoL, pR, uR, rhoR, c0):
    """Interface pressure P_E and normal velocity U_E (linearized acoustic solver).

    P_E = (ZR pL + ZL pR + ZL ZR (uL - uR)) / (ZL + ZR)
    U_E = (ZL uL + ZR uR + pL - pR) / (ZL + ZR),  Z = rho c0.
    kind 1 limits the velocity jump that enters P_E (low-dissipation variant of
    Zhang, Hu & Adams 2017: the jump is scaled by beta/c0, beta = min(3 max(uL - uR, 0), c0));
    kind 2 is the
    dissipation-free centred flux.
    """
    return riemann_given(kind, pL, uL, rhoL, pR, uR, rhoR, c0, 1.0 / c0, 1.0 / (rhoL + rhoR))


@njit(cache=True, inline="always")
def riemann_given(kind, pL, uL, rhoL, pR, uR, rhoR, c0, inv_c0, inv_rho_sum):
    """``riemann`` with 1/c0 and 1/(rhoL + rhoR) given (Z = rho c0 divided out)."""
    if kind == 2:
        return 0.5 * (pL + pR), 0.5 * (uL + uR)
    du = uL - uR
    if kind == 1:
        du *= min(3.0 * max(du, 0.0), c0) * inv_c0
    pe = (rhoR * pL + rhoL * pR + rhoL * rhoR * c0 * du) * inv_rho_sum
    ue = (rhoL * uL + rhoR * uR + (pL - pR) * inv_c0) * inv_rho_sum
    return pe, ue

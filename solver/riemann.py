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
def limit_pair(kind, a1, a2, b):
    """``limit(kind, a1, b)`` and ``limit(kind, a2, b)`` (the two sides of a pair share the central
    difference ``b``), with one division instead of two: 1/(d1 d2) gives both 1/d1 and 1/d2."""
    if kind == 3:
        return 0.0, 0.0
    if kind == 0:
        return limit(0, a1, b), limit(0, a2, b)
    on1, on2 = a1 * b > 0.0, a2 * b > 0.0
    if kind == 1:  # van Leer: 2 a b / (a + b)
        n1, n2 = 2.0 * a1 * b, 2.0 * a2 * b
        d1, d2 = a1 + b, a2 + b
    else:  # van Albada: a b (a + b) / (a^2 + b^2)
        n1, n2 = a1 * b * (a1 + b), a2 * b * (a2 + b)
        d1, d2 = a1 * a1 + b * b, a2 * a2 + b * b
    d1 = d1 if on1 else 1.0
    d2 = d2 if on2 else 1.0
    den = d1 * d2
    if not (1e-280 < abs(den) < 1e280):  # the product near under- or overflow: two divisions
        return (n1 / d1 if on1 else 0.0), (n2 / d2 if on2 else 0.0)
    inv = 1.0 / den
    return (n1 * d2 * inv if on1 else 0.0), (n2 * d1 * inv if on2 else 0.0)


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
    if kind == 2:
        return 0.5 * (pL + pR), 0.5 * (uL + uR)
    zl = rhoL * c0
    zr = rhoR * c0
    du = uL - uR
    if kind == 1:
        du *= min(3.0 * max(du, 0.0), c0) / c0
    inv = 1.0 / (zl + zr)
    pe = (zr * pL + zl * pR + zl * zr * du) * inv
    ue = (zl * uL + zr * uR + pL - pR) * inv
    return pe, ue

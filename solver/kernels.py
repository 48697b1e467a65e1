"""Smoothing kernels with support radius 2h, selected by integer code (see names.py).

Each returns W(r) or F(r) = W'(r) / r, so that grad_i W_ij = F(r_ij) (r_i - r_j) needs no
division by r.
"""

import math

from numba import njit


@njit(cache=True, inline="always")
def kernel_norm(kind, dims, h):
    """Normalisation constant alpha_d of W = alpha_d f(q) [1/m^d]."""
    if kind == 0:  # Wendland C2: f = (1 - q/2)^4 (2q + 1)
        if dims == 3:
            return 21.0 / (16.0 * math.pi * h**3)
        return 7.0 / (4.0 * math.pi * h**2)
    # cubic B-spline on [0, 2]
    if dims == 3:
        return 1.0 / (math.pi * h**3)
    return 10.0 / (7.0 * math.pi * h**2)


@njit(cache=True, inline="always")
def kernel_w(kind, q, alpha):
    """W at q = r / h (0 for q >= 2)."""
    if q >= 2.0:
        return 0.0
    if kind == 0:
        a = 1.0 - 0.5 * q
        return alpha * a * a * a * a * (2.0 * q + 1.0)
    if q < 1.0:
        return alpha * (1.0 - 1.5 * q * q + 0.75 * q * q * q)
    b = 2.0 - q
    return alpha * 0.25 * b * b * b


@njit(cache=True, inline="always")
def kernel_f(kind, q, alpha, h):
    """F = W'(r) / r at q = r / h [1/m^(d+2)], negative inside the support."""
    if q >= 2.0:
        return 0.0
    if kind == 0:
        a = 1.0 - 0.5 * q
        return -5.0 * alpha * a * a * a * (1.0 / (h * h))
    if q < 1.0:
        return alpha * (-3.0 + 2.25 * q) * (1.0 / (h * h))
    b = 2.0 - q
    return -0.75 * alpha * b * b / (q * h * h)

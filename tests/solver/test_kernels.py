"""Kernel properties on a lattice: normalisation and gradient consistency."""

import numpy as np
import pytest

from solver.kernels import kernel_f, kernel_norm, kernel_w
from solver.names import KERNELS


def lattice_around(dims: int, dr: float, reach: float, jitter: float = 0.0, seed: int = 0) -> np.ndarray:
    n = int(np.ceil(reach / dr)) + 1
    ax = np.arange(-n, n + 1) * dr
    grids = np.meshgrid(*([ax] * dims), indexing="ij")
    pts = np.stack([g.ravel() for g in grids], axis=1)
    rng = np.random.default_rng(seed)
    return pts + jitter * dr * rng.uniform(-1, 1, pts.shape)


@pytest.mark.parametrize("kernel", sorted(KERNELS))
@pytest.mark.parametrize("dims,h_over_dr,tol", [(2, 1.05, 0.035), (2, 1.3, 0.035), (2, 1.5, 0.012), (2, 2.0, 0.002),
                                                (3, 1.05, 0.035), (3, 1.3, 0.035), (3, 1.5, 0.012), (3, 2.0, 0.002)])
def test_partition_of_unity_and_gradient(kernel, dims, h_over_dr, tol):
    """Interior point of a regular lattice: sum W V = 1 and sum (r_j - r_i) x grad W V = I within ``tol``.

    The lattice sums carry a quadrature error that shrinks as h/dr grows: up to ~3% at the
    paper's h/dr = 1.05 (which is why the solver renormalizes its gradients), under 1.2% at
    1.5 and 0.2% at 2.0.
    """
    dr = 0.1
    h = h_over_dr * dr
    k = KERNELS[kernel]
    alpha = kernel_norm(k, dims, h)
    pts = lattice_around(dims, dr, 2 * h)
    r = np.linalg.norm(pts, axis=1)
    w = np.array([kernel_w(k, q, alpha) for q in r / h])
    assert abs(w.sum() * dr**dims - 1.0) < tol
    f = np.array([kernel_f(k, q, alpha, h) if q > 0 else 0.0 for q in r / h])
    grad = -f[:, None] * pts  # grad_i W_ij for r_i = 0, r_j = pts
    m = (pts[:, :, None] * grad[:, None, :]).sum(axis=0) * dr**dims
    assert np.allclose(m, np.eye(dims), atol=tol)
    assert np.allclose(grad.sum(axis=0) * dr**dims, 0.0, atol=1e-12)


@pytest.mark.parametrize("kernel", sorted(KERNELS))
@pytest.mark.parametrize("dims", [2, 3])
def test_gradient_matches_derivative_of_w(kernel, dims):
    """F = W'(r)/r agrees with a centred difference of W to 1e-6 relative, and W = 0 beyond 2h."""
    k = KERNELS[kernel]
    h = 0.7
    alpha = kernel_norm(k, dims, h)
    for q in np.linspace(0.05, 1.95, 39):
        r = q * h
        eps = 1e-6 * h
        dw = (kernel_w(k, (r + eps) / h, alpha) - kernel_w(k, (r - eps) / h, alpha)) / (2 * eps)
        assert kernel_f(k, q, alpha, h) * r == pytest.approx(dw, rel=1e-6, abs=1e-9 * alpha / h)
    assert kernel_w(k, 2.0, alpha) == 0.0 and kernel_f(k, 2.0, alpha, h) == 0.0

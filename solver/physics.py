"""Riemann-SPH right-hand side, in phases: EOS -> gradients -> fluid-fluid -> fluid-wall -> body.

All functions are pure numba kernels over arrays (no I/O, no MPI). Positions and
velocities are (n, 3) in the tank frame; 2D runs keep x = 0. Arrays hold a rank's own
particles first and its ghosts (halo copies) after them: the loops run over the own
particles (the length of the neighbour lists, or of ``dudt``), neighbours index both. ``prm`` is a ``Params``
named tuple; ``frame`` is the tank-frame kinematics array of ``FRAME_LAYOUT``.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import llvmlite.binding as llvm
import numpy as np
from numba import njit, prange

from solver.kernels import kernel_f, kernel_w
from solver.neighbours import column_cells, columns
from solver.riemann import limit, limit_fraction, riemann_given

#: The pair kernels' compilation: fast math without the no-NaN and no-Inf flags (a diverging
#: run is detected from its non-finite values, so those must survive), and numpy's error model
#: (no zero-division check per division). The results stay a function of the neighbour-list
#: order alone, so runs on any number of ranks and restarts stay bit-identical. Nor "arcp"
#: (division by multiplication with a reciprocal): with it, code compiled afresh and the same
#: code loaded from numba's cache gave different round-off (dam-break-2d, 75 steps: other state
#: hashes), so a run resumed on a cold cache was not bit-identical to one on a warm cache. The
#: loop-invariant divisions are written as products with a reciprocal by hand instead. The same
#: happened to the vectorized wall loop with the general acoustic solver between two states of
#: equal pressure and density (``riemann``, where P_E - pm cancels; with "reassoc" the optimizer
#: may do that differently in the two builds, a guess): ``wall_pair`` writes that solver out. The cold-cache test of
#: ``tests/solver/test_restart.py`` (2D and 3D) catches a new case.
PAIR_FASTMATH = frozenset({"nsz", "contract", "afn", "reassoc"})
#: The pair loops' vector width (AVX2, float64) and padding: ``within_support`` pads each list to a
#: multiple of it with self-pairs, so a loop never runs scalar code for its last pairs.
PAIR_VECTOR = 4
# One vector of pairs per loop iteration: LLVM's default interleaves two or four (8-16 pairs an
# iteration) and, for lists of 20-50 entries, leaves a scalar remainder that cost more than the
# interleaving gained (3D h/dr 1.05 ``fluid_forces``: 119 instructions per pair in the vector
# loop at interleave 2, 82 at 1, about 200 in the scalar loop). The option is LLVM's and applies
# to every numba function compiled in the process; it is set when this module is imported,
# before any solver kernel is compiled (the other modules' kernels are compiled without fast math:
# their floating-point sums keep their order, so their results do not depend on it).
llvm.set_option("", "-force-vector-interleave=1")
pair_kernel = njit(cache=True, parallel=True, fastmath=set(PAIR_FASTMATH), error_model="numpy")
serial_pair_kernel = njit(cache=True, fastmath=set(PAIR_FASTMATH), error_model="numpy")

#: "riemann-lowdiss" wall: the impedance rho c0 du/2 is scaled by min(K du, c0)/c0
WALL_LOWDISS_K = 30.0

#: frame[0:3] gravity in the tank frame, [3:6] pivot acceleration (tank axes),
#: [6:9] angular velocity omega, [9:12] angular acceleration, [12:15] pivot position
FRAME_LAYOUT = ("g", "a_pivot", "omega", "domega", "pivot")


class Params(NamedTuple):
    dims: int
    kernel: int
    riemann: int
    limiter: int
    wall: int
    h: float
    alpha: float  # kernel normalisation [1/m^d]
    c0: float
    rho0: float
    mu: float
    smag: float  # rho0 (Cs dr)^2, eq. (7) [kg/m]
    kvisc: float  # K = 2 (n + 2), eq. (7)


@njit(cache=True, inline="always")
def pair_vector(pa, i, pb, j):
    """d = r_j - r_i between point i of ``pa`` and point j of ``pb``, and |d|^2."""
    dx = pb[j, 0] - pa[i, 0]
    dy = pb[j, 1] - pa[i, 1]
    dz = pb[j, 2] - pa[i, 2]
    return dx, dy, dz, dx * dx + dy * dy + dz * dz


@njit(cache=True)
def count_within(pa, pb, start, lst, r2max):
    """How many entries of the Verlet lists (``start``, ``lst``: the neighbours in ``pb`` of the
    points ``pa``) lie within |r_j - r_i|^2 < ``r2max``; without a temporary per entry (the
    bench's memory figure is the run's own)."""
    c = 0
    for i in range(start.shape[0] - 1):
        for k in range(start[i], start[i + 1]):
            if pair_vector(pa, i, pb, lst[k])[3] < r2max:
                c += 1
    return c


@njit(cache=True, inline="always")
def plane_pair_vector(three, pa, i, pb, j):
    """``pair_vector``; with ``three`` False (a 2D run, x = 0) d_x is 0 and x is never loaded."""
    if three:
        return pair_vector(pa, i, pb, j)
    dy = pb[j, 1] - pa[i, 1]
    dz = pb[j, 2] - pa[i, 2]
    return 0.0, dy, dz, dy * dy + dz * dz


@njit(cache=True, inline="always")
def dot3(three, a, i, x, y, z):
    """a[i, 0:3] . (x, y, z); with ``three`` False a[i, 1:3] . (y, z) (x is 0 in 2D)."""
    if three:
        return a[i, 0] * x + a[i, 1] * y + a[i, 2] * z
    return a[i, 1] * y + a[i, 2] * z


@njit(cache=True, parallel=True)
def eos(vol, mass, rho0, c0, rho, p):
    """rho = m / V and p = c0^2 (rho - rho0), eq. (2) and (6)."""
    for i in prange(vol.shape[0]):
        rho[i] = mass[i] / vol[i]
        p[i] = c0 * c0 * (rho[i] - rho0)


@njit(cache=True, inline="always")
def _inverse_sym3(a00, a01, a02, a11, a12, a22):
    """Inverse of a symmetric 3x3 matrix; identity when it is near-singular (free surface)."""
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    if det < 0.05:
        return 1.0, 0.0, 0.0, 1.0, 0.0, 1.0
    inv = 1.0 / det
    return (c00 * inv, c01 * inv, c02 * inv, (a00 * a22 - a02 * a02) * inv,
            (a01 * a02 - a00 * a12) * inv, (a00 * a11 - a01 * a01) * inv)


@njit(cache=True, inline="always")
def _inverse_sym2(a11, a12, a22):
    """``_inverse_sym3`` of the 2D matrix (a00 = 1, a01 = a02 = 0): its (1, 2) block."""
    det = a11 * a22 - a12 * a12
    if det < 0.05:
        return 1.0, 0.0, 1.0
    inv = 1.0 / det
    return a22 * inv, -a12 * inv, a11 * inv


@njit(cache=True, inline="always")
def _sym3_times(m, b0, b1, b2):
    """M b for the symmetric 3x3 matrix M = (m00, m01, m02, m11, m12, m22) (``_inverse_sym3``'s order)."""
    return (m[0] * b0 + m[1] * b1 + m[2] * b2, m[1] * b0 + m[3] * b1 + m[4] * b2,
            m[2] * b0 + m[4] * b1 + m[5] * b2)


@njit(cache=True, inline="always")
def _moments(m00, m01, m02, m11, m12, m22, dx, dy, dz, gx, gy, gz):
    """The six entries of sum d (x) g (symmetric) with one more pair added."""
    return m00 + dx * gx, m01 + dx * gy, m02 + dx * gz, m11 + dy * gy, m12 + dy * gz, m22 + dz * gz


@njit(cache=True, inline="always")
def quadratic(three, g, i, dx, dy, dz):
    """d^T G d with G = ``g[i]`` (row-major 3x3, as gradu); in 2D (``three`` False) its (y, z) block."""
    if three:
        return (dx * (g[i, 0] * dx + g[i, 1] * dy + g[i, 2] * dz) + dy * (g[i, 3] * dx + g[i, 4] * dy + g[i, 5] * dz)
                + dz * (g[i, 6] * dx + g[i, 7] * dy + g[i, 8] * dz))
    return dy * (g[i, 4] * dy + g[i, 5] * dz) + dz * (g[i, 7] * dy + g[i, 8] * dz)


class PairKernels(NamedTuple):
    """The fluid-fluid pair loops of one dims and scheme, compiled apart (``pair_kernels``)."""

    within_support: object
    gradients: object
    fluid_forces: object


@functools.cache
def pair_kernels(dims: int, kernel: int, solver: int, limiter: int, balance: int = 0) -> PairKernels:
    """The fluid-fluid pair loops compiled for one scheme: ``dims``, and the ``Params`` codes of the
    kernel, Riemann solver and limiter as constants (so ``fluid_forces`` meets no branch on them
    per pair, and its divisions can share one). In 2D (x = 0) no x component is loaded or
    computed. Each scheme's closures are numba functions of their own, cached apart (numba's
    cache keys include the closure's values); a scheme compiles in about 3 s on first use.
    ``Params`` still carries the codes: the loops use these constants instead. ``balance`` is the
    code of ``resolution.balance`` (``names.BALANCE``): with 1 the pressure's hydrostatic jump is
    taken out of the limited reconstruction (``fluid_forces``)."""
    three = dims == 3
    balanced = balance == 1

    @pair_kernel
    def within_support(pa, pb, start, lst, r2max, out_start, out, end, pad):
        """The entries of the Verlet lists (``start``, ``lst``: the neighbours in ``pb`` of the points
        ``pa``, search radius 2h + skin) that lie within the support, |r_j - r_i|^2 < ``r2max``,
        in list order: written to ``out[out_start[i]:end[i]]``, followed by self-pairs (index i;
        ``pa`` is ``pb``) up to a multiple of ``pad`` entries (a power of two; 1: none). A segment
        of ``out`` holds its Verlet list rounded up to ``pad`` (``Simulation._alloc_support``).

        Called once per step with the step's reach (2h plus the displacement bound), or at every
        stage with 2h in fast flow (``Simulation.advance``), so that the pair kernels visit only the
        pairs that can interact (of the skin lists' entries about 40 % cannot); the kernels still
        test the support (``kernel_f`` is zero beyond it). The padding fills the pair loops'
        vectors (``PAIR_VECTOR``): a self-pair (d = 0) adds exact zeros, and the loop never falls
        back to scalar code for the last few pairs of a list.
        """
        for i in prange(start.shape[0] - 1):
            c = out_start[i]
            for k in range(start[i], start[i + 1]):
                j = lst[k]
                dx, dy, dz, r2 = plane_pair_vector(three, pa, i, pb, np.uint64(j))
                # branch-free: every entry is written at the next free slot, which advances only
                # for a pair within the support (a slot not past k, so inside i's segment)
                out[c] = j
                c += r2 < r2max
            # to the next multiple of pad (a power of two: a mask, no integer division per particle)
            stop = out_start[i] + ((c - out_start[i] + pad - 1) & -pad)
            for m in range(c, stop):
                out[m] = i
            end[i] = stop

    @pair_kernel
    def gradients(pos, vel, vol, p, nstart, nend, nlist, prm, gradp, gradu, mut):
        """Renormalized gradients of p and u, and the Smagorinsky viscosity mu_T of eq. (7), over
        the stage's pairs (``within_support``: particle i's in ``nlist[nstart[i]:nend[i]]``); a
        pair beyond the support adds exact zeros (``kernel_f`` is 0 there). In 2D the x row and
        column of both gradients are 0."""
        inv_h = 1.0 / prm.h
        for i in prange(nstart.shape[0] - 1):
            m00 = m01 = m02 = m11 = m12 = m22 = 0.0
            bp0 = bp1 = bp2 = 0.0
            bx0 = bx1 = bx2 = by0 = by1 = by2 = bz0 = bz1 = bz2 = 0.0
            for k in range(nstart[i], nend[i]):
                # unsigned: numba adds no negative-index wrap-around to each of j's loads
                j = np.uint64(nlist[k])
                dx, dy, dz, r2 = plane_pair_vector(three, pos, i, pos, j)
                # grad_i W V_j = F (r_i - r_j) V_j = g d, with d = r_j - r_i and g = -F V_j
                f = -kernel_f(kernel, math.sqrt(r2) * inv_h, prm.alpha, prm.h) * vol[j]
                # unrolled per component: scalars stay in registers (a per-particle scratch
                # array in this loop allocated on every iteration)
                gy, gz = f * dy, f * dz
                dp = p[j] - p[i]
                duy = vel[j, 1] - vel[i, 1]
                duz = vel[j, 2] - vel[i, 2]
                if three:
                    gx = f * dx
                    m00, m01, m02, m11, m12, m22 = _moments(m00, m01, m02, m11, m12, m22, dx, dy, dz, gx, gy, gz)
                    bp0 += dp * gx
                    du = vel[j, 0] - vel[i, 0]
                    bx0 += du * gx
                    bx1 += du * gy
                    bx2 += du * gz
                    by0 += duy * gx
                    bz0 += duz * gx
                else:
                    m11 += dy * gy
                    m12 += dy * gz
                    m22 += dz * gz
                bp1 += dp * gy
                bp2 += dp * gz
                by1 += duy * gy
                by2 += duy * gz
                bz1 += duz * gy
                bz2 += duz * gz
            if three:
                l3 = _inverse_sym3(m00, m01, m02, m11, m12, m22)
                gradp[i, 0], gradp[i, 1], gradp[i, 2] = _sym3_times(l3, bp0, bp1, bp2)
                gradu[i, 0], gradu[i, 1], gradu[i, 2] = _sym3_times(l3, bx0, bx1, bx2)
                gradu[i, 3], gradu[i, 4], gradu[i, 5] = _sym3_times(l3, by0, by1, by2)
                gradu[i, 6], gradu[i, 7], gradu[i, 8] = _sym3_times(l3, bz0, bz1, bz2)
            else:
                l11, l12, l22 = _inverse_sym2(m11, m12, m22)
                gradp[i, 0] = 0.0
                gradp[i, 1] = l11 * bp1 + l12 * bp2
                gradp[i, 2] = l12 * bp1 + l22 * bp2
                for c in range(4):
                    gradu[i, c] = 0.0
                gradu[i, 4] = l11 * by1 + l12 * by2
                gradu[i, 5] = l12 * by1 + l22 * by2
                gradu[i, 6] = 0.0
                gradu[i, 7] = l11 * bz1 + l12 * bz2
                gradu[i, 8] = l12 * bz1 + l22 * bz2
            # ||D|| = sqrt(2 D:D), D = (grad u + grad u^T) / 2
            dd = 0.0
            for a in range(0 if three else 1, 3):
                for c in range(0 if three else 1, 3):
                    s = 0.5 * (gradu[i, 3 * a + c] + gradu[i, 3 * c + a])
                    dd += s * s
            mut[i] = prm.smag * math.sqrt(2.0 * dd)

    @pair_kernel
    def fluid_forces(pos, vel, vol, rho, p, gradp, gradu, mut, nstart, nend, nlist, prm, fb, dudt, dvdt):
        """Fluid-fluid part of eq. (6) and (7): writes du/dt and dV/dt (pairs as in ``gradients``).
        ``fb`` the body force per unit mass of each particle (read when the scheme is balanced).

        MUSCL states along e = d / r at the pair midpoint, the limiters (homogeneous of degree 1)
        taking the differences along d and their results scaled by 1/r.

        The pair loop has no branch and no conditional load, so it compiles to packed (AVX2)
        code, four pairs at a time (``python -m tests.bench.pair_codegen``), one vector per
        iteration over a list padded to whole vectors (``within_support``): its sums are
        reassociated (``PAIR_FASTMATH``) in an order fixed by the length of i's list, so results
        stay a function of the list order. With the pairs in vectors the seven divisions are
        packed too and cost less than sharing one (2.3x over the scalar loop that shared them).
        """
        r2max = 4.0 * prm.h * prm.h
        inv_h, inv_c0, lim = 1.0 / prm.h, 1.0 / prm.c0, limiter
        for i in prange(nstart.shape[0] - 1):
            ax = ay = az = 0.0
            dv = 0.0
            for k in range(nstart[i], nend[i]):
                j = np.uint64(nlist[k])  # unsigned, as in ``gradients``
                dx, dy, dz, r2 = plane_pair_vector(three, pos, i, pos, j)
                # branch-free (the loop vectorizes): a pair beyond the support or at r = 0 is
                # evaluated at a safe r and adds exact zeros (gw = 0)
                inside = 1.0 if (r2 < r2max) & (r2 > 0.0) else 0.0
                r = math.sqrt(r2 if r2 > 0.0 else r2max)
                # MUSCL: left state from i, right from j, slopes limited against the central differences
                # balanced: the pair's hydrostatic jump hyd = rho f.d (f at the midpoint, the mean of
                # i's and j's) is taken out before the limited reconstruction and put back after it,
                # so the limiter acts on the dynamic pressure only: a clipped slope (a*b <= 0 reads
                # first order) no longer diffuses the hydrostatic part through the Riemann solver's
                # (pL - pR) / (rho c0) into dV/dt (names.BALANCE)
                hyd = 0.0
                if balanced:
                    hyd = 0.25 * (rho[i] + rho[j]) * (dot3(three, fb, i, dx, dy, dz) + dot3(three, fb, j, dx, dy, dz))
                dpc = p[j] - p[i] - hyd
                n1, d1 = limit_fraction(lim, dot3(three, gradp, i, dx, dy, dz) - hyd, dpc)
                n2, d2 = limit_fraction(lim, dot3(three, gradp, j, dx, dy, dz) - hyd, dpc)
                vi, vj = dot3(three, vel, i, dx, dy, dz), dot3(three, vel, j, dx, dy, dz)  # u . d
                duc = vj - vi
                n3, d3 = limit_fraction(lim, quadratic(three, gradu, i, dx, dy, dz), duc)
                n4, d4 = limit_fraction(lim, quadratic(three, gradu, j, dx, dy, dz), duc)
                ma, mb = mut[i], mut[j]
                msum = ma + mb
                i1, i2, i3, i4, i_r = 1.0 / d1, 1.0 / d2, 1.0 / d3, 1.0 / d4, 1.0 / r
                i_rho, i_m = 1.0 / (rho[i] + rho[j]), 1.0 / (msum if msum > 0.0 else 1.0)
                pl = p[i] + 0.5 * (n1 * i1 + hyd)
                pr = p[j] - 0.5 * (n2 * i2 + hyd)
                ui = vi * i_r
                ul = ui + 0.5 * n3 * i3 * i_r
                ur = (vj - 0.5 * n4 * i4) * i_r
                pe, ue = riemann_given(solver, pl, ul, rho[i], pr, ur, rho[j], prm.c0, inv_c0, i_rho)
                # |grad_i W| V_j; grad_i W = gw e
                gw = -kernel_f(kernel, r * inv_h, prm.alpha, prm.h) * r * vol[j] * inside
                # eq. (7): (mu + mu_ij^T) pi_ij, pi_ij = u_ij . r_ij / r^2 = duc / r^2 (mu_T >= 0)
                visc = prm.kvisc * (prm.mu + 2.0 * ma * mb * i_m) * duc * i_r * i_r
                # eq. (6): du_i/dt = -(2/rho_i) sum P_E grad W V_j ; dV_i/dt = 2 V_i sum (u_E - u_i).grad W V_j
                s = (-2.0 * pe + visc) * gw * i_r  # along d
                if three:
                    ax += s * dx
                ay += s * dy
                az += s * dz
                dv += (ue - ui) * gw
            inv_rho = 1.0 / rho[i]
            dudt[i, 0] = ax * inv_rho
            dudt[i, 1] = ay * inv_rho
            dudt[i, 2] = az * inv_rho
            dvdt[i] = 2.0 * vol[i] * dv

    return PairKernels(within_support, gradients, fluid_forces)


@njit(cache=True, inline="always")
def frame_force(frame, x, y, z, vx, vy, vz, coriolis):
    """Body force per unit mass in the tank frame: gravity and fictitious forces.

    f = g - a_pivot - domega x s - omega x (omega x s) - 2 omega x u,  s = r - pivot.
    """
    sx, sy, sz = x - frame[12], y - frame[13], z - frame[14]
    wx, wy, wz = frame[6], frame[7], frame[8]
    ax_, ay_, az_ = frame[9], frame[10], frame[11]
    # omega x s
    cx, cy, cz = wy * sz - wz * sy, wz * sx - wx * sz, wx * sy - wy * sx
    fx = frame[0] - frame[3] - (ay_ * sz - az_ * sy) - (wy * cz - wz * cy)
    fy = frame[1] - frame[4] - (az_ * sx - ax_ * sz) - (wz * cx - wx * cz)
    fz = frame[2] - frame[5] - (ax_ * sy - ay_ * sx) - (wx * cy - wy * cx)
    if coriolis:
        fx -= 2.0 * (wy * vz - wz * vy)
        fy -= 2.0 * (wz * vx - wx * vz)
        fz -= 2.0 * (wx * vy - wy * vx)
    return fx, fy, fz


@njit(cache=True, inline="always")
def wall_normal_velocity(wall, un, s, gradu, i, nx, ny, nz):
    """Wall-normal velocity of particle i reconstructed at the wall plane [m/s].

    ``wall`` 1 (first order) and 2 (low dissipation) take the particle's own u.n. ``wall`` 0
    (MUSCL) extrapolates it over the distance ``s`` to the plane with the normal derivative n.grad(u.n), limited
    by minmod against u.n itself so that the wall value lies between 0 and u.n (a larger
    correction would reverse the jump and push water into the wall),
    so a smooth field that already satisfies u.n = 0 at the wall meets no velocity jump
    (the impedance term rho c0 u.n of the first-order wall damps gravity waves), while
    water arriving at the wall uniformly (n.grad(u.n) ~ 0) keeps its full jump and its
    water-hammer pressure.
    """
    if wall != 0:
        return un
    dn = 0.0  # n^T (grad u) n
    for a in range(3):
        na = nx if a == 0 else (ny if a == 1 else nz)
        dn += na * (gradu[i, 3 * a] * nx + gradu[i, 3 * a + 1] * ny + gradu[i, 3 * a + 2] * nz)
    return un - limit(0, s * dn, un)


@njit(cache=True, inline="always")
def wall_pressure(p, rho, gradp, i, fx, fy, fz, nx, ny, nz, dx, dy, dz):
    """Pressure at the midpoint between particle i and a boundary particle (d = r_w - r_i).

    Linear extrapolation of the particle's pressure: along the wall with its own gradient
    (the dynamic pressure of a wave varies along a wall, and a boundary that carried only
    the particle's pressure would give the particles next to it a fraction of the
    along-wall gradient: a shear that makes spurious vorticity), across the wall with the
    free-slip condition dp/dn = rho f.n.
    """
    dn = dx * nx + dy * ny + dz * nz
    gn = gradp[i, 0] * nx + gradp[i, 1] * ny + gradp[i, 2] * nz
    gd = gradp[i, 0] * dx + gradp[i, 1] * dy + gradp[i, 2] * dz
    return p + 0.5 * (gd - gn * dn + rho * (fx * nx + fy * ny + fz * nz) * dn)


def wall_forces(pos, vel, vol, rho, p, gradp, gradu, wpos, wnrm, woff, wvol, wstart, wend, wlist, prm, frame, dudt,
                dvdt):
    """Fluid-wall interactions with fixed boundary particles (free slip).

    The wall state mirrors particle i about the wall plane of the boundary particle
    (inward normal n, plane n.r = woff): u_R = u_i - 2 (u_w.n) n, so only the wall-normal
    velocity makes a jump (free slip; the wall is at rest in the tank frame), with u_w.n
    the particle's normal velocity reconstructed at the plane (``wall_normal_velocity``).
    Both sides carry the pressure of the midpoint: ``riemann-first-order`` takes the
    quasi-static p_i + rho_i f.(r_w - r_i)/2, ``riemann-muscl`` extrapolates along the wall
    with the particle's gradient (``wall_pressure``); a still tank keeps its hydrostatic
    pressure up to the wall either way, while an approaching particle meets the acoustic
    impedance rho c0 u. ``riemann-lowdiss`` is the first-order wall with its impedance part
    scaled by min(K du, c0)/c0, K = ``WALL_LOWDISS_K`` = 30 (the ``acoustic-lowdiss`` solver
    uses 3; with 3 the pressure next to a wall rings after an impact): an impact (a jump
    above c0/K) keeps its water hammer, a wave's slow wall-normal motion next to the wall
    meets almost none. Water separates from a wall instead of sticking to it, so the wall
    pressure is clipped at zero. The fluid-wall flux is the wall model's, whatever the
    fluid-fluid solver: impermeability needs its normal-velocity jump. There is no wall shear.

    Dispatches to the loop compiled for ``prm``'s dims, kernel and wall model (``wall_kernel``).
    """
    wall_kernel(prm.dims, prm.kernel, prm.wall)(pos, vel, vol, rho, p, gradp, gradu, wpos, wnrm, woff, wvol, wstart,
                                                wend, wlist, prm, frame, dudt, dvdt)


@functools.cache
def wall_kernel(dims: int, kernel: int, wall: int):
    """``wall_forces`` compiled for one dims, kernel and wall model (constants of the closure, as
    in ``pair_kernels``), so the pair loop has no branch on them and vectorizes; in 2D (x = 0)
    the x component of the acceleration is not accumulated."""
    three = dims == 3

    @pair_kernel
    def wall_forces_loop(pos, vel, vol, rho, p, gradp, gradu, wpos, wnrm, woff, wvol, wstart, wend, wlist, prm, frame,
                         dudt, dvdt):
        """``wall_forces`` (adds to ``dudt``, ``dvdt``). The pair loop has no branch: a pair beyond
        the support adds exact zeros (``wall_pair``'s gw is 0 there)."""
        r2max = 4.0 * prm.h * prm.h
        inv_h, inv_c0 = 1.0 / prm.h, 1.0 / prm.c0
        for i in prange(wstart.shape[0] - 1):
            fx, fy, fz = frame_force(frame, pos[i, 0], pos[i, 1], pos[i, 2], 0.0, 0.0, 0.0, False)
            ax = ay = az = 0.0
            dv = 0.0
            for k in range(wstart[i], wend[i]):
                w = np.uint64(wlist[k])
                inside, pe, ue, ul, un, uw, ex, ey, ez, gw = wall_pair(
                    wall, kernel, pos, vel, rho, p, gradp, gradu, wpos, wnrm, woff, wvol, prm, inv_h, inv_c0, fx, fy,
                    fz, r2max, i, w)
                nx, ny, nz = wnrm[w, 0], wnrm[w, 1], wnrm[w, 2]
                s = -2.0 * pe * gw
                if three:
                    ax += s * ex
                ay += s * ey
                az += s * ez
                # the volume follows the mirror of the particle's own normal velocity: the wall
                # compresses an approaching particle as a fluid neighbour would, whatever the
                # reconstruction made of the impedance term
                dv += (ue - ul - (un - uw) * (nx * ex + ny * ey + nz * ez)) * gw
            inv_rho = 1.0 / rho[i]
            dudt[i, 0] += ax * inv_rho
            dudt[i, 1] += ay * inv_rho
            dudt[i, 2] += az * inv_rho
            dvdt[i] += 2.0 * vol[i] * dv

    return wall_forces_loop


@njit(cache=True, inline="always")
def wall_pair(wall, kernel, pos, vel, rho, p, gradp, gradu, wpos, wnrm, woff, wvol, prm, inv_h, inv_c0, fx, fy, fz,
              r2max, i, w):
    """The fluid-wall pair (i, w) of ``wall_forces`` for the wall model ``wall`` and ``kernel``
    (``Params`` codes): (inside: 1.0 within the support, else 0.0; P_E clipped at zero, U_E, u_L,
    u.n, u_w.n, e = unit vector from i to w, |grad W| V_w, which is 0 outside the support).

    Branch-free, so that the loops over a particle's wall pairs vectorize: a pair outside the
    support is evaluated at a safe distance and carries gw = 0. The wall pushes particle i with
    2 P_E |grad W| V_w V_i along -e; ``wall_load`` sums the reaction onto the wall with the same
    pairs.
    """
    dx, dy, dz, r2 = pair_vector(pos, i, wpos, w)
    inside = 1.0 if (r2 < r2max) & (r2 > 0.0) else 0.0
    r = math.sqrt(r2 if r2 > 0.0 else r2max)
    inv_r = 1.0 / r
    ex, ey, ez = dx * inv_r, dy * inv_r, dz * inv_r
    nx, ny, nz = wnrm[w, 0], wnrm[w, 1], wnrm[w, 2]
    gw = -kernel_f(kernel, r * inv_h, prm.alpha, prm.h) * r * wvol[w] * inside
    ul = vel[i, 0] * ex + vel[i, 1] * ey + vel[i, 2] * ez
    un = vel[i, 0] * nx + vel[i, 1] * ny + vel[i, 2] * nz
    s = max(nx * pos[i, 0] + ny * pos[i, 1] + nz * pos[i, 2] - woff[w], 0.0)
    uw = wall_normal_velocity(wall, un, s, gradu, i, nx, ny, nz)
    ur = ul - 2.0 * uw * (nx * ex + ny * ey + nz * ez)
    if wall == 0:
        pm = wall_pressure(p[i], rho[i], gradp, i, fx, fy, fz, nx, ny, nz, dx, dy, dz)
    else:
        pm = p[i] + 0.5 * rho[i] * (fx * dx + fy * dy + fz * dz)
    # the acoustic solver with both sides at (pm, rho_i): P_E = pm + rho_i c0 (u_L - u_R) / 2,
    # U_E = (u_L + u_R) / 2, written out (nothing for the optimizer to cancel)
    du = ul - ur
    imp = 0.5 * rho[i] * prm.c0 * du
    if wall == 2:  # the impedance part scaled by min(K du, c0) / c0
        imp *= min(WALL_LOWDISS_K * max(du, 0.0), prm.c0) * inv_c0
    pe = max(pm + imp, 0.0)  # a wall pushes but never holds water in tension
    ue = 0.5 * (ul + ur)
    return inside, pe, ue, ul, un, uw, ex, ey, ez, gw


@serial_pair_kernel
def wall_load(pos, vel, vol, mass, rho, p, gradp, gradu, wpos, wnrm, woff, wvol, wstart, wlist, prm, frame,
              map_start, map_point, map_weight, plane_normals, plane_offsets, plane_start, plane_points, points,
              t1, t2, scale, dr, reach, strength, quantum, out):
    """Normal load of the wall on each sensor point, from the wall model's own forces [in ``quantum``].

    What the wall applies: the reaction of every fluid-wall pair of ``wall_forces``,
    2 P_E |grad W| V_w V_i (-e.n_w), onto the boundary particles behind a sensor point, and
    of ``wall_repulsion`` (mass x acceleration) of the particles within ``reach`` of its
    plane, each spread along the wall with the hat weights of the boundary lattice (the
    CSR map boundary particle -> (sensor point, weight), built by the caller; the weights of
    a point's columns sum to one). Sums are integer multiples of ``quantum`` (each
    contribution rounded to it), so that the result does not depend on the order of the
    particles, nor on how they are split over ranks: ranks add their own particles' ``out``.
    Loops over the first ``wstart.shape[0] - 1`` particles (a rank's own).
    """
    r2max = 4.0 * prm.h * prm.h
    inv_h, inv_c0 = 1.0 / prm.h, 1.0 / prm.c0
    inv_q = 1.0 / quantum
    big = 4.0e18
    for i in range(wstart.shape[0] - 1):
        a0, a1 = wstart[i], wstart[i + 1]
        if a0 == a1:
            continue
        fx, fy, fz = frame_force(frame, pos[i, 0], pos[i, 1], pos[i, 2], 0.0, 0.0, 0.0, False)
        for k in range(a0, a1):
            w = wlist[k]
            b0, b1 = map_start[w], map_start[w + 1]
            if b0 == b1:
                continue
            inside, pe, ue, ul, un, uw, ex, ey, ez, gw = wall_pair(
                prm.wall, prm.kernel, pos, vel, rho, p, gradp, gradu, wpos, wnrm, woff, wvol, prm, inv_h, inv_c0,
                fx, fy, fz, r2max, i, w)
            if inside == 0.0 or pe == 0.0:
                continue
            load = pair_load(pe, gw, vol[i], ex, ey, ez, wnrm, w)
            for m in range(b0, b1):
                out[map_point[m]] += _quantize(map_weight[m] * load * inv_q, big)
        for q in range(plane_normals.shape[0]):
            nx, ny, nz = plane_normals[q, 0], plane_normals[q, 1], plane_normals[q, 2]
            s = nx * pos[i, 0] + ny * pos[i, 1] + nz * pos[i, 2] - plane_offsets[q]
            if s >= reach:
                continue
            x = 1.0 - max(s, 0.0) * (1.0 / reach)
            f = mass[i] * strength * x * x
            for m in range(plane_start[q], plane_start[q + 1]):
                c = plane_points[m]
                wgt = _hat(pos[i, 0] - points[c, 0], pos[i, 1] - points[c, 1], pos[i, 2] - points[c, 2], t1, t2, c, dr)
                if wgt > 0.0:
                    out[c] += _quantize(wgt * scale[c] * f * inv_q, big)


@serial_pair_kernel
def uniform_wall_load(wpos, wnrm, woff, wvol, sel, pts, vol, prm, out):
    """Normal load of each boundary particle ``sel[k]`` from fluid points ``pts`` (volume ``vol``)
    at rest in a uniform unit pressure and no body force: ``wall_load``'s pair sum with the
    state that gives P_E = 1."""
    r2max = 4.0 * prm.h * prm.h
    inv_h, inv_c0 = 1.0 / prm.h, 1.0 / prm.c0
    n = pts.shape[0]
    vel, gradp, gradu = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 9))
    rho, p = np.ones(n), np.ones(n)
    for k in range(sel.shape[0]):
        w = sel[k]
        acc = 0.0
        for i in range(n):
            inside, pe, ue, ul, un, uw, ex, ey, ez, gw = wall_pair(
                prm.wall, prm.kernel, pts, vel, rho, p, gradp, gradu, wpos, wnrm, woff, wvol, prm, inv_h, inv_c0,
                0.0, 0.0, 0.0, r2max, i, w)
            if inside != 0.0:
                acc += pair_load(pe, gw, vol, ex, ey, ez, wnrm, w)
        out[k] = acc


@njit(cache=True, inline="always")
def pair_load(pe, gw, vol_i, ex, ey, ez, wnrm, w):
    """The normal load on boundary particle w of its pair with a fluid particle of volume
    ``vol_i``: the reaction 2 P_E |grad W| V_w V_i (-e.n_w) of the wall's push."""
    return -2.0 * pe * gw * vol_i * (ex * wnrm[w, 0] + ey * wnrm[w, 1] + ez * wnrm[w, 2])


@njit(cache=True, inline="always")
def _hat(dx, dy, dz, t1, t2, c, dr):
    """Hat weight of the boundary lattice along a wall: prod over the wall's axes of (1 - |d.t|/dr)+."""
    a = abs(dx * t1[c, 0] + dy * t1[c, 1] + dz * t1[c, 2]) * (1.0 / dr)
    b = abs(dx * t2[c, 0] + dy * t2[c, 1] + dz * t2[c, 2]) * (1.0 / dr)
    if a >= 1.0 or b >= 1.0:
        return 0.0
    return (1.0 - a) * (1.0 - b)


@njit(cache=True, inline="always")
def _quantize(x, big):
    if not (abs(x) < big):  # non-finite or absurd: the divergence check stops the run
        return 0
    return int(math.floor(x + 0.5))


@njit(cache=True, parallel=True)
def wall_repulsion(pos, normals, offsets, reach, strength, dudt):
    """Position-restoring wall term: a particle closer than ``reach`` to a wall plane gets
    strength (1 - s/reach)^2 along the inward normal [m/s^2].

    The Riemann wall carries the pressure but has no memory of position, so particles can
    creep towards a wall (down a chamfer, into a corner). With reach = dr/2 a particle on
    the initial lattice feels nothing; strength = c0^2/dr stops an approach at 0.1 c0
    within about dr/4 while keeping dt = CFL h/c0 inside the stability limit of RK4.
    """
    for i in prange(dudt.shape[0]):
        for k in range(normals.shape[0]):
            s = normals[k, 0] * pos[i, 0] + normals[k, 1] * pos[i, 1] + normals[k, 2] * pos[i, 2] - offsets[k]
            if s < reach:
                x = 1.0 - max(s, 0.0) * (1.0 / reach)
                a = strength * x * x
                dudt[i, 0] += a * normals[k, 0]
                dudt[i, 1] += a * normals[k, 1]
                dudt[i, 2] += a * normals[k, 2]


@njit(cache=True, parallel=True)
def body_forces(pos, vel, frame, dims, dudt):
    """Adds gravity and the fictitious forces of the imposed motion."""
    for i in prange(dudt.shape[0]):
        fx, fy, fz = frame_force(frame, pos[i, 0], pos[i, 1], pos[i, 2], vel[i, 0], vel[i, 1], vel[i, 2], True)
        if dims == 3:
            dudt[i, 0] += fx
        dudt[i, 1] += fy
        dudt[i, 2] += fz


@njit(cache=True, parallel=True)
def body_accel(pos, frame, dims, out):
    """The body force per unit mass at each particle, without the Coriolis part (``frame_force``):
    the hydrostatic pressure gradient is rho times it (the balanced reconstruction of
    ``fluid_forces``)."""
    for i in prange(out.shape[0]):
        fx, fy, fz = frame_force(frame, pos[i, 0], pos[i, 1], pos[i, 2], 0.0, 0.0, 0.0, False)
        out[i, 0] = fx if dims == 3 else 0.0
        out[i, 1] = fy
        out[i, 2] = fz


@njit(cache=True, parallel=True)
def shepard_pressure(points, pos, vol, rho, p, start, grid_origin, cell, shape, prm, frame, wet, out):
    """Pressure at wall points from the fluid: sum_j max(p_j + rho_j f.(r_k - r_j), 0) W V_j / sum W V_j.

    What the wall feels: each particle's pressure extrapolated to the wall point is clipped at
    zero, as the wall force clips the pressure of each fluid-wall pair (a wall pushes but
    never holds water in tension; the particles' own pressures, negative ones included, stay
    in the snapshots). A point whose kernel sum is below ``wet`` (fraction of a half support;
    0: no fluid particle within 2h) reads 0 (dry).
    ``start`` are the cell offsets of the (cell-sorted) fluid arrays at the last rebuild.
    """
    r2max = 4.0 * prm.h * prm.h
    inv = 1.0 / cell
    for k in prange(points.shape[0]):
        px, py, pz = points[k, 0], points[k, 1], points[k, 2]
        x0, x1, y0, y1 = columns(px, py, grid_origin, inv, shape, 2.0 * prm.h)
        sw = 0.0
        sp = 0.0
        for ix in range(x0, x1):
            for iy in range(y0, y1):
                c0, c1 = column_cells(px, py, pz, ix, iy, grid_origin, cell, inv, shape, r2max)
                for j in range(start[c0], start[c1]):
                    dx = px - pos[j, 0]
                    dy = py - pos[j, 1]
                    dz = pz - pos[j, 2]
                    r2 = dx * dx + dy * dy + dz * dz
                    if r2 >= r2max:
                        continue
                    wv = kernel_w(prm.kernel, math.sqrt(r2) * (1.0 / prm.h), prm.alpha) * vol[j]
                    fx, fy, fz = frame_force(frame, pos[j, 0], pos[j, 1], pos[j, 2], 0.0, 0.0, 0.0, False)
                    sw += wv
                    sp += wv * max(p[j] + rho[j] * (fx * dx + fy * dy + fz * dz), 0.0)
        out[k] = sp / sw if sw >= 0.5 * wet and sw > 0.0 else 0.0


@njit(cache=True, inline="always")
def _min_eig_sym(m00, m01, m02, m11, m12, m22, dims):
    """Smallest eigenvalue of a symmetric matrix: the (y, z) block in 2D, the whole in 3D."""
    if dims == 2:
        a, b, c = m11, m12, m22
        return 0.5 * (a + c) - math.sqrt(0.25 * (a - c) * (a - c) + b * b)
    q = (m00 + m11 + m22) / 3.0
    p1 = m01 * m01 + m02 * m02 + m12 * m12
    p2 = (m00 - q) ** 2 + (m11 - q) ** 2 + (m22 - q) ** 2 + 2.0 * p1
    if p2 <= 1e-300:
        return q
    pp = math.sqrt(p2 / 6.0)
    b00, b11, b22 = (m00 - q) / pp, (m11 - q) / pp, (m22 - q) / pp
    b01, b02, b12 = m01 / pp, m02 / pp, m12 / pp
    det = b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02)
    phi = math.acos(min(max(0.5 * det, -1.0), 1.0)) / 3.0
    return q + 2.0 * pp * math.cos(phi + 2.0 * math.pi / 3.0)


@njit(cache=True, inline="always")
def _shift_sums(three, kernel, acc, pos, i, pb, vb, own, k0, k1, lst, prm, inv_h, inv_w_dr):
    """``acc`` plus the pairs of i with the points ``pb`` listed in ``lst[k0:k1]``: the six
    entries of sum d (x) grad_i W V_j (d = r_j - r_i) and sum [1 + R (W / W(dr))^4] grad_i W
    V_j (``shifting_field``); with ``own`` every V_j is V_i (boundary particles: the water
    continued into the wall at particle i's density). Branch-free: a pair beyond the support adds
    exact zeros (W and F are 0 there), and so does i itself (d = 0). In 2D (``three`` False) the x
    entries are not accumulated."""
    m00, m01, m02, m11, m12, m22, tx, ty, tz = acc
    for k in range(k0, k1):
        j = np.uint64(lst[k])
        dx, dy, dz, r2 = plane_pair_vector(three, pos, i, pb, j)
        q = math.sqrt(r2) * inv_h
        f = -kernel_f(kernel, q, prm.alpha, prm.h) * (vb[i] if own else vb[j])
        gy, gz = f * dy, f * dz
        wr = kernel_w(kernel, q, prm.alpha) * inv_w_dr
        c = 1.0 + 0.2 * wr * wr * wr * wr
        if three:
            gx = f * dx
            m00, m01, m02, m11, m12, m22 = _moments(m00, m01, m02, m11, m12, m22, dx, dy, dz, gx, gy, gz)
            tx += c * gx
        else:
            m11, m12, m22 = m11 + dy * gy, m12 + dy * gz, m22 + dz * gz
        ty += c * gy
        tz += c * gz
    return m00, m01, m02, m11, m12, m22, tx, ty, tz


def shifting_field(pos, vol, nstart, nend, nlist, wpos, wstart, wlist, prm, w_dr, lam, dsh):
    """First pass of the particle shifting of delta+-SPH (Sun, Colagrossi, Marrone & Zhang 2017).

    ``lam[i]``: the smallest eigenvalue of sum_j (r_j - r_i) (x) grad_i W_ij V_j over the fluid
    and boundary particles (1 inside the fluid, about 0.5 on a flat free surface, 0.7-0.9
    one layer under it); ``dsh[i]`` = -sum_j [1 + R (W_ij / W(dr))^4] grad_i W_ij V_j, R = 0.2,
    the shift direction before its scale. The boundary particles complete the support, so a
    wall does not read as a free surface and the shift along it is that of full support; they
    count with particle i's volume, else compressed water next to a wall would be pushed off it.
    The fluid pairs of i are ``nlist[nstart[i]:nend[i]]`` (the Verlet lists, or those within the
    support: a pair beyond it adds exact zeros), its wall pairs its Verlet list ``wlist[wstart[i]:
    wstart[i + 1]]``.

    Dispatches to the loop compiled for ``prm``'s dims and kernel (``shift_kernel``).
    """
    shift_kernel(prm.dims, prm.kernel)(pos, vol, nstart, nend, nlist, wpos, wstart, wlist, prm, w_dr, lam, dsh)


@functools.cache
def shift_kernel(dims: int, kernel: int):
    """``shifting_field`` compiled for one dims and kernel (constants of the closure, as in
    ``pair_kernels``). LLVM packs its wall-pair loop; it leaves the fluid-pair loop scalar (its
    cost model: three gathers per pair for little arithmetic), which visits the pairs within the
    support only (``Simulation._shift``)."""
    three = dims == 3

    @pair_kernel
    def shifting_field_loop(pos, vol, nstart, nend, nlist, wpos, wstart, wlist, prm, w_dr, lam, dsh):
        """``shifting_field``."""
        inv_h, inv_w_dr = 1.0 / prm.h, 1.0 / w_dr
        for i in prange(nstart.shape[0] - 1):
            acc = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            acc = _shift_sums(three, kernel, acc, pos, i, pos, vol, False, nstart[i], nend[i], nlist, prm, inv_h,
                              inv_w_dr)
            acc = _shift_sums(three, kernel, acc, pos, i, wpos, vol, True, wstart[i], wstart[i + 1], wlist, prm, inv_h,
                              inv_w_dr)
            m00, m01, m02, m11, m12, m22, tx, ty, tz = acc
            lam[i] = _min_eig_sym(m00, m01, m02, m11, m12, m22, dims)
            dsh[i, 0] = -tx if three else 0.0
            dsh[i, 1] = -ty
            dsh[i, 2] = -tz

    return shifting_field_loop


@njit(cache=True, inline="always")
def _tangential(normals, w, ox, oy, oz, nx, ny, nz):
    """The shift (ox, oy, oz) and the surface normal (nx, ny, nz) without their parts along wall w's normal."""
    wx, wy, wz = normals[w, 0], normals[w, 1], normals[w, 2]
    d = ox * wx + oy * wy + oz * wz
    e = nx * wx + ny * wy + nz * wz
    return ox - d * wx, oy - d * wy, oz - d * wz, nx - e * wx, ny - e * wy, nz - e * wz


@pair_kernel
def shifting(pos, vol, nstart, nend, nlist, prm, lam, dsh, scale, lam_surface, lam_spray, normals, offsets, out):
    """Second pass: the shift dr_i = scale dsh_i (``shifting_field``), scale = CFL Ma (2h)^2.

    A particle is at the free surface when its lambda or a fluid neighbour's (``lam``, ghosts
    included) is below ``lam_surface`` (Sun et al. 2017 take 0.75); there only the part of the
    shift along the surface is kept, the normal n = -grad lambda / |grad lambda| removed
    (grad lambda = sum_j (lambda_j - lambda_i) grad_i W_ij V_j), so the surface is not pushed
    out. Within 2h of a wall plane (``normals``, ``offsets``) the normal part of the nearest
    wall is removed: the wall model alone sets how water lies against a wall (shifted against
    the boundary lattice, compressed water next to a wall would be moved off it or onto it, and
    at the contact line the boundary particles above the water push the surface off the wall);
    within 2h of two walls (a corner) the shift still acts along the nearest one, except at the
    free surface, where the normal parts of every wall within 2h are removed. A
    particle with lambda below ``lam_spray`` (drops, thin jets) is not shifted. The fluid pairs
    are listed as in ``shifting_field``.
    """
    r2max = 4.0 * prm.h * prm.h
    for i in prange(nstart.shape[0] - 1):
        ox, oy, oz = scale * dsh[i, 0], scale * dsh[i, 1], scale * dsh[i, 2]
        if lam[i] < lam_spray:
            ox = oy = oz = 0.0
        else:
            near = lam[i] < lam_surface
            for k in range(nstart[i], nend[i]):
                if near:
                    break
                j = nlist[k]
                if lam[j] < lam_surface:
                    r2 = pair_vector(pos, i, pos, j)[3]
                    near = 0.0 < r2 < r2max
            gx = gy = gz = 0.0  # grad lambda, needed at the surface only
            if near:
                for k in range(nstart[i], nend[i]):
                    j = nlist[k]
                    dx, dy, dz, r2 = pair_vector(pos, i, pos, j)
                    if r2 >= r2max or r2 == 0.0:
                        continue
                    f = -kernel_f(prm.kernel, math.sqrt(r2) * (1.0 / prm.h), prm.alpha, prm.h) * vol[j] * (lam[j] - lam[i])
                    gx += f * dx
                    gy += f * dy
                    gz += f * dz
            # walls within 2h: the wall-normal part removed (from the surface normal too); for an
            # interior particle the nearest wall's only. Removing every near wall's would leave
            # nothing in a 2D corner (two normals span the plane), and a region where nothing
            # shifts fills up with the particles shifted into it from around, at unchanged volumes,
            # until they pair (issue 34). At the surface every near wall's goes, so that a
            # contact line in a corner is not pushed out of the water (the region is open there)
            nx, ny, nz = -gx, -gy, -gz
            near_w, near_s = -1, 2.0 * prm.h
            for w in range(normals.shape[0]):
                sw = normals[w, 0] * pos[i, 0] + normals[w, 1] * pos[i, 1] + normals[w, 2] * pos[i, 2] - offsets[w]
                if sw < 2.0 * prm.h and near:
                    ox, oy, oz, nx, ny, nz = _tangential(normals, w, ox, oy, oz, nx, ny, nz)
                elif sw < near_s:
                    near_w, near_s = w, sw
            if near_w >= 0 and not near:
                ox, oy, oz, nx, ny, nz = _tangential(normals, near_w, ox, oy, oz, nx, ny, nz)
            if near:
                g = math.sqrt(nx * nx + ny * ny + nz * nz)
                if g > 1e-12 * (abs(gx) + abs(gy) + abs(gz)) and g > 0.0:
                    d = (ox * nx + oy * ny + oz * nz) / (g * g)
                    ox, oy, oz = ox - d * nx, oy - d * ny, oz - d * nz
                else:  # no direction left along the surface: a 2D contact line
                    ox = oy = oz = 0.0
        out[i, 0] = ox
        out[i, 1] = oy
        out[i, 2] = oz


@njit(cache=True, inline="always")
def _surface_target(lam, knot_lam, knot_s):
    """The kernel sum a particle of lambda ``lam`` has on a uniform field: ``knot_s`` linear in
    ``knot_lam`` (ascending, ``surface_kernel_sums``), the last knot's (the interior's) above
    it, the first two knots' line continued below the first (a crest, a corner: more exposed than
    a flat surface)."""
    last = knot_lam.shape[0] - 1
    if lam >= knot_lam[last]:
        return knot_s[last]
    k = 0
    while k < last - 1 and lam >= knot_lam[k + 1]:
        k += 1
    a = (lam - knot_lam[k]) / (knot_lam[k + 1] - knot_lam[k])
    return knot_s[k] + a * (knot_s[k + 1] - knot_s[k])


@njit(cache=True, parallel=True)
def volume_consistency(pos, vol, nstart, nend, nlist, prm, lam, lam_min, normals, offsets, knot_lam, knot_s, rate, out):
    """The volume each particle's arrangement says it has, and a relaxation of its volume toward it
    (issue 34: the storm's spreading). ``out[i]`` = 1 + rate (s_t / S_i - 1), S_i = sum_j W_ij V_j
    over the fluid particles (i itself included; no boundary particle is within the support of a
    particle farther than 2h from every wall plane, the only ones relaxed), s_t the sum a uniform field has at particle i's lambda (``lam``,
    ``_surface_target``: the interior's s0 at full support, less toward a free surface, where the
    support is cut and S_i reads low for want of water, not for spreading). 1 where lambda is
    below ``lam_min`` (drops, thin jets: no uniform field to compare with) and within 2h of a wall
    plane (``normals``, ``offsets``): the boundary particles do not complete the sum (on the t = 0
    lattice S_i reads up to 19 % low next to a wall, 4 % 2-3 dr from it). A field whose particles
    stand wider apart than their volumes say (S_i < s_t) has nothing else that sees it: the
    pressure follows V, and a uniformly wider arrangement is balanced as well as the right one (a
    zero-energy mode of the continuity-integrated volumes); at the free surface the same mode packs
    the surface row along the surface (S_i > s_t there). The fluid pairs of i are
    ``nlist[nstart[i]:nend[i]]`` (those within the support)."""
    three = prm.dims == 3
    inv_h = 1.0 / prm.h
    w0 = kernel_w(prm.kernel, 0.0, prm.alpha)
    for i in prange(nstart.shape[0] - 1):
        s = w0 * vol[i]
        near = lam[i] < lam_min
        for w in range(normals.shape[0]):
            dist = normals[w, 0] * pos[i, 0] + normals[w, 1] * pos[i, 1] + normals[w, 2] * pos[i, 2] - offsets[w]
            near = near or dist < 2.0 * prm.h
        if near:
            out[i] = 1.0
            continue
        for k in range(nstart[i], nend[i]):
            j = np.uint64(nlist[k])
            dx, dy, dz, r2 = plane_pair_vector(three, pos, i, pos, j)
            if j != i:  # the lists hold i itself (once or more: it adds zeros to a gradient sum)
                s += kernel_w(prm.kernel, math.sqrt(r2) * inv_h, prm.alpha) * vol[j]
        out[i] = 1.0 + rate * (_surface_target(lam[i], knot_lam, knot_s) / s - 1.0)


def surface_kernel_sums(kernel: int, alpha: float, h: float, dr: float, dims: int) -> tuple[np.ndarray, np.ndarray]:
    """``volume_consistency``'s knots: for each row of a square (cubic) lattice of spacing dr that
    fills the half-space below a flat free surface (row k at depth (k + 1/2) dr), the lambda of
    ``shifting_field`` (the smallest eigenvalue of sum_j (r_j - r_i) (x) grad_i W_ij dr^dims) and
    the kernel sum sum_j W_ij dr^dims, from the surface row to the first at full support, whose
    lambda ends the table (its sum, s0, the interior's). Lambda ascending."""
    m = int(np.ceil(2.0 * h / dr)) + 1
    ax = np.arange(-m, m + 1) * dr
    lams, sums = [], []
    for k in range(m + 1):
        below = (np.arange(0, k + m + 1) - k) * -dr  # z_j - z_i of the rows at or below the surface
        g = np.meshgrid(*([ax] * (dims - 1)), below, indexing="ij")
        d = np.stack([x.ravel() for x in g], axis=1)
        r = np.linalg.norm(d, axis=1) / h
        sums.append(float(sum(kernel_w(kernel, q, alpha) for q in r) * dr**dims))
        f = np.array([kernel_f(kernel, q, alpha, h) for q in r])
        lam = float(np.linalg.eigvalsh(np.einsum("ni,nj,n->ij", d, d, -f) * dr**dims)[0])
        if lams and lam <= lams[-1] + 1e-9:  # the support no longer reaches the surface
            break
        lams.append(lam)
    return np.array(lams), np.array(sums[: len(lams)])


@njit(cache=True, parallel=True)
def close_pair_collisions(pos, vel, n, start, lst, rc, part, out):
    """``out[i]`` for each of the ``n`` own particles: the velocity change of its collisions with
    the fluid particles j closer than ``rc`` whose relative normal velocity (u_i - u_j) . e, e =
    (r_i - r_j) / |r_i - r_j|, is below the parting target v_t = ``part`` (rc - r): 1/2 (v_t -
    (u_i - u_j) . e) e each (equal masses: the pair's relative normal velocity set to v_t, its
    momentum kept), summed over j at the state before any change (Jacobi: j computes the opposite
    change from the same state, on its own rank too). ``part`` = 0: an approach is stopped (an
    inelastic collision), a pair inside rc stays; ``part`` > 0 [1/s]: a pair inside rc is also
    parted, toward rc over 1 / part. The pairs are the Verlet lists ``lst[start[i]:start[i + 1]]``
    (ghosts included, their velocities in ``vel``). A velocity change only: the continuity
    equation sees it, unlike a shift of the position (issue 34). Two particles that come closer
    than about 0.3 dr feel no force from each other (grad W -> 0 as r -> 0) and, without
    shifting, stay paired: where two free surfaces meet at 0.3-0.6 m/s (the storm at 208 s) the
    pressure of the particles behind pushes a stopped pair on to 0.2 dr, and only parting undoes it."""
    rc2 = rc * rc
    for i in prange(n):
        ox = oy = oz = 0.0
        for k in range(start[i], start[i + 1]):
            j = lst[k]
            dx, dy, dz = pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1], pos[i, 2] - pos[j, 2]
            r2 = dx * dx + dy * dy + dz * dz
            if r2 >= rc2 or r2 == 0.0:
                continue
            vr = (vel[i, 0] - vel[j, 0]) * dx + (vel[i, 1] - vel[j, 1]) * dy + (vel[i, 2] - vel[j, 2]) * dz
            # vr and the target, both times r: the pair's relative normal velocity against part (rc - r)
            r = math.sqrt(r2)
            vt = part * (rc - r) * r
            if vr < vt:
                f = 0.5 * (vt - vr) / r2
                ox += f * dx
                oy += f * dy
                oz += f * dz
        out[i, 0] = ox
        out[i, 1] = oy
        out[i, 2] = oz


@njit(cache=True, parallel=True)
def enforce_walls(pos, vel, normals, offsets, margin):
    """Last-resort impermeability: a particle closer than ``margin`` to a wall plane is put
    back at ``margin`` and loses its wall-ward normal velocity (free slip).

    The Riemann wall holds the pressure but has no positional restoring force, so a particle
    squeezed into a corner can creep onto a wall; this keeps every particle inside. Returns
    the number of particles corrected (reported, never hidden).
    """
    count = 0
    for i in prange(pos.shape[0]):
        moved = 0
        for k in range(normals.shape[0]):
            s = normals[k, 0] * pos[i, 0] + normals[k, 1] * pos[i, 1] + normals[k, 2] * pos[i, 2] - offsets[k]
            if s < margin:
                for a in range(3):
                    pos[i, a] += (margin - s) * normals[k, a]
                un = vel[i, 0] * normals[k, 0] + vel[i, 1] * normals[k, 1] + vel[i, 2] * normals[k, 2]
                if un < 0.0:
                    for a in range(3):
                        vel[i, a] -= un * normals[k, a]
                moved = 1
        count += moved
    return count

"""Cell-linked neighbour search producing Verlet lists in CSR form.

Particles are binned on a fixed global grid (cell size >= search radius) and sorted by
(cell, global id); neighbours are then enumerated in a fixed cell order and, inside a
cell, by global id. The order of every pair sum is therefore a property of the particle
configuration, not of the particles' storage order, which later lets MPI ranks and
restarts reproduce the same round-off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange


#: cells per search radius along (x, y, z) in 3D and along (y, z) in 2D. Cells are numbered z
#: fastest, so a column of z cells holds consecutive particles of the cell-sorted arrays and a
#: finer z costs nothing per column: the search cuts each column's z range to the sphere (the
#: circle in 2D) over that column, and skips a column the sphere does not reach. The 3D dam
#: break of ``make bench-peers`` (h/dr 1.5, radius 2.3 h): 487 candidates per particle for 157
#: list entries, against about 930 with 3 x 3 x 3 cells of one radius; 2D 110 for 66.
CELLS_PER_RADIUS = (1, 1, 8)


@dataclass(frozen=True)
class Grid:
    origin: np.ndarray  # (3,) lower corner [m]
    cell: np.ndarray  # (3,) cell size along x, y, z [m]
    shape: tuple[int, int, int]  # cells along x, y, z

    @staticmethod
    def covering(lo: np.ndarray, hi: np.ndarray, radius: float, dims: int,
                 per_radius: tuple[int, int, int] = CELLS_PER_RADIUS) -> "Grid":
        """A grid over [lo, hi] with ``per_radius`` cells per ``radius`` (the search radius)
        along each axis, and a layer of cells beyond each side; one cell along x in 2D."""
        cell = radius / np.asarray(per_radius, dtype=np.float64)
        origin = lo - radius
        n = np.maximum(np.ceil((hi - lo + 2.0 * radius) / cell).astype(np.int64), 1)
        if dims == 2:
            origin = origin.copy()
            cell[0] = radius
            origin[0] = -0.5 * radius
            n[0] = 1
        return Grid(origin.astype(np.float64), cell, (int(n[0]), int(n[1]), int(n[2])))

    @property
    def ncells(self) -> int:
        return self.shape[0] * self.shape[1] * self.shape[2]

    def dims_array(self) -> np.ndarray:
        return np.array(self.shape, dtype=np.int64)


@njit(cache=True, inline="always")
def _index(v, o, inv, n):
    """Cell index of coordinate v along one axis (cells of 1 / ``inv``), clamped to the grid."""
    return min(max(int(np.floor((v - o) * inv)), 0), n - 1)


@njit(cache=True, inline="always")
def cell_coords(x, y, z, origin, inv, shape):
    """Cell coordinates (ix, iy, iz) of a point (``inv``: 1 / the cell sizes), clamped to the grid."""
    return (_index(x, origin[0], inv[0], shape[0]), _index(y, origin[1], inv[1], shape[1]),
            _index(z, origin[2], inv[2], shape[2]))


@njit(cache=True, parallel=True)
def cell_of(pos, origin, cell, shape):
    """Linear cell index of each point, clamped to the grid."""
    n = pos.shape[0]
    out = np.empty(n, dtype=np.int64)
    inv = 1.0 / cell
    for i in prange(n):
        cx, cy, cz = cell_coords(pos[i, 0], pos[i, 1], pos[i, 2], origin, inv, shape)
        out[i] = (cx * shape[1] + cy) * shape[2] + cz
    return out


def sort_order(pos: np.ndarray, gid: np.ndarray, grid: Grid) -> tuple[np.ndarray, np.ndarray]:
    """Permutation sorting points by (cell, gid), and the sorted cell indices."""
    cells = cell_of(pos, grid.origin, grid.cell, grid.dims_array())
    order = np.lexsort((gid, cells))
    return order, cells[order]


def cell_starts(sorted_cells: np.ndarray, ncells: int) -> np.ndarray:
    """CSR offsets of each cell in a cell-sorted point array (length ncells + 1)."""
    return np.searchsorted(sorted_cells, np.arange(ncells + 1)).astype(np.int64)


#: relative widening of the search bounds: a point within the radius is never cut off by the
#: round-off of a bound (those it adds are rejected by the distance test)
_WIDEN = 1.0 + 1e-9


@njit(cache=True, inline="always")
def _gap(v, k, o, c, n):
    """Distance from v to cell k's interval along one axis (0 inside it); the first and last
    cells reach to infinity, as the clamping puts points beyond the grid in them."""
    lo = o + k * c if k > 0 else -np.inf
    hi = o + (k + 1) * c if k < n - 1 else np.inf
    return max(lo - v, v - hi, 0.0)


@njit(cache=True, inline="always")
def columns(x, y, origin, inv, shape, reach):
    """The ranges of column indices ix in [x0, x1), iy in [y0, y1) within ``reach`` of (x, y) along
    each axis (a column may still be beyond it diagonally: ``column_cells``)."""
    r = reach * _WIDEN
    return (_index(x - r, origin[0], inv[0], shape[0]), _index(x + r, origin[0], inv[0], shape[0]) + 1,
            _index(y - r, origin[1], inv[1], shape[1]), _index(y + r, origin[1], inv[1], shape[1]) + 1)


@njit(cache=True, inline="always")
def column_cells(x, y, z, ix, iy, origin, cell, inv, shape, r2max):
    """First and one-past-last linear cell of column (ix, iy) within sqrt(r2max) of (x, y, z): the
    column's z cells cut to the sphere over it; an empty range when the sphere misses the column."""
    gx = _gap(x, ix, origin[0], cell[0], shape[0])
    gy = _gap(y, iy, origin[1], cell[1], shape[1])
    col = (ix * shape[1] + iy) * shape[2]
    left = r2max * _WIDEN - gx * gx - gy * gy
    if left <= 0.0:
        return col, col
    hz = math.sqrt(left) * _WIDEN
    return (col + _index(z - hz, origin[2], inv[2], shape[2]),
            col + _index(z + hz, origin[2], inv[2], shape[2]) + 1)


@njit(cache=True, parallel=True)
def _count(pa, bx, by, bz, start_b, origin, cell, shape, r2max, exclude_self):
    """Points of ``pb`` within the radius of each point of ``pa``.

    The candidates of a point are the particles of the z cells of each column the sphere meets,
    cut to it (``columns``, ``column_cells``): consecutive particles of the cell-sorted ``pb``, met
    in (cell, gid) order. The test is branch-free, so over a range it is a vector reduction.
    """
    n = pa.shape[0]
    counts = np.empty(n, dtype=np.int64)
    reach = math.sqrt(r2max)
    inv = 1.0 / cell
    for i in prange(n):
        x, y, z = pa[i, 0], pa[i, 1], pa[i, 2]
        x0, x1, y0, y1 = columns(x, y, origin, inv, shape, reach)
        cnt = 0
        for ix in range(x0, x1):
            for iy in range(y0, y1):
                c0, c1 = column_cells(x, y, z, ix, iy, origin, cell, inv, shape, r2max)
                for j in range(start_b[c0], start_b[c1]):
                    dx = x - bx[j]
                    dy = y - by[j]
                    dz = z - bz[j]
                    cnt += dx * dx + dy * dy + dz * dz < r2max
        # with exclude_self, pa is pb and point i met itself once (distance 0 < radius)
        counts[i] = cnt - 1 if exclude_self else cnt
    return counts


@njit(cache=True, parallel=True)
def _fill(pa, bx, by, bz, start_b, origin, cell, shape, r2max, exclude_self, starts, out):
    """Write each point's neighbours in candidate order (as ``_count`` visits them). Every
    candidate is stored at the next free slot and the slot advances only when it is a neighbour
    (no unpredictable branch); the counts are known, so a point stops at its last neighbour and
    never writes past its segment."""
    reach = math.sqrt(r2max)
    inv = 1.0 / cell
    for i in prange(pa.shape[0]):
        at, end = starts[i], starts[i + 1]
        if at == end:
            continue
        x, y, z = pa[i, 0], pa[i, 1], pa[i, 2]
        x0, x1, y0, y1 = columns(x, y, origin, inv, shape, reach)
        for ix in range(x0, x1):
            for iy in range(y0, y1):
                c0, c1 = column_cells(x, y, z, ix, iy, origin, cell, inv, shape, r2max)
                for j in range(start_b[c0], start_b[c1]):
                    dx = x - bx[j]
                    dy = y - by[j]
                    dz = z - bz[j]
                    out[at] = j
                    at += (dx * dx + dy * dy + dz * dz < r2max) and not (exclude_self and j == i)
                    if at == end:
                        break
                if at == end:
                    break
            if at == end:
                break


def neighbour_lists(pa, pb, start_b, grid: Grid, radius: float, same: bool):
    """CSR lists of the points of ``pb`` within ``radius`` of each point of ``pa``.

    ``pb`` must be sorted by cell with offsets ``start_b``; ``same`` (``pa`` is ``pb``) excludes
    i == j. Returns (starts (n+1,) int64, indices int32).
    """
    bx, by, bz = (np.ascontiguousarray(pb[:, k]) for k in range(3))
    args = (pa, bx, by, bz, start_b, grid.origin, grid.cell, grid.dims_array(), radius * radius, same)
    counts = _count(*args)
    starts = np.zeros(len(pa) + 1, dtype=np.int64)
    np.cumsum(counts, out=starts[1:])
    out = np.empty(starts[-1], dtype=np.int32)
    _fill(*args, starts, out)
    return starts, out


def brute_force_lists(pa, pb, radius: float, same: bool):
    """Reference O(n m) search (tests only): sorted neighbour sets per point."""
    d2 = np.sum((pa[:, None, :] - pb[None, :, :]) ** 2, axis=2)
    mask = d2 < radius * radius
    if same:
        np.fill_diagonal(mask, False)
    return [np.flatnonzero(row) for row in mask]

"""Cell-linked neighbour search producing Verlet lists in CSR form.

Particles are binned on a fixed global grid (cell size >= search radius) and sorted by
(cell, global id); neighbours are then enumerated in a fixed cell order and, inside a
cell, by global id. The order of every pair sum is therefore a property of the particle
configuration, not of the particles' storage order, which later lets MPI ranks and
restarts reproduce the same round-off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange


@dataclass(frozen=True)
class Grid:
    origin: np.ndarray  # (3,) lower corner [m]
    cell: float  # cell size [m]
    shape: tuple[int, int, int]  # cells along x, y, z

    @staticmethod
    def covering(lo: np.ndarray, hi: np.ndarray, cell: float, dims: int) -> "Grid":
        origin = lo - cell
        n = np.maximum(np.ceil((hi - lo) / cell).astype(np.int64) + 2, 1)
        if dims == 2:
            origin = origin.copy()
            origin[0] = -0.5 * cell
            n[0] = 1
        return Grid(origin.astype(np.float64), float(cell), (int(n[0]), int(n[1]), int(n[2])))

    @property
    def ncells(self) -> int:
        return self.shape[0] * self.shape[1] * self.shape[2]

    def dims_array(self) -> np.ndarray:
        return np.array(self.shape, dtype=np.int64)


@njit(cache=True, inline="always")
def cell_coords(x, y, z, origin, cell, shape):
    """Cell coordinates (ix, iy, iz) of a point, clamped to the grid."""
    cx = min(max(int(np.floor((x - origin[0]) / cell)), 0), shape[0] - 1)
    cy = min(max(int(np.floor((y - origin[1]) / cell)), 0), shape[1] - 1)
    cz = min(max(int(np.floor((z - origin[2]) / cell)), 0), shape[2] - 1)
    return cx, cy, cz


@njit(cache=True, parallel=True)
def cell_of(pos, origin, cell, shape):
    """Linear cell index of each point, clamped to the grid."""
    n = pos.shape[0]
    out = np.empty(n, dtype=np.int64)
    for i in prange(n):
        cx, cy, cz = cell_coords(pos[i, 0], pos[i, 1], pos[i, 2], origin, cell, shape)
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


@njit(cache=True, inline="always")
def _search_box(x, y, z, origin, cell, shape):
    """The cells around a point's: x and y ranges of the columns, and the first and last z cell."""
    cx, cy, cz = cell_coords(x, y, z, origin, cell, shape)
    return (max(cx - 1, 0), min(cx + 2, shape[0]), max(cy - 1, 0), min(cy + 2, shape[1]),
            max(cz - 1, 0), min(cz + 1, shape[2] - 1))


@njit(cache=True, parallel=True)
def _count(pa, bx, by, bz, start_b, origin, cell, shape, r2max, exclude_self):
    """Points of ``pb`` within the radius of each point of ``pa``.

    Cells are numbered z fastest, so the three cells of a z column around a point hold
    consecutive points of the cell-sorted ``pb``: the candidates are at most nine contiguous
    ranges, met in the same (cell, gid) order as cell by cell. The test is branch-free, so over
    a range it is a vector reduction.
    """
    n = pa.shape[0]
    counts = np.empty(n, dtype=np.int64)
    for i in prange(n):
        x, y, z = pa[i, 0], pa[i, 1], pa[i, 2]
        x0, x1, y0, y1, z0, z1 = _search_box(x, y, z, origin, cell, shape)
        cnt = 0
        for ix in range(x0, x1):
            for iy in range(y0, y1):
                col = (ix * shape[1] + iy) * shape[2]
                for j in range(start_b[col + z0], start_b[col + z1 + 1]):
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
    for i in prange(pa.shape[0]):
        at, end = starts[i], starts[i + 1]
        if at == end:
            continue
        x, y, z = pa[i, 0], pa[i, 1], pa[i, 2]
        x0, x1, y0, y1, z0, z1 = _search_box(x, y, z, origin, cell, shape)
        for ix in range(x0, x1):
            for iy in range(y0, y1):
                col = (ix * shape[1] + iy) * shape[2]
                for j in range(start_b[col + z0], start_b[col + z1 + 1]):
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

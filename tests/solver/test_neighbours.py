"""The cell list on its own: Verlet lists equal a brute-force search, in a fixed order."""

import numpy as np
import pytest

from solver.neighbours import Grid, brute_force_lists, cell_starts, neighbour_lists, sort_order


def jittered_lattice(dims, n, dr, seed):
    rng = np.random.default_rng(seed)
    ax = (np.arange(n) + 0.5) * dr
    grids = np.meshgrid(*([np.array([0.0])] if dims == 2 else [ax]), ax, ax, indexing="ij")
    pts = np.stack([g.ravel() for g in grids], axis=1)
    pts[:, 3 - dims:] += rng.uniform(-0.4, 0.4, (len(pts), dims)) * dr
    return pts


@pytest.mark.parametrize("dims,n", [(2, 30), (3, 12)])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_brute_force(dims, n, seed):
    dr = 0.05
    radius = 2.6 * dr
    pts = jittered_lattice(dims, n, dr, seed)
    gid = np.random.default_rng(seed).permutation(len(pts)).astype(np.int64)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    grid = Grid.covering(lo, hi, radius, dims)
    order, cells = sort_order(pts, gid, grid)
    pts, gid = pts[order], gid[order]
    start = cell_starts(cells, grid.ncells)
    s, lst = neighbour_lists(pts, pts, start, grid, radius, True)
    ref = brute_force_lists(pts, pts, radius, True)
    for i in range(len(pts)):
        assert sorted(lst[s[i]:s[i + 1]]) == list(ref[i])
    # points of another set (e.g. wall particles) against the fluid
    other = jittered_lattice(dims, n // 2, 2 * dr, seed + 10)
    s2, l2 = neighbour_lists(other, pts, start, grid, radius, False)
    ref2 = brute_force_lists(other, pts, radius, False)
    for i in range(len(other)):
        assert sorted(l2[s2[i]:s2[i + 1]]) == list(ref2[i])


def test_order_does_not_depend_on_storage_order():
    """Neighbours come in (cell, gid) order whatever the input order of the particles."""
    dr, radius = 0.05, 0.13
    pts = jittered_lattice(3, 8, dr, 5)
    gid = np.arange(len(pts), dtype=np.int64)
    grid = Grid.covering(pts.min(0), pts.max(0), radius, 3)
    lists = []
    for seed in (0, 1):
        perm = np.random.default_rng(seed).permutation(len(pts))
        p, g = pts[perm], gid[perm]
        order, cells = sort_order(p, g, grid)
        p, g = p[order], g[order]
        s, lst = neighbour_lists(p, p, cell_starts(cells, grid.ncells), grid, radius, True)
        lists.append({int(g[i]): [int(x) for x in g[lst[s[i]:s[i + 1]]]] for i in range(len(p))})
    assert lists[0] == lists[1]


@pytest.mark.parametrize("dims", [2, 3])
def test_within_support_keeps_list_order(dims):
    """physics.within_support (branch-free compaction): the entries within the support, in list
    order, each in its particle's own segment, for points that moved since the lists were made;
    padded with self-pairs to a multiple of the vector width, or not padded (pad 1)."""
    from solver import physics
    from solver.names import KERNELS, LIMITERS, RIEMANN_SOLVERS

    dr, radius = 0.05, 0.16
    pts = jittered_lattice(dims, 30 if dims == 2 else 10, dr, 3)
    gid = np.arange(len(pts), dtype=np.int64)
    grid = Grid.covering(pts.min(0), pts.max(0), radius, dims)
    order, cells = sort_order(pts, gid, grid)
    pts = np.ascontiguousarray(pts[order])
    s, lst = neighbour_lists(pts, pts, cell_starts(cells, grid.ncells), grid, radius, True)
    moved = pts.copy()
    moved[:, 3 - dims:] += np.random.default_rng(4).uniform(-0.2, 0.2, (len(pts), dims)) * dr
    r2 = 0.11 ** 2
    pairs = physics.pair_kernels(dims, KERNELS["wendland-c2"], RIEMANN_SOLVERS["acoustic"], LIMITERS["minmod"])
    pad = physics.PAIR_VECTOR
    padded = np.concatenate([[0], np.cumsum(-(-np.diff(s) // pad) * pad)])
    for width, starts in ((1, s), (pad, padded)):
        out, end = np.full(starts[-1], -1, dtype=lst.dtype), np.empty(len(pts), dtype=np.int64)
        pairs.within_support(moved, moved, s, lst, r2, starts, out, end, width)
        kept = 0
        for i in range(len(pts)):
            seg = lst[s[i]:s[i + 1]]
            want = seg[np.sum((moved[seg] - moved[i]) ** 2, axis=1) < r2]
            got = out[starts[i]:end[i]]
            assert starts[i] <= end[i] <= starts[i + 1]
            assert list(got[:len(want)]) == list(want)
            assert len(got) == -(-len(want) // width) * width and np.all(got[len(want):] == i)
            kept += len(want)
        assert 0 < kept < len(lst)  # the test radius keeps some entries and drops others

"""Domain decomposition over MPI ranks (mpi4py): slabs along y, halos, migration, rebalancing.

Each rank owns the particles of a slab y in [b_r, b_{r+1}) and keeps ghost copies of the
particles of other ranks within the interaction radius (2h + skin) of its slab. At every
neighbour-list rebuild particles migrate to their owner, the slab bounds are rebalanced
when the particle-count imbalance passes ``REBALANCE_AT`` (decided from a global
histogram of integer counts, so a restarted run decides the same), and the ghost sets are
renewed. Every RK stage refreshes the ghost state, and the gradients once more before the
force pass.

Own and ghost particles are sorted together by (cell, global id) before the lists are
built, so each particle sums its neighbours in the same order as on one rank: results do
not depend on the rank count. Probes are evaluated by the rank owning the probe point.
"""

from __future__ import annotations

import math

import numpy as np
from mpi4py import MPI

from solver import physics
from solver.case import Case
from solver.initial import Particles, initial_particles
from solver.neighbours import cell_starts, neighbour_lists, sort_order
from solver.simulation import Simulation

#: rebalance when max rank count / mean count passes this
REBALANCE_AT = 1.10
#: histogram bins of the particle y distribution used to place the slab bounds
BINS = 4096


def balanced_bounds(y_counts: np.ndarray, edges: np.ndarray, ranks: int) -> np.ndarray:
    """Slab bounds at the bin edges where the cumulative count crosses k N / ranks."""
    cum = np.cumsum(y_counts)
    total = cum[-1]
    bounds = [-np.inf]
    for k in range(1, ranks):
        i = int(np.searchsorted(cum, k * total / ranks))
        bounds.append(edges[min(i + 1, len(edges) - 1)])
    bounds.append(np.inf)
    return np.array(bounds)


class DistributedSimulation(Simulation):
    """A Simulation whose particles are spread over the ranks of ``comm``."""

    def __init__(self, case: Case, comm: MPI.Comm, particles: Particles | None = None, ref: np.ndarray | None = None):
        self.comm = comm
        self.rank, self.size = comm.rank, comm.size
        self.bounds: np.ndarray | None = None
        self.imbalance = 1.0
        self.rebalances = 0
        if particles is not None and self.rank != 0:
            particles = _empty_particles()
            ref = np.zeros((0, 3)) if ref is not None else None
        super().__init__(case, particles if particles is not None else self._initial(case), ref)

    def _initial(self, case: Case) -> Particles:
        """Rank 0 creates the initial particles; the first rebuild distributes them."""
        if self.rank == 0:
            return initial_particles(case, case.tank_geometry())
        return _empty_particles()

    # ---- decomposition --------------------------------------------------------
    def _owner(self, y: np.ndarray) -> np.ndarray:
        return np.searchsorted(self.bounds, y, side="right") - 1

    def _rebalance(self, y: np.ndarray) -> None:
        lo, hi = self.tank.bounds()
        edges = np.linspace(lo[1] - self.radius, hi[1] + self.radius, BINS + 1)
        counts = np.histogram(np.clip(y, edges[0], edges[-1]), bins=edges)[0].astype(np.int64)
        total = np.zeros_like(counts)
        self.comm.Allreduce(counts, total, op=MPI.SUM)
        if self.bounds is not None:
            per_rank = np.array([total[(edges[:-1] >= self.bounds[r]) & (edges[:-1] < self.bounds[r + 1])].sum()
                                 for r in range(self.size)])
            self.imbalance = float(per_rank.max() / max(per_rank.mean(), 1e-300))
            if self.imbalance <= REBALANCE_AT:
                return
        self.bounds = balanced_bounds(total, edges, self.size)
        self.rebalances += 1

    def _migrate(self, base: np.ndarray) -> np.ndarray:
        """Send own particles (and their rebuild positions ``base``) to their owners."""
        owner = self._owner(base[:, 1])
        p = self.p
        out = [dict(pos=p.pos[owner == r], vel=p.vel[owner == r], vol=p.vol[owner == r], mass=p.mass[owner == r],
                    gid=p.gid[owner == r], base=base[owner == r]) for r in range(self.size)]
        got = self.comm.alltoall(out)
        self.p = Particles(*(np.ascontiguousarray(np.concatenate([g[k] for g in got]))
                             for k in ("pos", "vel", "vol", "mass", "gid")))
        return np.ascontiguousarray(np.concatenate([g["base"] for g in got])).reshape(-1, 3)

    def rebuild(self, ref: np.ndarray | None = None) -> None:
        """Migrate, maybe rebalance, renew the halos and rebuild the lists (collective)."""
        self._drop_lists()
        base = self.p.pos if ref is None else ref
        self._rebalance(base[:, 1])
        base = self._migrate(base)
        order, _ = sort_order(base, self.p.gid, self.grid)
        self.p.permute(order)
        base = base[order]
        # ghosts: my particles within reach of each other rank's slab, in my storage order
        y = base[:, 1]
        self.send = [np.flatnonzero((y >= self.bounds[r] - self.radius) & (y < self.bounds[r + 1] + self.radius))
                     if r != self.rank else np.zeros(0, dtype=np.int64) for r in range(self.size)]
        got = self.comm.alltoall([dict(base=base[s], gid=self.p.gid[s], mass=self.p.mass[s]) for s in self.send])
        g_base = np.concatenate([g["base"] for g in got]).reshape(-1, 3)
        g_gid = np.concatenate([g["gid"] for g in got]).astype(np.int64)
        g_mass = np.concatenate([g["mass"] for g in got])
        self.recv_counts = [len(g["gid"]) for g in got]
        n = self.n
        self._alloc(len(g_gid))
        self.mass_all[n:] = g_mass
        self.ref = np.ascontiguousarray(base)
        # lists over own + ghost sorted together by (cell, gid): the single-rank pair order
        all_base = np.concatenate([base, g_base])
        all_gid = np.concatenate([self.p.gid, g_gid])
        perm, cells = sort_order(all_base, all_gid, self.grid)
        self.all_perm = perm
        self.cell_start = cell_starts(cells, self.grid.ncells)
        sorted_base = np.ascontiguousarray(all_base[perm])
        s, lst = neighbour_lists(base, sorted_base, self.cell_start, self.grid, self.radius, False)
        self.ff_start, self.ff_list = _drop_self(s, perm[lst])
        self.fw_start, self.fw_list = neighbour_lists(base, self.wall_pos, self.wall_start, self.grid, self.radius, False)
        self._alloc_support()
        self.rebuilds += 1

    # ---- halo exchange ----------------------------------------------------------
    def _halo(self, *arrays) -> None:
        n = self.n
        got = self.comm.alltoall([tuple(a[s] for a in arrays) for s in self.send])
        at = n
        for (parts, k) in zip(got, self.recv_counts):
            for a, part in zip(arrays, parts):
                a[at:at + k] = part
            at += k

    def exchange_state(self, pos, vel, vol) -> None:
        self._halo(pos, vel, vol)

    def exchange_gradients(self) -> None:
        self._halo(self.gradp, self.gradu, self.mut)

    def exchange_ghosts(self, *arrays) -> None:
        self._halo(*arrays)

    def global_max(self, x: float) -> float:
        return self.comm.allreduce(x, op=MPI.MAX)

    # ---- reductions and gathers ---------------------------------------------------
    def reduce_state(self, sv, ke, mz, umax, dmax, nout, nbad):
        c = self.comm
        sums = np.zeros(5)
        c.Allreduce(np.array([sv, ke, mz, float(nout), float(nbad)]), sums, op=MPI.SUM)
        return sums[0], sums[1], sums[2], c.allreduce(umax, op=MPI.MAX), c.allreduce(dmax, op=MPI.MAX), \
            int(sums[3]), int(sums[4])

    def global_sum(self, x: float) -> float:
        return self.comm.allreduce(x, op=MPI.SUM)

    def global_fsum(self, a: np.ndarray) -> float:
        # once per run (run.json): gathering the values costs nothing there
        return math.fsum(np.concatenate(self.comm.allgather(np.ascontiguousarray(a))))

    def global_load(self, sums: np.ndarray) -> np.ndarray:
        """Integer sums: the same total whatever the split of the particles over ranks."""
        out = np.zeros_like(sums)
        self.comm.Allreduce(sums, out, op=MPI.SUM)
        return out

    def probe_pressures(self) -> np.ndarray:
        """"wall-load": each rank's own particles' share, summed exactly (``global_load``).
        "shepard": each sensor point from the rank owning it, which has all its neighbours
        (own + ghost)."""
        if self.case.output.probe_reading == "wall-load":
            return super().probe_pressures()
        out = np.zeros(len(self.probe_points))
        if len(out):
            pos_all = np.concatenate([self.p.pos, np.zeros((self.n_ghost, 3))])
            vol_all = np.concatenate([self.p.vol, np.ones(self.n_ghost)])
            self._halo(pos_all, vol_all)  # the ghosts at the end of the step
            rho, pres = np.empty(len(vol_all)), np.empty(len(vol_all))
            physics.eos(vol_all, self.mass_all, self.prm.rho0, self.prm.c0, rho, pres)
            perm = self.all_perm
            mine = self._owner(self.probe_points[:, 1]) == self.rank
            local = np.zeros(len(out))
            physics.shepard_pressure(self.probe_points, np.ascontiguousarray(pos_all[perm]), vol_all[perm], rho[perm],
                                     pres[perm], self.cell_start, self.grid.origin, self.grid.cell,
                                     self.grid.dims_array(), self.prm, self.frame(self.t),
                                     self.case.limits.probe_wet_fraction, local)
            local[~mine] = 0.0
            self.comm.Allreduce(local, out, op=MPI.SUM)
        return self.sensor_average(out)

    def gather(self) -> dict | None:
        """All particles on rank 0, sorted by (cell of ref, gid) like a one-rank run; None elsewhere."""
        p = self.p
        parts = self.comm.gather(dict(pos=p.pos, vel=p.vel, vol=p.vol, mass=p.mass, gid=p.gid, ref=self.ref), root=0)
        if self.rank != 0:
            return None
        a = {k: np.concatenate([q[k] for q in parts]) for k in ("pos", "vel", "vol", "mass", "gid", "ref")}
        order, _ = sort_order(a["ref"], a["gid"], self.grid)
        return {k: np.ascontiguousarray(v[order]) for k, v in a.items()}


def _drop_self(starts: np.ndarray, lst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Remove i from its own list (searched against the combined array), keeping the order."""
    i = np.repeat(np.arange(len(starts) - 1), np.diff(starts))
    keep = lst != i
    new = np.zeros_like(starts)
    np.cumsum(np.bincount(i[keep], minlength=len(starts) - 1), out=new[1:])
    return new, np.ascontiguousarray(lst[keep]).astype(np.int32)


def _empty_particles() -> Particles:
    return Particles(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64))

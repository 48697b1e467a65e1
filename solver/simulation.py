"""The single-rank Riemann-SPH simulation: state, neighbour lists, RK4 step, probes.

A step reads: (rebuild neighbour lists if the skin is used up) -> 4 x [EOS -> gradients ->
fluid-fluid -> fluid-wall -> body forces -> stage update] -> probes and diagnostics.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from solver import physics
from solver.case import Case
from solver.diagnostics import reduce_state, spacing, thin_count
from solver.geometry import load_map, sensor_points, wall_particles
from solver.initial import Particles, initial_particles
from solver.integrator import RK4_NEXT, RK4_WEIGHTS, rk_stage
from solver.kernels import kernel_norm, kernel_w
from solver.motion import ROTATIONS, frame_kinematics, motion_from_case
from solver.names import BALANCE, KERNELS, LIMITERS, RIEMANN_SOLVERS, SHIFTING, WALL_MODELS
from solver.neighbours import Grid, cell_starts, neighbour_lists, sort_order


#: closest approach of a particle to a wall plane [dr]
WALL_MARGIN = 0.05

#: the step's pair lists (physics.within_support) reach this much beyond 2h + the displacement bound [h]
SUPPORT_MARGIN = 0.02
#: beyond this reach past 2h [h] the pair lists are made exact at every stage instead of once per step
#: (slosh bench: one list per step 3D 24.8 -> 20.4 us in calm flow; dam-break-2d, reach about 0.5 h,
#: 8 % slower than a list per stage)
STEP_LIST_MAX_REACH = 0.05

#: physics.shifting: free surface below the first lambda (with the particles within the kernel
#: of it: shifted along the surface only; Sun et al. 2017), spray below the second (not shifted)
SHIFT_LAMBDA_SURFACE = 0.75
SHIFT_LAMBDA_SPRAY = 0.2
#: the volume consistency leaves alone a particle whose lambda is this far below a flat free surface's (0.50)
CONSIST_LAMBDA_BELOW = 0.1
#: Simulation.spacing: a particle is "paired" when another is within this distance [dr]
SPACING_CLOSE = 0.3
#: Simulation.thin_share: a particle inside the water (h |grad C| below FILL_INSIDE C, C = sum_j
#: V_j W_ij its kernel sum over fluid and wall: its support full, not at a surface, in spray or
#: in a jet; 80 % of a still 2D tank at H/dr 10-20) is "thin" when C is below FILL_THIN. C is
#: 1.001 on the initial lattice and 0.93-0.95 in a disordered 3D field at h/dr 1.5 whose volume
#: is kept; the share of thin particles inside stayed below 8 % over lng-dw's 100,000-step storm
#: and 7 % in lng-sw-2d-quick's 5 s, and rose from 0.6 % at 30 s to 16 % at 50 s and 96 % at 60 s
#: in the 2D storm under delta-plus shifting, whose water ends at twice its depth (issue 34).
#: When most of the water is thin it has spread apart at unchanged volumes, and its pressures
#: no longer hold it where it is
FILL_INSIDE = 0.1
FILL_THIN = 0.9

#: physics.shifting's Mach number, the step's maximum speed over c0, is capped at this
SHIFT_MACH_MAX = 0.1


class Diverged(RuntimeError):
    """The run left the range where its results mean anything; the message says why.
    ``diagnostics``: the state's, when they could be computed (not for a non-finite state)."""

    def __init__(self, message: str, diagnostics: "Diagnostics | None" = None):
        super().__init__(message)
        self.diagnostics = diagnostics


@dataclass
class Diagnostics:
    step: int
    time: float
    volume: float  # sum V [m^d]
    mass: float  # sum m [kg (3D) or kg/m (2D)]
    kinetic: float  # [J or J/m]
    potential: float  # m g z in the tank frame [J or J/m]
    max_mach: float  # max |u| / c0 [-]
    max_drho: float  # max |rho / rho0 - 1| [-]
    outside: int  # fluid particles outside the tank


@dataclass
class PhaseTimes:
    seconds: dict = field(default_factory=lambda: dict.fromkeys(
        ("neighbours", "halo", "support", "eos", "gradients", "fluid_fluid", "fluid_wall", "body", "update", "shifting",
         "collisions", "consistency", "probes", "diagnostics"), 0.0))

    def add(self, name: str, t0: float) -> float:
        t1 = time.perf_counter()
        self.seconds[name] += t1 - t0
        return t1

    def reset(self) -> None:
        for key in self.seconds:
            self.seconds[key] = 0.0


def make_params(case: Case) -> physics.Params:
    r = case.resolution
    k = KERNELS[r.kernel]
    return physics.Params(
        dims=case.dims, kernel=k, riemann=RIEMANN_SOLVERS[r.riemann], limiter=LIMITERS[r.limiter], wall=WALL_MODELS[r.wall],
        h=case.h, alpha=kernel_norm(k, case.dims, case.h), c0=case.fluid.c0, rho0=case.fluid.rho0,
        mu=case.fluid.mu, smag=case.fluid.rho0 * (case.fluid.Cs * case.dr) ** 2, kvisc=2.0 * (case.dims + 2),
    )


class Simulation:
    """One rank's particles and the RK4 time stepping of eq. (6)."""

    def __init__(self, case: Case, particles: Particles | None = None, ref: np.ndarray | None = None):
        """``particles`` and ``ref`` (positions at the last rebuild) restore a checkpoint."""
        self.case = case
        self.tank = case.tank_geometry()
        self.prm = make_params(case)
        #: the fluid-fluid pair loops compiled for the case's dims and scheme (``physics.pair_kernels``)
        self.pairs = physics.pair_kernels(case.dims, self.prm.kernel, self.prm.riemann, self.prm.limiter,
                                          BALANCE[case.resolution.balance])
        #: the body force per unit mass at each particle of a stage, for the hydrostatic balance
        self.balanced = BALANCE[case.resolution.balance] == BALANCE["hydrostatic"]
        self.fbody = np.zeros((0, 3))
        self.wall_forces = physics.wall_kernel(case.dims, self.prm.kernel, self.prm.wall)
        self.shifting_field = physics.shift_kernel(case.dims, self.prm.kernel)
        self.dt = case.dt
        self.motion = motion_from_case(case)
        self.pivot = np.array(case.motion.pivot, dtype=np.float64)
        self.p = particles if particles is not None else initial_particles(case, self.tank)
        self.step = 0
        self.t = 0.0
        self.times = PhaseTimes()
        self.rebuilds = 0
        self.wall_corrections = 0  # particles put back inside by physics.enforce_walls
        support = 2.0 * case.h
        self.radius = support + case.resolution.skin * case.h
        lo, hi = self.tank.bounds()
        self.grid = Grid.covering(lo - support, hi + support, self.radius, case.dims)
        wall, wnrm = wall_particles(self.tank, case.dr, support + 0.5 * case.dr)
        worder, wcells = sort_order(wall, np.arange(len(wall)), self.grid)
        self.wall_pos = np.ascontiguousarray(wall[worder])
        self.wall_nrm = np.ascontiguousarray(wnrm[worder])
        # offset of each boundary particle's wall plane (n.r = off on the plane)
        self.wall_off = self.tank.offsets[np.argmax(self.wall_nrm @ self.tank.normals.T, axis=1)]
        self.wall_vol = np.full(len(wall), case.dr**case.dims)
        self.wall_start = cell_starts(wcells, self.grid.ncells)
        self.probe_pos = np.array([[0.0] * (3 - case.dims) + list(pr.position) for pr in case.probes]).reshape(-1, 3)
        nrm = np.array([[0.0] * (3 - case.dims) + list(pr.normal) for pr in case.probes]).reshape(-1, 3)
        self.probe_nrm = nrm / np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
        self.probe_size = np.array([pr.size for pr in case.probes], dtype=np.float64)
        self.probe_points, self.probe_owner, self.probe_weight = sensor_points(
            self.probe_pos, self.probe_nrm, self.probe_size, case.dims)
        #: wall_repulsion's reach and strength (dr/2, c0^2/dr: see its docstring)
        self.repulsion = (0.5 * case.dr, case.fluid.c0**2 / case.dr)
        self.load_map = load_map(self.probe_points, self.probe_nrm[self.probe_owner], self.tank, self.wall_pos,
                                 self.wall_nrm, case.dr, 2.0 * case.h, self._unit_wall_load)
        #: wall-load sums are integers of this many Pa (exact, order-free sums; 1e-6 Pa at c0 = 30 m/s)
        self.load_quantum = case.fluid.rho0 * case.fluid.c0**2 * 2.0**-40
        self.shifting = SHIFTING[case.resolution.shifting]
        #: W(dr), the reference of the anti-clustering term of physics.shifting
        self.w_dr = kernel_w(self.prm.kernel, case.dr / case.h, self.prm.alpha)
        #: the parting rate of a pair inside resolution.collisions [1/s]: c0 / (collisions_part h)
        part = case.resolution.collisions_part
        self.collision_part = case.fluid.c0 / (part * case.h) if part else 0.0
        #: the volume consistency's rate per step (resolution.consistency: the relaxation time in
        #: h / c0; dt = cfl h / c0) and its targets, the kernel sums of a uniform lattice against
        #: lambda from the free surface down to full support (the last, s0, the interior's)
        self.consistency_rate = case.resolution.cfl / case.resolution.consistency if case.resolution.consistency else 0.0
        self.knot_lam, self.knot_s = (physics.surface_kernel_sums(self.prm.kernel, self.prm.alpha, case.h, case.dr, case.dims)
                                      if self.consistency_rate else (np.zeros(0), np.zeros(0)))
        self._alloc()
        self.rebuild(ref)

    # ---- storage ------------------------------------------------------------
    def _alloc(self, n_ghost: int = 0) -> None:
        """Work arrays: own particles first, then ``n_ghost`` halo copies (see solver.parallel)."""
        n = len(self.p)
        m = n + n_ghost
        self.n_ghost = n_ghost
        self.rho, self.pres, self.mut = np.zeros(m), np.zeros(m), np.zeros(m)
        self.gradp, self.gradu = np.zeros((m, 3)), np.zeros((m, 9))
        self.pos_s, self.vel_s, self.vol_s = np.zeros((m, 3)), np.zeros((m, 3)), np.zeros(m)
        self.mass_all = np.zeros(m)
        self.mass_all[:n] = self.p.mass
        self.dudt, self.dvdt = np.zeros((n, 3)), np.zeros(n)
        self.shift = np.zeros((n, 3))
        self.dv_coll = np.zeros((n, 3))
        self.vfac = np.ones(n)
        self.lam, self.dsh = np.zeros(m), np.zeros((m, 3))
        self.acc_pos, self.acc_vel, self.acc_vol = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n)

    # ---- hooks a distributed run overrides (no-ops on one rank) ---------------
    def exchange_state(self, pos, vel, vol) -> None:
        """Fill the ghost rows of a stage state from their owners."""

    def exchange_gradients(self) -> None:
        """Fill the ghost rows of gradp, gradu and mut."""

    def reset_traffic(self) -> None:
        """Count the ranks' messages from now on (one rank: there are none)."""

    def decomposition(self, wall: float | None = None) -> dict:
        """One rank: no decomposition (``solver.parallel`` reports its tree and traffic)."""
        return {"method": "none", "ranks": 1, "per_rank": [{"rank": 0, "own": int(self.n), "ghost": 0, "neighbours": []}]}

    def exchange_ghosts(self, *arrays) -> None:
        """Fill the ghost rows of per-particle arrays (own rows first) from their owners."""

    def global_max(self, x: float) -> float:
        return x

    def global_sum(self, x: float) -> float:
        return x

    def global_fsum(self, a: np.ndarray) -> float:
        """Correctly rounded sum of ``a`` over all ranks: the same whatever the particle split."""
        return math.fsum(a)

    def reduce_state(self, *local):
        """Combine the per-rank results of diagnostics.reduce_state."""
        return local

    def gather_small(self, obj) -> list:
        """A small object from every rank (one rank: its own); never in the step loop."""
        return [obj]

    @property
    def n(self) -> int:
        return len(self.p)

    # ---- neighbours ---------------------------------------------------------
    def rebuild(self, ref: np.ndarray | None = None) -> None:
        """Sort particles by (cell, gid) and rebuild the fluid and wall Verlet lists.

        The lists are built from ``ref`` when given (the positions of the rebuild a
        checkpoint recorded), otherwise from the current positions.
        """
        t0 = time.perf_counter()
        self._drop_lists()
        base = self.p.pos if ref is None else ref
        order, cells = sort_order(base, self.p.gid, self.grid)
        self.p.permute(order)
        self.ref = self.p.pos.copy() if ref is None else np.ascontiguousarray(ref[order])
        self.mass_all[: self.n] = self.p.mass
        self.cell_start = cell_starts(cells, self.grid.ncells)
        self.ff_start, self.ff_list = neighbour_lists(self.ref, self.ref, self.cell_start, self.grid, self.radius, True)
        self.fw_start, self.fw_list = neighbour_lists(self.ref, self.wall_pos, self.wall_start, self.grid, self.radius, False)
        self._alloc_support()
        self.rebuilds += 1
        self.times.add("neighbours", t0)

    def _drop_lists(self) -> None:
        """Free the Verlet and pair lists before a rebuild makes new ones: the old and the new
        would otherwise be alive together at the run's peak memory (``slosh bench --particles 500000``,
        3D h/dr 1.05: 1.16 -> 0.92 KB per particle)."""
        self.ff_list = self.fw_list = self.ff_in = self.fw_in = None

    def _alloc_support(self) -> None:
        """The pair lists of the stages (``physics.within_support``: once per step or at every
        stage, see ``advance``): particle i's fluid pairs from ``ff_in_start[i]`` to ``ff_end[i]``
        (its Verlet list's length rounded up to ``physics.PAIR_VECTOR``, room for the padding),
        its wall pairs in the wall Verlet list's segment, from ``fw_start[i]`` to ``fw_end[i]``."""
        seg = np.diff(self.ff_start)
        self.ff_in_start = np.zeros(len(self.ff_start), dtype=np.int64)
        np.cumsum(-(-seg // physics.PAIR_VECTOR) * physics.PAIR_VECTOR, out=self.ff_in_start[1:])
        self.ff_in = np.empty(int(self.ff_in_start[-1]), dtype=self.ff_list.dtype)
        self.ff_end = np.empty(len(self.ff_start) - 1, dtype=np.int64)
        self.fw_in, self.fw_end = np.empty_like(self.fw_list), np.empty(len(self.fw_start) - 1, dtype=np.int64)

    def _needs_rebuild(self, umax: float) -> bool:
        skin = self.radius - 2.0 * self.case.h
        disp = float(np.sqrt(np.max(np.sum((self.p.pos - self.ref) ** 2, axis=1)))) if self.n else 0.0
        return 2.0 * (self.global_max(disp) + 1.5 * umax * self.dt) >= skin

    # ---- right-hand side ----------------------------------------------------
    def frame(self, t: float) -> np.ndarray:
        q, dq, ddq = self.motion(t)
        return frame_kinematics(q, dq, ddq, self.case.fluid.g, self.pivot)

    def rhs(self, pos, vel, vol, t: float, support_r2: float | None) -> None:
        """du/dt and dV/dt of eq. (6) at state (pos, vel, vol) into self.dudt, self.dvdt; with
        ``support_r2`` the pair lists are first remade from this state (``physics.within_support``),
        without they are those of an earlier stage of the step."""
        prm, tm = self.prm, self.times
        frame = self.frame(t)
        t0 = time.perf_counter()
        self.exchange_state(pos, vel, vol)
        t0 = tm.add("halo", t0)
        if support_r2 is not None:
            self.pairs.within_support(pos, pos, self.ff_start, self.ff_list, support_r2, self.ff_in_start, self.ff_in,
                                      self.ff_end, physics.PAIR_VECTOR)
            self.pairs.within_support(pos, self.wall_pos, self.fw_start, self.fw_list, support_r2, self.fw_start,
                                      self.fw_in, self.fw_end, 1)
            t0 = tm.add("support", t0)
        physics.eos(vol, self.mass_all, prm.rho0, prm.c0, self.rho, self.pres)
        t0 = tm.add("eos", t0)
        self.pairs.gradients(pos, vel, vol, self.pres, self.ff_in_start, self.ff_end, self.ff_in, prm, self.gradp,
                             self.gradu, self.mut)
        t0 = tm.add("gradients", t0)
        self.exchange_gradients()
        t0 = tm.add("halo", t0)
        if self.fbody.shape[0] != pos.shape[0]:
            self.fbody = np.zeros((pos.shape[0], 3))
        if self.balanced:
            physics.body_accel(pos, frame, prm.dims, self.fbody)
        self.pairs.fluid_forces(pos, vel, vol, self.rho, self.pres, self.gradp, self.gradu, self.mut,
                                self.ff_in_start, self.ff_end, self.ff_in, prm, self.fbody, self.dudt, self.dvdt)
        t0 = tm.add("fluid_fluid", t0)
        self.wall_forces(pos, vel, vol, self.rho, self.pres, self.gradp, self.gradu, self.wall_pos, self.wall_nrm,
                         self.wall_off, self.wall_vol, self.fw_start, self.fw_end, self.fw_in, prm, frame, self.dudt,
                         self.dvdt)
        t0 = tm.add("fluid_wall", t0)
        physics.wall_repulsion(pos, self.tank.normals, self.tank.offsets, *self.repulsion, self.dudt)
        physics.body_forces(pos, vel, frame, prm.dims, self.dudt)
        tm.add("body", t0)

    def advance(self, umax: float = 0.0) -> None:
        """One RK4 step of dt."""
        if self._needs_rebuild(umax):
            self.rebuild()
        p, dt, n = self.p, self.dt, self.n
        # the pairs the step's stages can meet: within 2h of each other at some stage means within
        # 2h + 2 x 1.5 umax dt at the step's start (the displacement bound of _needs_rebuild), plus
        # SUPPORT_MARGIN h for the accelerations of a step that starts from rest. One list for the
        # step while that reach is short; in fast flow an exact list at every stage costs less
        # than the kernels' visits to the pairs beyond 2h
        reach = SUPPORT_MARGIN * self.case.h + 3.0 * umax * dt
        every_stage = reach > STEP_LIST_MAX_REACH * self.case.h
        support = 2.0 * self.case.h
        support_r2 = support * support if every_stage else (support + reach) ** 2
        self.pos_s[:n] = p.pos
        self.vel_s[:n] = p.vel
        self.vol_s[:n] = p.vol
        self.acc_pos[:] = p.pos
        self.acc_vel[:] = p.vel
        self.acc_vol[:] = p.vol
        t_stage = (0.0, 0.5, 0.5, 1.0)
        for s in range(4):
            self.rhs(self.pos_s, self.vel_s, self.vol_s, self.t + t_stage[s] * dt,
                     support_r2 if s == 0 or every_stage else None)
            t0 = time.perf_counter()
            rk_stage(p.pos, p.vel, p.vol, self.pos_s, self.vel_s, self.vol_s, self.dudt, self.dvdt,
                     self.acc_pos, self.acc_vel, self.acc_vol, RK4_WEIGHTS[s], RK4_NEXT[s], dt)
            self.times.add("update", t0)
        p.pos, self.acc_pos = self.acc_pos, p.pos
        p.vel, self.acc_vel = self.acc_vel, p.vel
        p.vol, self.acc_vol = self.acc_vol, p.vol
        if self.shifting:
            self._shift(umax)
        if self.consistency_rate:
            self._consist()
        self.wall_corrections += physics.enforce_walls(p.pos, p.vel, self.tank.normals, self.tank.offsets,
                                                       WALL_MARGIN * self.case.dr)
        self.step += 1
        self.t = self.step * dt
        if self.case.resolution.collisions > 0.0:
            self._collide()

    def _collide(self) -> None:
        """The collisions of the fluid pairs closer than ``resolution.collisions`` dr: an approach
        stopped and, with ``resolution.collisions_part``, the pair parted toward that distance
        (``physics.close_pair_collisions``), at the step's end state (one halo exchange of
        positions and velocities)."""
        t0 = time.perf_counter()
        n = self.n
        self._current_positions(velocities=True)
        physics.close_pair_collisions(self.pos_s, self.vel_s, n, self.ff_start, self.ff_list,
                                      self.case.resolution.collisions * self.case.dr, self.collision_part, self.dv_coll)
        self.p.vel += self.dv_coll[:n]
        self.times.add("collisions", t0)

    def _support_field(self) -> None:
        """At the current positions of own and ghost particles (``pos_s``, ``vol_s``): the pairs
        within 2h (``ff_in``; about half of the Verlet lists' entries, the stage lists are remade at
        the next step's first stage) and ``physics.shifting_field``'s lambda (ghosts included) and
        shift direction, what ``_shift`` and ``_consist`` read."""
        p, n = self.p, self.n
        self.pos_s[:n] = p.pos
        self.vol_s[:n] = p.vol
        self.exchange_ghosts(self.pos_s, self.vol_s)
        support_r2 = 4.0 * self.case.h * self.case.h
        self.pairs.within_support(self.pos_s, self.pos_s, self.ff_start, self.ff_list, support_r2, self.ff_in_start, self.ff_in,
                                  self.ff_end, physics.PAIR_VECTOR)
        self.shifting_field(self.pos_s, self.vol_s, self.ff_in_start, self.ff_end, self.ff_in, self.wall_pos,
                            self.fw_start, self.fw_list, self.prm, self.w_dr, self.lam, self.dsh)
        self.exchange_ghosts(self.lam)

    @property
    def s0(self) -> float:
        """The volume consistency's interior target, the kernel sum of the t = 0 lattice at full
        support (the last of its knots; the consistency on)."""
        return float(self.knot_s[-1])

    def _consist(self) -> None:
        """The volumes relaxed toward what the particles' arrangement says at the step's end
        (``physics.volume_consistency``, ``resolution.consistency``), away from the walls."""
        t0 = time.perf_counter()
        self._support_field()
        physics.volume_consistency(self.pos_s, self.vol_s, self.ff_in_start, self.ff_end, self.ff_in, self.prm, self.lam,
                                   self.knot_lam[0] - CONSIST_LAMBDA_BELOW, self.tank.normals, self.tank.offsets, self.knot_lam,
                                   self.knot_s, self.consistency_rate, self.vfac)
        self.p.vol *= self.vfac
        self.times.add("consistency", t0)

    def _shift(self, umax: float) -> None:
        """Particle shifting at the end of the step (``physics.shifting``), over the new
        positions of own and ghost particles; velocities and volumes move with the particle."""
        t0 = time.perf_counter()
        self._support_field()
        # CFL Ma (2h)^2 = 4 h U dt (dt = CFL h / c0), Ma = U / c0 with U the step's speed bound,
        # at most SHIFT_MACH_MAX: the Mach number delta+-SPH is designed for
        scale = 4.0 * self.case.h * min(umax, SHIFT_MACH_MAX * self.case.fluid.c0) * self.dt
        physics.shifting(self.pos_s, self.vol_s, self.ff_in_start, self.ff_end, self.ff_in, self.prm, self.lam, self.dsh,
                         scale, SHIFT_LAMBDA_SURFACE, SHIFT_LAMBDA_SPRAY, self.tank.normals, self.tank.offsets,
                         self.shift)
        self.p.pos += self.shift
        self.times.add("shifting", t0)

    def advance_to(self, t_end: float, every=None) -> None:
        """Step to ``t_end`` with diagnostics (and their divergence checks) after every step,
        then ``every(self)`` when given; the step's speed bound comes from the last diagnostics."""
        umax = 0.0
        while self.t < t_end - 1e-12:
            self.advance(umax)
            umax = self.diagnostics().max_mach * self.case.fluid.c0
            if every is not None:
                every(self)

    # ---- outputs ------------------------------------------------------------
    def pressures(self) -> np.ndarray:
        """Pressures of the own particles in the current state [Pa]."""
        n = self.n
        physics.eos(self.p.vol, self.p.mass, self.prm.rho0, self.prm.c0, self.rho[:n], self.pres[:n])
        return self.pres[:n]

    def probe_pressures(self) -> np.ndarray:
        """Pressure at each probe, averaged over its sensor face [Pa]; 0 where the probe is dry.

        ``output.probe_reading`` "wall-load" (default): the normal load the wall model applies,
        per unit area (``wall_load``), what a transducer in the wall measures; it is zero
        exactly when no fluid pair presses on the wall there. "shepard": the particles'
        pressures averaged near the face.
        """
        if self.case.output.probe_reading == "wall-load":
            t0 = time.perf_counter()
            out = self.sensor_average(self.global_load(self.wall_load_sums()) * self.load_quantum)
            self.times.add("probes", t0)
            return out
        t0 = time.perf_counter()
        at = np.zeros(len(self.probe_points))
        if len(at):
            self.pressures()
            physics.shepard_pressure(self.probe_points, self.p.pos, self.p.vol, self.rho, self.pres, self.cell_start,
                                     self.grid.origin, self.grid.cell, self.grid.dims_array(), self.prm,
                                     self.frame(self.t), self.case.limits.probe_wet_fraction, at)
        self.times.add("probes", t0)
        return self.sensor_average(at)

    def wall_load_sums(self) -> np.ndarray:
        """``physics.wall_load`` over the own particles at the current state, in ``load_quantum``
        (int64 per sensor point). The ``riemann-muscl`` wall's reconstruction takes the
        gradients of the step's last stage."""
        out = np.zeros(len(self.probe_points), dtype=np.int64)
        if len(out):
            self.pressures()
            m, n = self.load_map, self.n
            physics.wall_load(self.p.pos, self.p.vel, self.p.vol, self.p.mass, self.rho[:n], self.pres[:n], self.gradp,
                              self.gradu, self.wall_pos, self.wall_nrm, self.wall_off, self.wall_vol, self.fw_start,
                              self.fw_list, self.prm, self.frame(self.t), m.start, m.point, m.weight, self.tank.normals,
                              self.tank.offsets, m.plane_start, m.plane_points, self.probe_points, m.t1, m.t2, m.scale,
                              self.case.dr, *self.repulsion, self.load_quantum, out)
        return out

    def _unit_wall_load(self, walls: np.ndarray, water: np.ndarray) -> np.ndarray:
        """Normal load of boundary particles ``walls`` from fluid points ``water`` at rest in a
        uniform unit pressure, through the wall model's own pair (``physics.uniform_wall_load``)."""
        out = np.zeros(len(walls))
        physics.uniform_wall_load(self.wall_pos, self.wall_nrm, self.wall_off, self.wall_vol, walls, water,
                                  self.case.dr**self.case.dims, self.prm, out)
        return out

    def global_load(self, sums: np.ndarray) -> np.ndarray:
        """The wall-load sums of all ranks (one rank: its own)."""
        return sums

    def sensor_average(self, at: np.ndarray) -> np.ndarray:
        """Probe values from the values at the sensor-face points (a dry point counts 0) [Pa]."""
        return np.bincount(self.probe_owner, weights=self.probe_weight * at, minlength=len(self.probe_pos))

    def motion_sample(self) -> np.ndarray:
        """DOFs at the current time: translations [m], rotations [deg] (simulated scale)."""
        q = self.motion(self.t)[0].copy()
        q[list(ROTATIONS)] = np.degrees(q[list(ROTATIONS)])
        return q

    def diagnostics(self) -> Diagnostics:
        t0 = time.perf_counter()
        p = self.p
        sv, ke, mz, umax, dmax, nout, nbad = self.reduce_state(*reduce_state(
            p.pos, p.vel, p.vol, p.mass, self.prm.rho0, self.tank.normals, self.tank.offsets))
        self.times.add("diagnostics", t0)
        if nbad:
            raise Diverged(f"{nbad} particle(s) with non-finite state at step {self.step} (t = {self.t:.6g} s); "
                           f"{self.where('nonfinite')}")
        d = Diagnostics(self.step, self.t, sv, self.global_sum(float(p.mass.sum())), ke, self.case.fluid.g * mz,
                        umax / self.prm.c0, dmax, int(nout))
        if nout:
            raise Diverged(f"{nout} particle(s) escaped the tank at step {self.step} (t = {self.t:.6g} s); "
                           f"{self.where('outside')}; max Mach {d.max_mach:.3g}", d)
        if dmax > self.case.limits.max_drho:
            lim = self.case.limits.max_drho
            over = int(self.global_sum(float(np.count_nonzero(np.abs(p.mass / p.vol / self.prm.rho0 - 1.0) > lim))))
            raise Diverged(f"max |drho/rho| = {dmax:.3g} passed limits.max_drho = {lim:g} at step {self.step} "
                           f"(t = {self.t:.6g} s) in {over} particle(s); {self.where('drho')}; max Mach {d.max_mach:.3g}", d)
        return d

    def where(self, what: str) -> str:
        """Where the run left its range, for its divergence message (once, when it stops): the
        particle with the largest |drho/rho| (``what`` "drho"), the furthest outside the tank
        ("outside"), the closer of the closest pair ("spacing") or the first non-finite one
        ("nonfinite"), by its id and position, the two walls it is nearest with their distances,
        its Mach number, |drho/rho| and nearest neighbour. Each rank proposes its own; the worst
        wins."""
        p, n, dr = self.p, self.n, self.case.dr
        self._current_positions()
        best = (-math.inf, "no particle")
        if n:
            pos, vel = p.pos[:n], p.vel[:n]
            drho = np.abs(p.mass[:n] / p.vol[:n] / self.prm.rho0 - 1.0)
            signed = self.tank.signed(pos)
            if what == "nonfinite":
                bad = ~np.isfinite(pos).all(axis=1) | ~np.isfinite(vel).all(axis=1) | ~np.isfinite(p.vol[:n])
                score = bad.astype(float)
            elif what == "outside":
                score = -signed.min(axis=1)
            elif what == "spacing":
                d, _ = cKDTree(self.pos_s[: n + self.n_ghost]).query(pos, k=2)
                score = -d[:, 1]
            else:
                score = np.where(np.isfinite(drho), drho, math.inf)
            i = int(np.argmax(score))
            x = pos[i]
            if np.isfinite(x).all():
                names = self.tank.wall_names()
                walls = ", ".join(f"{signed[i, k] / dr:.2g} dr from the {names[k]}" for k in np.argsort(signed[i])[:2])
                others = np.delete(self.pos_s[: n + self.n_ghost], i, axis=0)
                near = float(np.sqrt(((others - x) ** 2).sum(axis=1).min())) / dr if len(others) else math.inf
                at = f"(x, y, z) = ({x[0]:.4g}, {x[1]:.4g}, {x[2]:.4g}) m" if self.case.dims == 3 else f"(y, z) = ({x[1]:.4g}, {x[2]:.4g}) m"
                text = (f"particle {int(p.gid[i])} at {at}, {walls}, Mach {np.linalg.norm(vel[i]) / self.prm.c0:.3g}, "
                        f"|drho/rho| {drho[i]:.3g}, nearest neighbour {near:.2g} dr")
            else:
                text = f"particle {int(p.gid[i])} (its position is not finite)"
            best = (float(score[i]), text)
        return max(self.gather_small(best), key=lambda b: b[0])[1]

    def _current_positions(self, volumes: bool = False, velocities: bool = False) -> None:
        """``pos_s`` (with ``volumes`` ``vol_s``, with ``velocities`` ``vel_s`` too) set to the
        current state, own and ghost (one halo exchange: every rank calls it)."""
        n = self.n
        arrays = [self.pos_s]
        self.pos_s[:n] = self.p.pos
        if volumes:
            self.vol_s[:n] = self.p.vol
            arrays.append(self.vol_s)
        if velocities:
            self.vel_s[:n] = self.p.vel
            arrays.append(self.vel_s)
        self.exchange_ghosts(*arrays)

    def spacing(self) -> tuple[float, float]:
        """(share of the particles within ``SPACING_CLOSE`` dr of another, the closest pair [dr]),
        over every rank, at the current positions (the halo brought up to date first: one
        exchange, so every rank count reads the same)."""
        t0 = time.perf_counter()
        n = self.n
        self._current_positions()
        dr = self.case.dr
        count, d2 = spacing(self.pos_s, n, self.ff_start, self.ff_list, (SPACING_CLOSE * dr) ** 2)
        total = self.global_sum(float(n))
        closest = -self.global_max(-math.sqrt(d2) if math.isfinite(d2) else -math.inf)
        self.times.add("diagnostics", t0)
        return self.global_sum(float(count)) / max(total, 1.0), closest / dr

    def thin_share(self) -> float:
        """The share of the particles inside the water, over every rank, whose kernel sum is
        below ``FILL_THIN`` (``diagnostics.thin_count``), at the current positions and volumes
        (one halo exchange); 0 when no particle is inside."""
        t0 = time.perf_counter()
        n = self.n
        self._current_positions(volumes=True)
        inside, count = thin_count(self.pos_s, self.vol_s, n, self.ff_start, self.ff_list, self.wall_pos, self.fw_start,
                                   self.fw_list, self.prm.kernel, self.prm.alpha, self.prm.h, FILL_INSIDE,
                                   FILL_THIN)
        inside = self.global_sum(float(inside))
        self.times.add("diagnostics", t0)
        return self.global_sum(float(count)) / inside if inside > 0 else 0.0

    def mean_neighbours(self) -> float:
        """Mean number of fluid + wall neighbours inside the support 2h (at the last stage state)."""
        pos, r2 = self.pos_s, 4.0 * self.case.h**2
        nf = physics.count_within(pos, pos, self.ff_start, self.ff_list, r2)
        nw = physics.count_within(pos, self.wall_pos, self.fw_start, self.fw_list, r2)
        return (nf + nw) / max(self.n, 1)


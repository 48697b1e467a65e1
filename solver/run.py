"""Driving a run: the step loop, sampling, snapshots, status, run.json.

``run_case`` is what ``slosh run`` calls. The loop hands every output to the sinks; the
only file it writes itself is ``run.json``, the run's summary and final state.
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import time
from pathlib import Path

import h5py
import numba
import numpy as np

from solver import __version__, checkpoint, compressibility, physics, signals
from solver.case import CASE_HASH_VERSION, Case, CaseError, build_case
from solver.initial import Particles
from solver.library import apply_overrides
from solver.scaling import Froude
from solver.simulation import FILL_THIN, SPACING_CLOSE, Diverged, Simulation
from solver.sink import HDF5Sink, ProbeBatch, RunMeta, Sink, Snapshot, Status, StatusFileSink
from solver.states import RunState

#: probe samples per batch handed to the sinks (and the most a crash can lose from probes.h5)
PROBE_BATCH = 256
#: a batch is handed out after this much wall time even when not full [s], so live
#: consumers of a slow (large) run see samples within a second
PROBE_FLUSH_WALL = 0.5

#: fewer own particles than this per numba thread and a step costs more on more threads (2 threads
#: on 2 cores, 2026-12-17: wall time 1.01x at 24 particles, 0.98x at 32, 1.05x faster at 50, 1.44x at
#: 98 in 2D; 1.58x at 100 in 3D): a run uses at most n / this many threads
MIN_PARTICLES_PER_THREAD = 32
#: Runner.check_spacing's interval [steps] (and at each snapshot): a pairing field collapses over
#: thousands of steps (the 2D storm of issue 34: 0 to 36 % of its particles in 20,000), and one
#: check costs about a pass over the Verlet lists
SPACING_EVERY = 100


class Progress:
    """One-line progress on a terminal (sim time, steps/s, ETA); sparse lines otherwise."""

    def __init__(self, enabled: bool, stream=sys.stderr):
        self.stream = stream
        self.enabled = enabled
        self.tty = enabled and stream.isatty()
        self._last = 0.0

    def update(self, st: Status, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last < (0.5 if self.tty else 10.0):
            return
        self._last = now
        frac = st.time / st.t_end if st.t_end else 1.0
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        line = (f"[{bar}] t = {st.time:.4g}/{st.t_end:.4g} s (simulated) | step {st.step} | "
                f"{st.steps_per_s:.1f} steps/s | ETA {_hms(st.eta_s)} | Ma {st.max_mach:.3f} | "
                f"paired {100 * st.paired:.2f} %")
        if self.tty:
            self.stream.write("\r" + line + "\x1b[K")
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")


def _hms(s: float) -> str:
    if not math.isfinite(s):
        return "--"
    s = int(s)
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}"


class Control:
    """Requests from outside the step loop, honoured at the end of a step.

    Signals (installed by ``install_signals``): SIGUSR1 and SIGTERM pause (checkpoint and
    exit ``paused``; SIGTERM is best effort, launchers may follow it with SIGKILL), SIGUSR2
    writes a checkpoint and goes on, SIGINT stops (``cancelled``). The Zenoh publisher wires
    the control messages of ``slosh/<job>/control`` (``services.publisher``) to the same flags.
    """

    def __init__(self) -> None:
        self.pause = False
        self.stop = False
        self.checkpoint = False

    def install_signals(self) -> None:
        signal.signal(signal.SIGUSR1, lambda *_: setattr(self, "pause", True))
        signal.signal(signal.SIGTERM, lambda *_: setattr(self, "pause", True))
        signal.signal(signal.SIGUSR2, lambda *_: setattr(self, "checkpoint", True))
        signal.signal(signal.SIGINT, lambda *_: setattr(self, "stop", True))
        for sig in signals.take():  # those that came while the run started (solver/signals.py)
            signal.raise_signal(sig)


class Runner:
    """Steps a Simulation to t_end, sampling probes, snapshots and status into sinks."""

    def __init__(self, case: Case, sinks: list[Sink], *, progress: bool = True, checkpoint_dir: Path | None = None,
                 control: Control | None = None, resume: checkpoint.Checkpoint | None = None, comm=None):
        self.case = case
        self.inputs = case.input_digests()  # what a resume must find unchanged (check_inputs_unchanged)
        self.case_hash = case.case_hash(self.inputs)  # of the inputs read now, in the meta and run.json
        self.sinks = sinks
        self.comm = comm  # an mpi4py communicator of more than one rank, or None
        self.root = comm is None or comm.rank == 0
        self.progress = Progress(progress and self.root)
        self.control = control or Control()
        self.checkpoint_dir = checkpoint_dir
        self.n_steps = case.n_steps
        self._buf: list[tuple] = []
        self._last_flush = time.monotonic()
        self._last_snapshot = -1  # step of the latest snapshot (the final one may coincide)
        self.last = None  # latest Diagnostics
        self.spacing = (0.0, 1.0)  # latest Simulation.spacing: paired share, closest pair [dr]
        self.thin = 0.0  # latest Simulation.thin_share
        self.last_checkpoint: int | None = None
        self.failure: str | None = None  # "diverged": what a failed run.json says so a resume is not offered
        if resume is None:
            self.sim = self._simulation(case)
            self.epoch = 0
            self.loop = {"umax": 0.0, "max_mach": 0.0, "max_drho": 0.0, "max_paired": 0.0, "min_spacing": 1.0,
                         "max_thin": 0.0, "v0": self.sim.global_sum(float(self.sim.p.vol.sum())), "rebuilds": 0, "wall_corrections": 0}
        else:
            a = resume.arrays
            parts = Particles(a["pos"].copy(), a["vel"].copy(), a["vol"].copy(), a["mass"].copy(), a["gid"].copy())
            self.sim = self._simulation(case, parts, a["ref"])
            self.sim.step, self.sim.t = resume.step, resume.time
            self.epoch = resume.epoch + 1
            self.loop = {"max_paired": 0.0, "min_spacing": 1.0, "max_thin": 0.0, **resume.runner}  # (older checkpoints)
            self.sim.rebuilds = self.loop["rebuilds"]
            # the stored count is the all-rank total: carry it on the root only
            self.sim.wall_corrections = self.loop["wall_corrections"] if self.root else 0
            self.last_checkpoint = resume.step
        self.start_step = self.sim.step

    def _simulation(self, case: Case, parts: Particles | None = None, ref: np.ndarray | None = None) -> Simulation:
        if self.comm is None:
            return Simulation(case, parts, ref)
        from solver.parallel import DistributedSimulation  # mpi4py only where ranks run

        return DistributedSimulation(case, self.comm, parts, ref)

    def _gathered(self) -> dict | None:
        """Every particle (sorted as a one-rank run stores them) on the root, None elsewhere."""
        s = self.sim
        if self.comm is not None:
            return s.gather()
        return {"pos": s.p.pos, "vel": s.p.vel, "vol": s.p.vol, "mass": s.p.mass, "gid": s.p.gid, "ref": s.ref}

    @property
    def max_mach(self) -> float:
        return self.loop["max_mach"]

    @property
    def max_drho(self) -> float:
        return self.loop["max_drho"]

    def check_spacing(self) -> None:
        """Measure the particle spacing (every ``SPACING_EVERY`` steps and at each snapshot) and
        stop the run as failed when the field has collapsed (``limits.max_paired``) or spread
        apart (``limits.max_thin``, ``Simulation.thin_share``), before it records pressures from
        it: paired particles carry a pressure the field no longer means, and a spread field
        stands higher than its volume."""
        s, lim = self.sim, self.case.limits
        paired, closest = self.spacing = s.spacing()
        self.loop["max_paired"] = max(self.loop["max_paired"], paired)
        self.loop["min_spacing"] = min(self.loop["min_spacing"], closest)
        if paired > lim.max_paired:
            raise Diverged(f"the particle field collapsed: {100 * paired:.2f} % of the particles within "
                           f"{SPACING_CLOSE:g} dr of another passed limits.max_paired = {100 * lim.max_paired:g} % "
                           f"(closest pair {closest:.2g} dr) at step {s.step} (t = {s.t:.6g} s), checked every {SPACING_EVERY} steps; "
                           f"closest: {s.where('spacing')}; stopped before this step's probes were sampled", self.last)
        thin = self.thin = s.thin_share()
        self.loop["max_thin"] = max(self.loop["max_thin"], thin)
        if thin > lim.max_thin:
            raise Diverged(f"the particle field spread apart: {100 * thin:.1f} % of the particles inside the water have "
                           f"a kernel sum sum_j V_j W_ij below {FILL_THIN:g} (their spacing wider than their volumes say), "
                           f"passed limits.max_thin = {100 * lim.max_thin:g} % at step {s.step} (t = {s.t:.6g} s), checked "
                           f"every {SPACING_EVERY} steps: the pressures no longer hold the water at its volume, which "
                           f"stands higher than it was poured (issue 34: resolution.shifting = \"delta-plus\" does this in a "
                           f"long 2D storm; the defaults spread too, about ten times slower); stopped before this step's "
                           f"probes were sampled", self.last)

    # ---- outputs ------------------------------------------------------------
    def meta(self) -> RunMeta:
        c = self.case
        names = [p.name for p in c.probes]
        lim = compressibility.limits(c)
        n = int(self.sim.global_sum(self.sim.n))
        return RunMeta(c.resolved_dict(), self.case_hash, c.dims, n, self.sim.dt, names, self.sim.probe_pos,
                       self.sim.probe_nrm, self.epoch,
                       {"p_reliable": lim.p_reliable, "p_hammer": lim.p_hammer, "p_cap": lim.p_cap,
                        "wc_drho": c.limits.wc_drho, "wc_mach": c.limits.wc_mach},
                       resume_step=self.start_step if self.epoch else None, probe_sizes=self.sim.probe_size)

    def _emit(self, name: str, obj) -> None:
        for s in self.sinks:
            getattr(s, name)(obj)

    def _sample(self) -> None:
        s = self.sim
        self._buf.append((s.step, s.t, s.probe_pressures().copy(), s.motion_sample()))
        if len(self._buf) >= PROBE_BATCH or time.monotonic() - self._last_flush >= PROBE_FLUSH_WALL:
            self._flush_probes()

    def _flush_probes(self) -> None:
        self._last_flush = time.monotonic()
        if not self._buf:
            return
        step, t, p, m = zip(*self._buf)
        self._buf = []
        self._emit("on_probes", ProbeBatch(self.epoch, np.array(step, dtype=np.int64), np.array(t),
                                           np.array(p).reshape(len(step), -1), np.array(m)))

    def _snapshot(self) -> None:
        s = self.sim
        if s.step == self._last_snapshot:
            return
        self._last_snapshot = s.step
        a = self._gathered()
        if a is None:
            return
        order = np.argsort(a["gid"])
        rho, p = np.empty(len(order)), np.empty(len(order))
        physics.eos(a["vol"], a["mass"], self.case.fluid.rho0, self.case.fluid.c0, rho, p)
        self._emit("on_snapshot", Snapshot(self.epoch, s.step, s.t, a["gid"][order].copy(), a["pos"][order].copy(),
                                           a["vel"][order].copy(), p[order], a["vol"][order].copy()))

    def write_checkpoint(self) -> None:
        """Flush the probe history, then write the state (the two stay consistent)."""
        if self.checkpoint_dir is None:
            return
        self._flush_probes()
        s = self.sim
        self.loop["rebuilds"] = s.rebuilds
        self.loop["wall_corrections"] = int(s.global_sum(s.wall_corrections))
        arrays = self._gathered()
        self.last_checkpoint = s.step
        if arrays is None:
            return
        ck = checkpoint.Checkpoint(s.step, s.t, self.epoch, arrays, dict(self.loop), self.case.resolved_dict(),
                                   inputs=self.inputs)
        checkpoint.write(self.checkpoint_dir, ck, keep=self.case.output.checkpoint_keep)

    def status(self, state: RunState, wall: float, steps_done: int) -> Status:
        s = self.sim
        rate = steps_done / wall if wall > 0 else 0.0
        left = self.n_steps - s.step
        cores = numba.get_num_threads()
        ranks = 1 if self.comm is None else self.comm.size
        n = int(s.global_sum(s.n))
        eff = wall * cores * ranks / max(steps_done, 1) / n * 1e6 if steps_done else 0.0
        return Status(state.value, s.step, s.t, s.dt, self.case.time.t_end, rate,
                      left / rate if rate > 0 else math.inf, n, ranks, eff, self.max_mach, self.max_drho,
                      s.global_sum(float(s.p.vol.sum())) / self.loop["v0"] - 1.0,
                      imbalance=getattr(s, "imbalance", 1.0), last_checkpoint=self.last_checkpoint,
                      paired=self.spacing[0], min_spacing=self.spacing[1])

    # ---- the loop -----------------------------------------------------------
    def _checkpoint_due(self) -> bool:
        o = self.case.output
        return (o.checkpoint_every > 0 and self.sim.step % o.checkpoint_every == 0) or self.control.checkpoint

    def run(self) -> dict:
        """Step to t_end (or to a stop, pause or divergence) on at most one numba thread per
        ``MIN_PARTICLES_PER_THREAD`` own particles; the process's thread count is restored after."""
        before = numba.get_num_threads()
        numba.set_num_threads(max(1, min(before, self.sim.n // MIN_PARTICLES_PER_THREAD)))
        try:
            return self._run()
        finally:
            numba.set_num_threads(before)

    def _run(self) -> dict:
        c, s, ctl = self.case, self.sim, self.control
        self._emit("on_start", self.meta())
        snap_every = c.output.snapshot_every
        next_snap = (math.floor(s.t / snap_every + 1e-9) + 1) * snap_every if snap_every > 0 else math.inf
        if self.epoch == 0:
            self._sample()
            self._snapshot()
        t_start = time.perf_counter()
        last_status = last_ckpt = t_start
        state, reason = RunState.COMPLETED, None
        try:
            while s.step < self.n_steps:
                s.advance(self.loop["umax"])
                d = self.last = s.diagnostics()
                self.loop["umax"] = d.max_mach * c.fluid.c0
                self.loop["max_mach"] = max(self.max_mach, d.max_mach)
                self.loop["max_drho"] = max(self.max_drho, d.max_drho)
                snap_due = s.t >= next_snap - 1e-12 * snap_every
                if s.step % SPACING_EVERY == 0 or snap_due:
                    self.check_spacing()
                if s.step % c.output.probe_every == 0:
                    self._sample()
                if snap_due:
                    self._snapshot()
                    next_snap += snap_every
                now = time.perf_counter()
                status_due = self.root and now - last_status >= c.output.status_every
                if self.root and c.output.checkpoint_wall > 0 and now - last_ckpt >= c.output.checkpoint_wall:
                    ctl.checkpoint = True
                if self.comm is not None:  # every rank acts on what any rank was asked (the root's timers)
                    flags = np.array([ctl.stop, ctl.pause, ctl.checkpoint, status_due], dtype=np.int64)
                    agreed = np.zeros_like(flags)
                    self.comm.Allreduce(flags, agreed, op=_mpi_max())
                    ctl.stop, ctl.pause, ctl.checkpoint, status_due = (bool(x) for x in agreed)
                if ctl.stop:
                    state, reason = RunState.CANCELLED, "stop requested"
                    break
                if ctl.pause:
                    state, reason = RunState.PAUSED, "pause requested"
                    break
                if s.step < self.n_steps and self._checkpoint_due():
                    ctl.checkpoint = False
                    self.write_checkpoint()
                    last_ckpt = now
                if status_due:
                    last_status = now
                    st = self.status(RunState.RUNNING, now - t_start, s.step - self.start_step)
                    self._emit("on_status", st)
                    self.progress.update(st)
        except Diverged as err:
            state, reason = RunState.FAILED, str(err)
            self.failure = "diverged"
            if err.diagnostics is not None:  # the diverged state's max |drho/rho| and Mach are the run's too
                self.loop["max_mach"] = max(self.max_mach, err.diagnostics.max_mach)
                self.loop["max_drho"] = max(self.max_drho, err.diagnostics.max_drho)
        wall = time.perf_counter() - t_start
        if self.comm is not None:
            wall = self.comm.allreduce(wall, op=_mpi_max())
        if state in (RunState.PAUSED, RunState.COMPLETED):
            self.write_checkpoint()  # a completed run can be extended with `slosh resume --set time.t_end=...`
        self._flush_probes()
        if state is RunState.COMPLETED and s.step % c.output.probe_every != 0:
            self._sample()
            self._flush_probes()
        if state is RunState.COMPLETED:
            self._snapshot()
        st = self.status(state, wall, s.step - self.start_step)
        self.progress.update(st, force=True)
        self.progress.close()
        self._emit("on_status", st)
        summary = self.summary(state, reason, wall, st)
        self._emit("on_finish", summary)
        return summary

    def summary(self, state: RunState, reason: str | None, wall: float, st: Status) -> dict:
        c, s = self.case, self.sim
        fr = Froude(c.output.report_scale)
        return {
            "case": c.name,
            "case_hash": self.case_hash,
            "case_hash_version": CASE_HASH_VERSION,
            **({"failure": self.failure} if self.failure else {}),
            "code_version": __version__,
            "dims": c.dims,
            "particles": st.particles,
            "wall_particles": int(len(s.wall_pos)),
            "steps": s.step,
            "dt_s": s.dt,
            "simulated_time_s": s.t,
            "simulated_time_ship_s": s.t * fr.time,
            "report_scale": fr.lam,
            "wall_time_s": wall,
            "threads": numba.get_num_threads(),
            "ranks": st.ranks,
            "load_imbalance": st.imbalance,
            "rebalances": getattr(s, "rebalances", 0),
            "decomposition": s.decomposition(wall),
            "epoch": self.epoch,
            "cpu_efficiency_us": st.cpu_efficiency_us,
            "volume_drift": st.volume_drift,
            "mass_kg": s.global_fsum(s.p.mass),  # exactly rounded: the same on any number of ranks
            "max_mach": self.max_mach,
            "max_drho": self.max_drho,
            "spacing": {"close_dr": SPACING_CLOSE, "paired": st.paired, "closest_dr": st.min_spacing,
                        "max_paired": self.loop["max_paired"], "min_closest_dr": self.loop["min_spacing"],
                        "thin_below": FILL_THIN, "thin": self.thin, "max_thin": self.loop["max_thin"],
                        "checked_every_steps": SPACING_EVERY},
            "neighbour_rebuilds": s.rebuilds,
            "wall_corrections": int(s.global_sum(s.wall_corrections)),
            "kinetic_energy_J": self.last.kinetic if self.last else 0.0,
            "potential_energy_J": self.last.potential if self.last else 0.0,
            "phase_seconds": dict(s.times.seconds),
            "last_checkpoint": self.last_checkpoint,
            "limits": compressibility.limits(c).as_dict(fr.lam),
            "warnings": compressibility.wc_warnings(self.max_drho, self.max_mach, c.limits.wc_drho, c.limits.wc_mach),
            "state": state.value,
            "reason": reason,
        }


def _mpi_max():
    from mpi4py import MPI  # only reached with more than one rank

    return MPI.MAX


def write_run_json(out: Path, summary: dict) -> None:
    tmp = out / "run.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")
    os.replace(tmp, out / "run.json")


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def run_case(case: Case, out: Path, *, extra_sinks: list[Sink] | None = None, progress: bool = True,
             control: Control | None = None, resume: checkpoint.Checkpoint | None = None, comm=None) -> dict:
    """Run ``case`` (or continue it from ``resume``) writing probes.h5, snapshots/, checkpoints/, run.json.

    With ``comm`` (more than one MPI rank) the ranks share the particles; rank 0 writes.
    """
    root = comm is None or comm.rank == 0
    sinks = ([HDF5Sink(out, resume_step=resume.step if resume else None), StatusFileSink(out)] + list(extra_sinks or [])
             if root else [])
    runner = Runner(case, sinks, progress=progress, checkpoint_dir=out / "checkpoints", control=control,
                    resume=resume, comm=comm)
    if root:
        out.mkdir(parents=True, exist_ok=True)
        write_run_json(out, {"case": case.name, "case_hash": runner.case_hash, "case_hash_version": CASE_HASH_VERSION,
                             "state": RunState.RUNNING.value,
                             "dims": case.dims, "epoch": runner.epoch})
    summary = runner.run()
    if root:
        write_run_json(out, summary)
    return summary


#: what a resumed run may change: anything else would break the exact restart
RESUMABLE = ("time.t_end", "output.")

#: scheme fields a checkpoint of an earlier release may lack, with the value that release ran:
#: a resumed run keeps its physics when the defaults move
SCHEME_BEFORE_DEFAULTS = {"wall": "riemann-first-order", "shifting": "none", "collisions": 0.0, "collisions_part": 0.0,
                          "balance": "none", "consistency": 0.0}


def checkpoint_case(stored: dict) -> dict:
    """The case a checkpoint was started with, the scheme fields of earlier releases filled in."""
    case = dict(stored)
    case["resolution"] = {**SCHEME_BEFORE_DEFAULTS, **case.get("resolution", {})}
    return case


def check_inputs_unchanged(case, ck: checkpoint.Checkpoint, log=print) -> None:
    """A resume reads the input files the run started with, or is refused naming the one that
    changed; a checkpoint from before input hashing resumes with a warning."""
    now = case.input_digests()
    if ck.inputs is None:
        if now:
            log(f"warning: {ck.path.name if ck.path else 'the checkpoint'} was written before input files were part "
                f"of the case hash (version 1): cannot check that {', '.join(now)} did not change since the run started")
        return
    for field, then in sorted(ck.inputs.items()):
        cur = now.get(field)
        if cur is None or cur["sha256"] != then["sha256"]:
            raise CaseError(f"{field}: {then['path']} changed since the run started (sha256 {then['sha256'][:12]} then, "
                            f"{cur['sha256'][:12] if cur else 'absent'} now): a resume must read the inputs the run "
                            f"started with; restore the file or start a new run")


def check_probe_file(out: Path, case, ck: checkpoint.Checkpoint) -> None:
    """A resume appends to ``probes.h5`` after the checkpoint's step: the file must be there and
    reach that step, or the rows recorded before it would be lost (an empty file written over a
    missing one) or leave a silent gap (an older copy). Raises CaseError naming what is wrong."""
    path = out / "probes.h5"
    if not path.is_file():
        raise CaseError(f"cannot resume {out}: {path.name} is missing (the checkpoint {ck.path.name if ck.path else ''} "
                        f"continues its probe record at step {ck.step}); restore it or start a new run")
    try:
        with h5py.File(path, "r") as f:
            steps = f["step"]
            last = int(steps[-1]) if steps.shape[0] else -1
    except (OSError, KeyError) as err:
        raise CaseError(f"cannot resume {out}: {path.name} is not a probe record this run wrote ({err})") from None
    due = ck.step - ck.step % case.output.probe_every  # the last probe row at or before the checkpoint
    if last < due:
        raise CaseError(f"cannot resume {out}: {path.name} ends at step {last}, before the checkpoint's last probe row "
                        f"(step {due}): the rows between would be missing; restore the run's own {path.name}")


def resume_run(out: Path, overrides: list[str], *, progress: bool = True, control: Control | None = None,
               log=print, comm=None, extra_sinks: list[Sink] | None = None) -> dict:
    """Continue the run in ``out`` from its newest valid checkpoint."""
    bad = [o for o in overrides if not o.split("=", 1)[0].strip().startswith(RESUMABLE)]
    if bad:
        raise CaseError(f"--set {bad[0]}: a resumed run can only change time.t_end and output.*")
    ck = checkpoint.newest_valid(out / "checkpoints", log=log)
    case = build_case(apply_overrides(checkpoint_case(ck.case), overrides))
    check_inputs_unchanged(case, ck, log if comm is None or comm.rank == 0 else (lambda *_a, **_k: None))
    check_probe_file(out, case, ck)
    if comm is None or comm.rank == 0:
        log(f"resuming {case.name} from {ck.path.name} (step {ck.step}, t = {ck.time:.6g} s, epoch {ck.epoch + 1})")
    return run_case(case, out, progress=progress, control=control, resume=ck, comm=comm, extra_sinks=extra_sinks)


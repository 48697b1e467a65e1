"""Driving a run: the step loop, sampling, snapshots, status, run.json.

``run_case`` is what ``slosh run`` calls. The loop hands every output to the sinks; the
only file it writes itself is ``run.json``, the run's summary and final state.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path

import numba
import numpy as np

from solver import __version__, compressibility
from solver.case import Case
from solver.scaling import Froude
from solver.simulation import Diverged, Simulation
from solver.sink import HDF5Sink, ProbeBatch, RunMeta, Sink, Snapshot, Status
from solver.states import RunState

#: probe samples per batch handed to the sinks (and the most a crash can lose from probes.h5)
PROBE_BATCH = 256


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
                f"{st.steps_per_s:.1f} steps/s | ETA {_hms(st.eta_s)} | Ma {st.max_mach:.3f}")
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


class Runner:
    """Steps a Simulation to t_end, sampling probes, snapshots and status into sinks."""

    def __init__(self, case: Case, sinks: list[Sink], *, progress: bool = True):
        self.case = case
        self.sinks = sinks
        self.sim = Simulation(case)
        self.progress = Progress(progress)
        self.epoch = 0
        self.max_mach = 0.0
        self.max_drho = 0.0
        self.n_steps = case.n_steps
        self.v0 = float(self.sim.p.vol.sum())
        self._buf: list[tuple] = []
        self.last = None  # latest Diagnostics

    # ---- outputs ------------------------------------------------------------
    def meta(self) -> RunMeta:
        c = self.case
        names = [p.name for p in c.probes]
        pos = self.sim.probe_pos
        nrm = np.array([[0.0] * (3 - c.dims) + list(p.normal) for p in c.probes]).reshape(-1, 3)
        nrm = nrm / np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
        lim = compressibility.limits(c)
        return RunMeta(c.resolved_dict(), c.case_hash(), c.dims, self.sim.n, self.sim.dt, names, pos, nrm, self.epoch,
                       {"p_reliable": lim.p_reliable, "p_hammer": lim.p_hammer, "p_cap": lim.p_cap})

    def _emit(self, name: str, obj) -> None:
        for s in self.sinks:
            getattr(s, name)(obj)

    def _sample(self) -> None:
        s = self.sim
        self._buf.append((s.step, s.t, s.probe_pressures().copy(), s.motion_sample()))
        if len(self._buf) >= PROBE_BATCH:
            self._flush_probes()

    def _flush_probes(self) -> None:
        if not self._buf:
            return
        step, t, p, m = zip(*self._buf)
        self._buf = []
        self._emit("on_probes", ProbeBatch(self.epoch, np.array(step, dtype=np.int64), np.array(t),
                                           np.array(p).reshape(len(step), -1), np.array(m)))

    def _snapshot(self) -> None:
        s = self.sim
        order = np.argsort(s.p.gid)
        self._emit("on_snapshot", Snapshot(self.epoch, s.step, s.t, s.p.gid[order].copy(), s.p.pos[order].copy(),
                                           s.p.vel[order].copy(), s.pressures()[order].copy(), s.p.vol[order].copy()))

    def status(self, state: RunState, wall: float, steps_done: int) -> Status:
        s = self.sim
        rate = steps_done / wall if wall > 0 else 0.0
        left = self.n_steps - s.step
        cores = numba.get_num_threads()
        eff = wall * cores / max(steps_done, 1) / s.n * 1e6 if steps_done else 0.0
        return Status(state.value, s.step, s.t, s.dt, self.case.time.t_end, rate,
                      left / rate if rate > 0 else math.inf, s.n, 1, eff, self.max_mach, self.max_drho,
                      float(s.p.vol.sum()) / self.v0 - 1.0)

    # ---- the loop -----------------------------------------------------------
    def run(self) -> dict:
        c, s = self.case, self.sim
        self._emit("on_start", self.meta())
        snap_every = c.output.snapshot_every
        next_snap = snap_every if snap_every > 0 else math.inf
        self._sample()
        self._snapshot()
        t_start = time.perf_counter()
        last_status = t_start
        state, reason = RunState.COMPLETED, None
        umax = 0.0
        try:
            while s.step < self.n_steps:
                s.advance(umax)
                d = self.last = s.diagnostics()
                umax = d.max_mach * c.fluid.c0
                self.max_mach = max(self.max_mach, d.max_mach)
                self.max_drho = max(self.max_drho, d.max_drho)
                if s.step % c.output.probe_every == 0:
                    self._sample()
                if s.t >= next_snap - 1e-12 * snap_every:
                    self._snapshot()
                    next_snap += snap_every
                now = time.perf_counter()
                if now - last_status >= c.output.status_every:
                    last_status = now
                    st = self.status(RunState.RUNNING, now - t_start, s.step)
                    self._emit("on_status", st)
                    self.progress.update(st)
        except Diverged as err:
            state, reason = RunState.FAILED, str(err)
        wall = time.perf_counter() - t_start
        self._flush_probes()
        if state is RunState.COMPLETED and s.step % c.output.probe_every != 0:
            self._sample()
            self._flush_probes()
        if state is RunState.COMPLETED:
            self._snapshot()
        st = self.status(state, wall, s.step)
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
            "case_hash": c.case_hash(),
            "code_version": __version__,
            "dims": c.dims,
            "particles": s.n,
            "wall_particles": int(len(s.wall_pos)),
            "steps": s.step,
            "dt_s": s.dt,
            "simulated_time_s": s.t,
            "simulated_time_ship_s": s.t * fr.time,
            "report_scale": fr.lam,
            "wall_time_s": wall,
            "threads": numba.get_num_threads(),
            "ranks": 1,
            "cpu_efficiency_us": st.cpu_efficiency_us,
            "volume_drift": st.volume_drift,
            "mass_kg": float(s.p.mass.sum()),
            "max_mach": self.max_mach,
            "max_drho": self.max_drho,
            "neighbour_rebuilds": s.rebuilds,
            "wall_corrections": s.wall_corrections,
            "kinetic_energy_J": self.last.kinetic if self.last else 0.0,
            "potential_energy_J": self.last.potential if self.last else 0.0,
            "phase_seconds": dict(s.times.seconds),
            "limits": compressibility.limits(c).as_dict(fr.lam),
            "state": state.value,
            "reason": reason,
        }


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


def run_case(case: Case, out: Path, *, extra_sinks: list[Sink] | None = None, progress: bool = True) -> dict:
    """Run ``case`` writing probes.h5, snapshots/ and run.json to ``out``."""
    runner = Runner(case, [HDF5Sink(out)] + list(extra_sinks or []), progress=progress)
    out.mkdir(parents=True, exist_ok=True)
    write_run_json(out, {"case": case.name, "case_hash": case.case_hash(), "state": RunState.RUNNING.value,
                         "particles": runner.sim.n, "dims": case.dims})
    summary = runner.run()
    write_run_json(out, summary)
    return summary


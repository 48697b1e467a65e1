"""The local launcher: each job is ``slosh run`` (then ``slosh resume``) in its own process
group, under mpiexec for more than one rank, with a queue and a concurrency limit in cores.
With a Zenoh router (``connect``) the jobs stream, and pause / cancel are control messages
on ``slosh/<job>/control`` sent with the operator's credentials (the only identity the
router's ACL lets command a job); without one they are SIGUSR1 (checkpoint, exit
``paused``) and SIGINT (exit ``cancelled``). The run's ``run.json`` says how it ended. Processes outlive the gateway; a restarted gateway finds
them by pid and reconciles from ``run.json`` when they are gone."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from gateway.states import FINAL
from gateway.store import Job, JobStore
from solver.library import case_to_toml
from solver.case import build_case
from solver.states import JobState as S

SLOSH = str(Path(sys.executable).parent / "slosh")
_RUN_TO_JOB = {"completed": S.COMPLETED, "paused": S.PAUSED, "cancelled": S.CANCELLED, "failed": S.FAILED}


class LocalLauncher:
    def __init__(self, store: JobStore, cores: int | None = None, connect: str | None = None, threads: int = 1):
        self.store = store
        self.cores = cores or os.cpu_count() or 1
        self.connect = connect
        self.threads = threads
        self.procs: dict[str, subprocess.Popen] = {}
        # when a job was started here: run.json's mtime and job.log's size then
        self._started: dict[str, tuple[int | None, int]] = {}
        self.lock = threading.Lock()
        self._session = None
        # control messages follow the envelope's rule like every stream: seq from 0 per job,
        # in an epoch of this gateway process (its start, s since 1970), so that a restarted
        # gateway neither leaves a gap nor reuses a number
        self._control_epoch = int(time.time()) & 0xFFFFFFFF
        self._control_seq: dict[str, int] = {}

    @classmethod
    def from_settings(cls, store: JobStore, settings) -> "LocalLauncher":
        return cls(store, cores=settings.cores, connect=settings.connect, threads=settings.threads)

    # ---- commands ----------------------------------------------------------------
    def command(self, job: Job) -> list[str]:
        out = Path(job.out_dir)
        if job.resume:
            cmd = [SLOSH, "resume", str(out)]
        else:
            (out / "case.toml").write_text(case_to_toml(build_case(job.case)))
            cmd = [SLOSH, "run", str(out / "case.toml"), "--out", str(out)]
        cmd += ["--quiet", "--ranks", str(job.ranks), "--threads", str(self.threads)]
        if self.connect:
            cmd += ["--stream", "--job", job.id, "--connect", self.connect]
        return cmd

    def provision(self, job: Job) -> None:
        """A streaming job's signing key in its run directory (``services.signing``): the
        solver signs with it and never sees the master."""
        if not self.connect:
            return
        from services import signing  # zenoh only where jobs stream

        master = signing.read_master()
        if master is not None:
            signing.write_job_key(Path(job.out_dir), job.id, master)

    def start(self, job: Job) -> None:
        out = Path(job.out_dir)
        out.mkdir(parents=True, exist_ok=True)
        self.provision(job)
        log = open(out / "job.log", "a")
        self._started[job.id] = (_mtime(out / "run.json"), log.seek(0, os.SEEK_END))
        p = subprocess.Popen(self.command(job), stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                             env={**os.environ, "NUMBA_NUM_THREADS": str(self.threads)})
        self.procs[job.id] = p
        self.store.update(job.id, state=S.RUNNING, pid=p.pid, reason=None)

    def command_job(self, job: Job, command: str) -> None:
        """``pause`` or ``stop``: the control message when streaming, else the signal."""
        if self.connect:
            try:
                self._control(job.id, command)
                return
            except Exception as err:  # the router is down: the signal still works on this host
                print(f"gateway: control message to {job.id} failed ({err}); sending a signal", file=sys.stderr)
        self.signal(job, signal.SIGUSR1 if command == "pause" else signal.SIGINT)

    def _control(self, job_id: str, command: str) -> None:
        from services import wire  # zenoh only where jobs stream
        from services.wire.envelope import Envelope
        from services.zsession import credentials, open_session

        if self._session is None:
            self._session = open_session([self.connect], credentials("operator"))
        seq = self._control_seq.get(job_id, 0)
        self._session.put(wire.key(job_id, "control"), wire.models.Control(command=command, by="gateway").encode(),
                          attachment=Envelope.now(seq, self._control_epoch).pack())
        self._control_seq[job_id] = seq + 1

    def started(self, job: Job) -> bool:
        """Whether a job the store has queued is in fact running (never here: start() records it)."""
        return False

    def withdraw(self, job: Job) -> None:
        """A queued job is paused or cancelled: nothing runs here yet (Slurm cancels its submission)."""

    def signal(self, job: Job, sig: int) -> None:
        if job.pid:
            try:
                os.kill(job.pid, sig)  # the slosh process forwards it to mpiexec and the ranks
            except ProcessLookupError:
                pass

    # ---- the loop ------------------------------------------------------------------
    def _alive(self, job: Job) -> bool:
        p = self.procs.get(job.id)
        if p is not None:
            return p.poll() is None
        if not job.pid:
            return False
        try:
            os.kill(job.pid, 0)
        except ProcessLookupError:
            return False
        try:  # the pid may have been reused after a reboot: check it is our job
            return job.out_dir in Path(f"/proc/{job.pid}/cmdline").read_bytes().decode(errors="replace")
        except OSError:
            return False

    def _ended(self, job: Job) -> None:
        p = self.procs.pop(job.id, None)
        path = Path(job.out_dir) / "run.json"
        started = self._started.pop(job.id, None)
        if started is not None and _mtime(path) == started[0]:
            # this start never got to write run.json (a resume refused, no router, bad input):
            # what run.json says is the previous run's, not this one's
            code = p.returncode if p is not None else None
            reason = (f"the run exited{f' with code {code}' if code is not None else ''} before it started: "
                      f"{_last_error(Path(job.out_dir) / 'job.log', since=started[1])}")
            self.store.update(job.id, state=S.FAILED, pid=None, reason=reason, resume=job.resume)
            return
        try:
            run = json.loads(path.read_text())
        except (OSError, ValueError):
            run = {"state": "failed", "reason": "the run ended without writing run.json"}
        state = _RUN_TO_JOB.get(run.get("state"), S.FAILED)
        reason = run.get("reason") if state is not S.COMPLETED else None
        if run.get("state") == "running":
            reason = "the run's processes died (see job.log)"
        self.store.update(job.id, state=state, pid=None, reason=reason, resume=state is S.PAUSED)

    def tick(self) -> None:
        with self.lock:
            jobs, _ = self.store.list(limit=10_000, dismissed=True)
            busy = 0
            for j in jobs:
                if j.state in (S.RUNNING, S.PAUSING):
                    if self._alive(j):
                        busy += j.ranks * self.threads
                    else:
                        self._ended(j)
            for j in sorted((j for j in jobs if j.state is S.QUEUED), key=lambda j: j.created_ns):
                if busy + j.ranks * self.threads > self.cores and busy > 0:
                    break
                self.start(self.store.get(j.id, dismissed=True))
                busy += j.ranks * self.threads

    def reconcile(self) -> None:
        """One tick whose errors are reported, never raised (the API stays up, the loop goes on)."""
        try:
            self.tick()
        except Exception as err:
            print(f"gateway launcher: {err}", file=sys.stderr)

    def run_forever(self, stop: threading.Event, every: float = 0.5) -> None:
        while not stop.wait(every):
            self.reconcile()

    def is_final(self, job: Job) -> bool:
        return job.state in FINAL


def _mtime(path: Path) -> int | None:
    try:
        return path.stat().st_mtime_ns
    except OSError:
        return None


def _last_error(log: Path, since: int = 0, tail: int = 16384) -> str:
    """The last ``error:`` line that a job's log got after offset ``since`` (else its last line)."""
    try:
        with open(log, "rb") as f:
            f.seek(max(since, f.seek(0, 2) - tail))
            lines = [ln.strip() for ln in f.read().decode(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return "see job.log"
    errors = [ln for ln in lines if ln.startswith("error:")]
    return (errors or lines or ["see job.log"])[-1][:500]

"""The Slurm launcher: each submission of a job is ``sbatch --parsable`` of the template in
``deploy/slurm/`` (the run under ``exec`` so Slurm's signals reach it; its ranks under the
environment's mpiexec inside the allocation). Slurm queues and places the jobs, so there is
no concurrency limit here.

- queued: submitted, pending in Slurm (``squeue``); running once Slurm starts it;
- pause: ``scancel --batch --signal=USR1`` (or the Zenoh control message when the jobs
  stream): checkpoint and exit ``paused``, the allocation is released;
- resume: a new submission (``slosh resume``) from the checkpoint;
- cancel: ``scancel --batch --signal=INT`` (the run ends ``cancelled``), then ``scancel``
  if it is still there after ``kill_wait``; a pending submission is simply ``scancel``-ed;
- the time limit: ``--signal=B:USR1@grace`` checkpoints and exits the run before it; a job
  the user did not pause is then resubmitted from that checkpoint;
- reconcile (every tick and after a gateway restart): ``squeue`` for live submissions, then
  the run's ``run.json``; ``sacct`` (or ``scontrol show job`` where accounting is off) says why
  a submission ended without one.
"""

from __future__ import annotations

import shlex
import subprocess
import sys
import time
from pathlib import Path
from string import Template

from gateway.launcher import LocalLauncher
from gateway.store import Job, JobStore
from solver.states import JobState as S

TEMPLATE = Path(__file__).resolve().parents[1] / "deploy" / "slurm" / "slosh-job.sbatch"
CANCEL_REQUESTED = "cancel requested"
LIVE = {"PENDING", "CONFIGURING", "RUNNING", "COMPLETING", "SUSPENDED", "REQUEUED", "RESIZING", "SIGNALING",
        "STAGE_OUT", "REQUEUE_HOLD", "REQUEUE_FED", "RESV_DEL_HOLD", "STOPPED"}


class SlurmError(RuntimeError):
    pass


class SlurmLauncher(LocalLauncher):
    def __init__(self, store: JobStore, *, connect: str | None = None, threads: int = 1, template: Path | None = None,
                 options: str = "", time_limit: str = "", grace: int = 300, kill_wait: float = 60.0,
                 poll: float = 2.0):
        super().__init__(store, cores=None, connect=connect, threads=threads)
        self.template = Template((template or TEMPLATE).read_text())
        self.options = shlex.split(options)
        self.time_limit = time_limit
        self.grace = grace
        self.kill_wait = kill_wait
        self.poll = poll  # [s] between ticks (one squeue each)

    @classmethod
    def from_settings(cls, store: JobStore, settings) -> "SlurmLauncher":
        return cls(store, connect=settings.connect, threads=settings.threads, template=settings.slurm_template,
                   options=settings.slurm_options, time_limit=settings.slurm_time, grace=settings.slurm_grace,
                   poll=settings.slurm_poll)

    # ---- Slurm commands ---------------------------------------------------------------
    def _slurm(self, *cmd: str, check: bool = True) -> str:
        try:
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        except FileNotFoundError:
            raise SlurmError(f"{cmd[0]}: not found (is this a Slurm login node?)") from None
        except OSError as err:
            raise SlurmError(f"{cmd[0]}: {err}") from None
        except subprocess.TimeoutExpired:
            raise SlurmError(f"{' '.join(cmd)}: no answer from Slurm in 60 s") from None
        if check and r.returncode != 0:
            raise SlurmError(f"{' '.join(cmd)}: {r.stderr.strip() or r.returncode}")
        return r.stdout

    def script(self, job: Job) -> str:
        lines = [f"#SBATCH {o}" for o in self.options]
        if self.time_limit:
            lines.append(f"#SBATCH --time={self.time_limit}")
        return self.template.substitute(name=f"slosh-{job.id}"[:64], ranks=job.ranks, threads=self.threads,
                                        out=job.out_dir, grace=self.grace, sbatch_lines="\n".join(lines),
                                        command=shlex.join(self.command(job)))

    def start(self, job: Job) -> None:
        out = Path(job.out_dir)
        out.mkdir(parents=True, exist_ok=True)
        self.provision(job)
        n = sum(1 for _ in out.glob("submission-*.sbatch")) + 1
        path = out / f"submission-{n}.sbatch"
        path.write_text(self.script(job))
        try:
            slurm_id = self._slurm("sbatch", "--parsable", str(path)).strip().split(";")[0]
        except SlurmError as err:  # a bad partition, a --time over the limit...: say so, do not retry
            self.store.update(job.id, state=S.FAILED, reason=f"sbatch refused the submission: {err}")
            return
        note = job.reason if job.reason and "time limit" in job.reason else None  # kept while it runs
        self.store.update(job.id, state=S.QUEUED, slurm_id=slurm_id, pid=None,
                          reason=f"Slurm job {slurm_id}" + (f"; {note}" if note else ""))

    def live(self) -> dict[str, str] | None:
        """squeue's state of each live submission of this user; None when squeue cannot answer
        (the controller is unreachable: nothing is concluded from that)."""
        try:
            out = self._slurm("squeue", "--me", "-h", "-o", "%i %T")
        except SlurmError as err:
            print(f"gateway: {err}", file=sys.stderr)
            return None
        states = {}
        for ln in out.splitlines():
            parts = ln.split()
            if len(parts) == 2 and parts[1] in LIVE:
                states[parts[0]] = parts[1]
        return states

    def started(self, job: Job) -> bool:
        """Slurm has started the submission of a job the store still has queued."""
        live = self.live() if job.slurm_id else None
        return bool(live) and live.get(job.slurm_id, "PENDING") != "PENDING"

    def final_slurm_state(self, job: Job) -> str:
        out = self._slurm("sacct", "-n", "-X", "-P", "-j", job.slurm_id, "-o", "State,ExitCode", check=False).strip()
        if out:
            return out.splitlines()[0].replace("|", " exit ")
        out = self._slurm("scontrol", "show", "job", job.slurm_id, check=False)
        for tok in out.split():
            if tok.startswith("JobState="):
                return tok.split("=", 1)[1]
        return "unknown (no longer known to Slurm)"

    def command_job(self, job: Job, command: str) -> None:
        if command == "stop":  # kept in the store (and when: updated_ns): a restarted gateway still knows
            self.store.update(job.id, reason=CANCEL_REQUESTED)
        if self.connect:  # the control message, as for local jobs
            try:
                self._control(job.id, command)
                return
            except Exception as err:
                print(f"gateway: control message to {job.id} failed ({err}); using scancel", file=sys.stderr)
        sig = "USR1" if command == "pause" else "INT"
        self._slurm("scancel", "--batch", f"--signal={sig}", job.slurm_id)

    def withdraw(self, job: Job) -> None:
        if job.slurm_id:  # pending (app.act asked `started` first): nothing ran, nothing to keep
            self._slurm("scancel", job.slurm_id)
            self.store.update(job.id, slurm_id=None)

    # ---- the loop -------------------------------------------------------------------------
    def _ended(self, job: Job) -> None:
        """The submission is gone from Slurm: the run's ``run.json`` says how it ended, if this
        submission wrote it (it is newer than the submission's script)."""
        out = Path(job.out_dir)
        run_json = out / "run.json"
        scripts = sorted(out.glob("submission-*.sbatch"), key=lambda p: p.stat().st_mtime_ns)
        if not run_json.exists() or (scripts and run_json.stat().st_mtime_ns < scripts[-1].stat().st_mtime_ns):
            if job.reason == CANCEL_REQUESTED:  # killed by the final scancel before it wrote run.json
                self.store.update(job.id, state=S.CANCELLED, pid=None, reason="cancelled (scancel)")
                return
            self.store.update(job.id, state=S.FAILED, pid=None,
                              reason=f"Slurm job {job.slurm_id} ended {self.final_slurm_state(job)} without the run "
                                     f"writing run.json (see job.log)")
            return
        cancel = job.reason == CANCEL_REQUESTED
        super()._ended(job)
        j = self.store.get(job.id, dismissed=True)
        if cancel and j.state is not S.COMPLETED:  # whatever the run wrote (a checkpoint on SIGTERM...)
            self.store.update(job.id, state=S.CANCELLED, reason=None, resume=False)
        elif j.state is S.PAUSED and job.state in (S.RUNNING, S.QUEUED):  # not asked for: the time-limit signal
            self.store.update(job.id, state=S.QUEUED, resume=True, slurm_id=None,
                              reason=f"checkpointed before the time limit of Slurm job {job.slurm_id}; resubmitted")
        elif j.state is S.PAUSED:
            self.store.update(job.id, slurm_id=None)  # resume is a new submission
        elif j.state is S.FAILED and j.reason and "died" in j.reason:
            self.store.update(job.id, reason=f"{j.reason}; Slurm job {job.slurm_id}: {self.final_slurm_state(job)}")

    def tick(self) -> None:
        live = self.live()  # one squeue per tick, outside the lock the API needs
        with self.lock:
            jobs, _ = self.store.list(limit=10_000, dismissed=True)
            for j in jobs:
                try:
                    self._tick_job(j, live)
                except Exception as err:  # one job's trouble never stops the others
                    print(f"gateway: {j.id}: {err}", file=sys.stderr)

    def _tick_job(self, j: Job, live: dict[str, str] | None) -> None:
        if j.state is S.QUEUED and not j.slurm_id:
            self.start(j)
        elif j.state in (S.QUEUED, S.RUNNING, S.PAUSING) and j.slurm_id and live is not None:
            st = live.get(j.slurm_id)
            if st is None:
                self._ended(j)
            elif st != "PENDING" and j.state is S.QUEUED:
                self.store.update(j.id, state=S.RUNNING, reason=(j.reason or "").partition("; ")[2] or None)
            elif j.reason == CANCEL_REQUESTED and time.time_ns() - j.updated_ns > self.kill_wait * 1e9:
                self._slurm("scancel", j.slurm_id, check=False)  # the run did not stop on SIGINT

    def run_forever(self, stop, every: float | None = None) -> None:  # self.poll: 2 s by default, gentle on slurmctld
        super().run_forever(stop, self.poll if every is None else every)

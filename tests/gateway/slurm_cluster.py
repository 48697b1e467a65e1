"""A real single-node Slurm (Debian's munged, slurmctld, slurmd) in a directory of its own,
for the Slurm launcher's test. Run it inside a network namespace of its own
(``unshare --net``) so the daemons, which listen on every address, are reachable on that
namespace's loopback only. Started and stopped by PID; nothing is written outside ``root``."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

from dashboards.service import _die_with_parent as die_with_parent

CONF = """\
ClusterName=slosh-test
SlurmctldHost=localhost(127.0.0.1)
SlurmctldPort={ctld_port}
SlurmdPort={d_port}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket={root}/munge/munge.socket
CredType=cred/munge
StateSaveLocation={root}/state
SlurmdSpoolDir={root}/spool
SlurmctldPidFile={root}/slurmctld.pid
SlurmdPidFile={root}/slurmd.pid
SlurmctldLogFile={root}/slurmctld.log
SlurmdLogFile={root}/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
ReturnToService=2
SchedulerType=sched/backfill
# a submission is scheduled at slurmctld's next 1 s pass, not up to 3 s later (the default)
SchedulerParameters=batch_sched_delay=0
SwitchType=switch/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MinJobAge=600
KillWait=30
InactiveLimit=0
NodeName=localhost NodeHostname=localhost NodeAddr=127.0.0.1 CPUs={cpus} Sockets=1 CoresPerSocket={cpus} ThreadsPerCore=1 RealMemory=2000 State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP OverSubscribe=NO
"""


class SlurmCluster:
    def __init__(self, root: Path, cpus: int = 2, ctld_port: int = 16817, d_port: int = 16818):
        self.root = root
        self.cpus = cpus
        self.ports = ctld_port, d_port
        self.procs: list[subprocess.Popen] = []
        self.env = {**os.environ, "SLURM_CONF": str(root / "slurm.conf")}

    def start(self, timeout: float = 60.0) -> None:
        r = self.root
        for d in ("munge", "state", "spool"):
            (r / d).mkdir(parents=True, exist_ok=True)
        os.chmod(r / "munge", 0o700)
        key = r / "munge" / "munge.key"
        if not key.exists():
            key.write_bytes(os.urandom(1024))
            os.chmod(key, 0o600)
        (r / "slurm.conf").write_text(CONF.format(root=r, cpus=self.cpus, ctld_port=self.ports[0], d_port=self.ports[1]))
        self._spawn(["munged", "--foreground", "--force", f"--socket={r}/munge/munge.socket", f"--key-file={key}",
                     f"--log-file={r}/munge/munged.log", f"--pid-file={r}/munge/munged.pid",
                     f"--seed-file={r}/munge/munged.seed"], "munged")
        self._wait(lambda: (r / "munge" / "munge.socket").exists(), 10, "munged's socket")
        self._spawn(["slurmctld", "-D", "-i", "-f", str(r / "slurm.conf")], "slurmctld")
        self._spawn(["slurmd", "-D", "-N", "localhost", "-f", str(r / "slurm.conf")], "slurmd")
        self._wait(lambda: self.node_state() in ("idle", "mixed", "allocated"), timeout, "the node to be idle")

    def restart_controller(self, down: float) -> None:
        """slurmctld stopped for ``down`` seconds and started again (its state is saved)."""
        ctld = next(p for p in self.procs if p.args[0].endswith("slurmctld"))
        ctld.terminate()
        ctld.wait(30)
        self.procs.remove(ctld)
        time.sleep(down)
        self._spawn(["slurmctld", "-D", "-f", str(self.root / "slurm.conf")], "slurmctld")  # -D without -i: recover
        self._wait(lambda: self.node_state() in ("idle", "mixed", "allocated"), 60, "the controller to be back")

    def _spawn(self, cmd: list[str], name: str) -> None:
        exe = shutil.which(cmd[0]) or f"/usr/sbin/{cmd[0]}"
        self.procs.append(subprocess.Popen([exe, *cmd[1:]], env=self.env, stdout=open(self.root / f"{name}.out", "w"),
                                           stderr=subprocess.STDOUT, start_new_session=True,
                                           preexec_fn=die_with_parent))  # no orphan daemons if the test is killed

    def _wait(self, cond, timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return
            for p in self.procs:
                if p.poll() is not None:
                    raise RuntimeError(f"{p.args[0]} exited ({p.returncode}) while waiting for {what}:\n{self.logs()}")
            time.sleep(0.3)
        raise RuntimeError(f"timed out waiting for {what}:\n{self.logs()}")

    def node_state(self) -> str:
        r = subprocess.run(["sinfo", "-h", "-N", "-o", "%T"], env=self.env, capture_output=True, text=True)
        return r.stdout.strip().rstrip("*")

    def logs(self) -> str:
        out = []
        for f in ("slurmctld.log", "slurmd.log", "munge/munged.log", "slurmctld.out", "slurmd.out", "munged.out"):
            p = self.root / f
            if p.exists():
                out.append(f"--- {f}\n" + "\n".join(p.read_text(errors="replace").splitlines()[-15:]))
        return "\n".join(out)

    def stop(self) -> None:
        """Cancel what is left, stop the daemons, then any slurmstepd of ours that outlived them."""
        if self.procs and all(p.poll() is None for p in self.procs):
            subprocess.run(["scancel", "--full", "--user=root"], env=self.env, capture_output=True)
            end = time.monotonic() + 45
            while time.monotonic() < end and subprocess.run(["squeue", "-h"], env=self.env, capture_output=True,
                                                            text=True).stdout.strip():
                time.sleep(0.5)
        for p in reversed(self.procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in reversed(self.procs):
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for pid in self._stepds():
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass

    def _stepds(self) -> list[int]:
        """slurmstepd processes writing to this cluster's slurmd log."""
        out = []
        for proc in Path("/proc").iterdir():
            try:
                if proc.name.isdigit() and (proc / "comm").read_text().strip() == "slurmstepd" and any(
                        os.readlink(fd).startswith(str(self.root)) for fd in (proc / "fd").iterdir()):
                    out.append(int(proc.name))
            except OSError:
                continue
        return out

"""A router and a recorder as subprocesses for the benchmarks (127.0.0.1, stopped by PID)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

SLOSH = str(Path(sys.executable).parent / "slosh")


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(log: Path, needle: str, p: subprocess.Popen, timeout: float = 60) -> None:
    end = time.monotonic() + timeout
    while needle not in log.read_text():
        if p.poll() is not None or time.monotonic() > end:
            raise RuntimeError(log.read_text())
        time.sleep(0.05)


@contextmanager
def router_and_recorder(tmp: Path, recorder: bool = True):
    """Yields (endpoint, recorder Popen or None); SLOSH_HOME is set to ``tmp/home``."""
    os.environ["SLOSH_HOME"] = str(tmp / "home")
    ep = f"tcp/127.0.0.1:{_port()}"
    procs = []
    try:
        log = tmp / "router.log"
        r = subprocess.Popen([SLOSH, "router", "--listen", ep], stdout=open(log, "w"), stderr=subprocess.STDOUT)
        procs.append(r)
        _wait(log, "listening", r)
        rec = None
        if recorder:
            log = tmp / "recorder.log"
            rec = subprocess.Popen([SLOSH, "service", "recorder", "--out", str(tmp / "rec"), "--connect", ep],
                                   stdout=open(log, "w"), stderr=subprocess.STDOUT)
            procs.append(rec)
            _wait(log, "slosh recorder:", rec)
        yield ep, rec
    finally:
        for p in reversed(procs):
            p.send_signal(signal.SIGINT)
            p.wait(30)


def peak_rss_mb(pid: int) -> float:
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmHWM"):
            return int(line.split()[1]) / 1024
    return float("nan")


def rss_mb(pid: int) -> float:
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmRSS"):
            return int(line.split()[1]) / 1024
    return float("nan")

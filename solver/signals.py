"""Signals that arrive while a run starts (imports, case building, MPI start-up: seconds) are
kept and applied once the run's ``Control`` is installed. Without this, a pause or cancel
sent right after a launcher started a job killed it (SIGUSR1's default action) or raised
KeyboardInterrupt inside an import, and the run ended without ``run.json``.

``hold()`` is called first thing by the ``slosh`` program; commands that are not runs get
the default handlers back through ``release()`` (what came meanwhile is re-raised). A run
relaunched under mpiexec passes what it held to its ranks (``SLOSH_HELD_SIGNALS``) and keeps
holding what comes until every rank has its handlers (``SLOSH_RANKS_READY``, written by
rank 0 after a barrier; at most ``READY_TIMEOUT``): mpiexec
forwards signals to ranks that may still be starting their interpreter.

On this host alone the ranks run under MPICH's gforker, which opens no network port (hydra's
PMI port listens on every address) but neither forwards SIGUSR1/SIGUSR2 nor reports a rank
killed by a signal (it exits 0). So each rank leaves its pid and, when its interpreter ends
normally, an exit mark in ``SLOSH_LOCAL_RANKS`` (``track_local_rank``): the relauncher
signals the ranks itself and calls a run whose rank left no exit mark failed."""

from __future__ import annotations

import atexit
import os
import signal
from pathlib import Path

KEPT = (signal.SIGUSR1, signal.SIGUSR2, signal.SIGTERM, signal.SIGINT)
ENV = "SLOSH_HELD_SIGNALS"  # what the relaunching process held, passed on to its ranks
READY_ENV = "SLOSH_RANKS_READY"  # a file rank 0 writes once every rank's handlers are in place
READY_TIMEOUT = 120.0  # [s] after which the relauncher forwards signals anyway
LOCAL_RANKS_ENV = "SLOSH_LOCAL_RANKS"  # a directory: pid-<rank> and exit-<rank> of ranks on this host
_pending: list[int] = []


def hold() -> None:
    for s in KEPT:
        signal.signal(s, lambda sig, _frame: _pending.append(sig))
    _pending.extend(int(x) for x in os.environ.pop(ENV, "").split(",") if x.isdigit())


def take() -> list[int]:
    """The signals held so far (and forget them): the caller now handles them."""
    out = _pending[:]
    _pending.clear()
    return out


def release() -> None:
    for s in KEPT:
        signal.signal(s, signal.default_int_handler if s == signal.SIGINT else signal.SIG_DFL)
    for s in take():
        os.kill(os.getpid(), s)


def ranks_listen(comm) -> None:
    """Every rank has its handlers (called after ``Control.install_signals``): rank 0 tells the
    relaunching process, through a file on its own node, once all have passed a barrier."""
    path = os.environ.get(READY_ENV)
    if not path:
        return
    if comm is not None:
        comm.Barrier()
    if comm is None or comm.rank == 0:
        try:
            open(path, "x").close()
        except OSError:  # rank 0 on another node than the relauncher: it forwards after READY_TIMEOUT
            pass


def ready(path: str) -> bool:
    return os.path.exists(path)


def track_local_rank() -> None:
    """Under a local process manager (``SLOSH_LOCAL_RANKS`` set): this rank's pid now, its exit
    mark when the interpreter ends normally (any exit code; not when a signal kills it)."""
    where, rank = os.environ.get(LOCAL_RANKS_ENV), os.environ.get("PMI_RANK")
    if not where or rank is None or not rank.isdigit():
        return
    (Path(where) / f"pid-{rank}").write_text(str(os.getpid()))
    atexit.register(lambda: (Path(where) / f"exit-{rank}").touch())


def local_rank_pids(where: str) -> list[int]:
    out = []
    for f in Path(where).glob("pid-*"):
        try:
            out.append(int(f.read_text()))
        except (OSError, ValueError):  # being written
            pass
    return out


def ranks_without_exit(where: str, ranks: int) -> list[int]:
    """The ranks that left no exit mark: killed by a signal (or never started)."""
    return [r for r in range(ranks) if not (Path(where) / f"exit-{r}").exists()]

"""Shared test helpers: run the solver in-process on small cases."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def slosh(*args: str, cwd: Path | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run the ``slosh`` console command of this environment."""
    exe = Path(sys.executable).parent / "slosh"
    return subprocess.run([str(exe), *args], cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "NUMBA_NUM_THREADS": os.environ.get("NUMBA_NUM_THREADS", "2")})


def mcap_cli() -> str | None:
    """The official MCAP CLI: the one ``make install`` builds into ``.tools/mcap`` (cargo), or
    one on PATH; None when neither is there."""
    import shutil

    built = ROOT / ".tools" / "mcap" / "bin" / "mcap"
    return str(built) if built.exists() else shutil.which("mcap")


MCAP_CLI_MISSING = ("the official MCAP CLI is not installed: `make install` builds it into .tools/mcap with cargo "
                    "from github.com/foxglove/mcap (or put `mcap` on PATH)")


#: ``slosh validate --quick`` of the 2D standing wave (H/dr 40) and the dam break (H/dr 40): about
#: 290 CPU-s, the suite's longest single job. When its tests are selected it starts as soon as the
#: tests are collected, on one thread, so that it runs beside the many tests that mostly wait on
#: sockets and subprocesses; ``tests/solver/test_validate_cli.py``'s ``quick`` fixture waits for it.
QUICK_KEY = pytest.StashKey[tuple]()
QUICK_TESTS = ("tests/solver/test_validate_cli.py::test_validate_writes_report_json_and_plots",
               "tests/solver/test_validate_cli.py::test_validate_quick_passes_at_the_defaults")


def pytest_collection_modifyitems(session, config, items):
    if not any(item.nodeid in QUICK_TESTS for item in items):
        return
    import tempfile

    out = Path(tempfile.mkdtemp(prefix="slosh-quick-validation-"))
    # stdout and stderr to files: a pipe nobody reads until the fixture runs could fill and stall it
    with open(out / "stdout.txt", "w") as so, open(out / "stderr.txt", "w") as se:
        proc = subprocess.Popen([sys.executable, "-m", "services.cli", "validate", "--quick", "--case",
                                 "standing-wave-2d", "--case", "buchner-p1", "--out", str(out / "report")], cwd=ROOT,
                                stdout=so, stderr=se, env={**os.environ, "NUMBA_NUM_THREADS": "1"})
    config.stash[QUICK_KEY] = (out, proc)


def pytest_unconfigure(config):
    started = config.stash.get(QUICK_KEY, None)
    if started is None:
        return
    out, proc = started
    if proc.poll() is None:  # the session was cut short: stop the validation
        proc.kill()
        proc.wait()
    import shutil

    shutil.rmtree(out, ignore_errors=True)


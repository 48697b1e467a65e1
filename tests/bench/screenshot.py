"""A screenshot of the native Rerun viewer connected to a running LNG quick case, under
Xvfb with Mesa's software renderer (deploy/system-packages.txt). Headless Chromium on the
web viewer stalled at "Loading Application Bundle" here (no usable WebGPU/WebGL2), so the
native viewer it is; it shows the same blueprint.

    python tests/bench/screenshot.py [--case lng-iw-quick] [--after 60] --out shot.png
"""

from __future__ import annotations

import argparse
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

from tests.bench._stack import SLOSH, _port, _wait, router_and_recorder


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", default="lng-iw-quick")
    ap.add_argument("--after", type=float, default=60.0, help="seconds of the run before the screenshot")
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    xvfb = shutil.which("xvfb-run")
    if xvfb is None:
        raise SystemExit("no xvfb-run: `make install` as root installs it (deploy/system-packages.txt)")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        with router_and_recorder(tmp, recorder=False) as (ep, _):
            grpc = _port()
            procs = []
            for name, cmd, ready in (
                    ("analytics", ["service", "analytics", "--out", str(tmp / "ana"), "--connect", ep], "listening on"),
                    ("viewer", ["service", "viewer", "--port", str(grpc), "--connect", ep], "slosh viewer: slosh"),
                    ("solver", ["run", a.case, "--out", str(tmp / "run"), "--quiet", "--stream", "--job", "shot",
                                "--connect", ep], None)):
                log = tmp / f"{name}.log"
                p = subprocess.Popen([SLOSH, *cmd], stdout=open(log, "w"), stderr=subprocess.STDOUT)
                procs.append(p)
                if ready:
                    _wait(log, ready, p)
            time.sleep(a.after)
            shot = subprocess.run([xvfb, "-a", "-s", "-screen 0 1800x1100x24", str(Path(SLOSH).parent / "rerun"),
                                   f"rerun+http://127.0.0.1:{grpc}/proxy", "--screenshot-to", str(a.out.resolve()),
                                   "--window-size", "1800x1100"], capture_output=True, text=True, timeout=300,
                                  env={"RERUN_ANALYTICS": "0", "PATH": "/usr/bin:/bin"})
            print(shot.stderr[-800:])
            for p in reversed(procs):
                p.send_signal(signal.SIGINT)
                p.wait(60)
    print(f"screenshot: {a.out}")


if __name__ == "__main__":
    main()

"""Screenshots of the native Rerun viewer under Xvfb with Mesa's software renderer
(deploy/system-packages.txt). Headless Chromium on the web viewer stalled at "Loading
Application Bundle" here (no usable WebGPU/WebGL2), so the native viewer it is; it shows
the same blueprint.

Live: the stack (router, recorder, analytics, viewer with an .rrd tee) and a case, the
viewer connected ``--after`` seconds into the run:

    python tests/bench/screenshot.py [--case lng-iw-quick] [--after 60] --out shot.png [--keep DIR]

``--keep DIR`` keeps the recording (``DIR/rec``), the viewer's ``DIR/rrd/<job>.rrd`` and the
logs. A file (an .rrd from ``slosh mcap to-rrd`` or the viewer's tee), as a user opens it:

    python tests/bench/screenshot.py --rrd FILE.rrd --out shot.png

The synthetic many-impact record of the tests (``tests/services/synthetic.py``: 575 impacts,
GPD fits on four probes), through the bridge as ``slosh mcap to-rrd`` would write it:

    python tests/bench/screenshot.py --many --out shot.png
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

SIZE = "1800x1100"


def shoot(target: str, out: Path) -> None:
    xvfb = shutil.which("xvfb-run")
    if xvfb is None:
        raise SystemExit("no xvfb-run: `make install` as root installs it (deploy/system-packages.txt)")
    shot = subprocess.run([xvfb, "-a", "-s", f"-screen 0 {SIZE}x24", str(Path(SLOSH).parent / "rerun"), target,
                           "--screenshot-to", str(out.resolve()), "--window-size", SIZE],
                          capture_output=True, text=True, timeout=300,
                          env={"RERUN_ANALYTICS": "0", "PATH": "/usr/bin:/bin"})
    print(shot.stderr[-800:])


def many_rrd(tmp: Path) -> Path:
    from services.wire.models import StatsMsg
    from tests.services import synthetic

    synthetic.many_impacts(tmp / "many")
    pot = subprocess.run([SLOSH, "pot", str(tmp / "many"), "--format", "json", "--out", str(tmp / "pot")],
                         capture_output=True, text=True, check=True)
    return synthetic.bridge_rrd(tmp / "many", StatsMsg.model_validate_json(pot.stdout), tmp / "many.rrd")[0]


def live(case: str, after: float, out: Path, tmp: Path, t_end: float | None) -> None:
    with router_and_recorder(tmp, recorder=True) as (ep, _):
        grpc = _port()
        procs = []
        run = ["run", case, "--out", str(tmp / "run"), "--quiet", "--stream", "--job", "shot", "--connect", ep]
        if t_end is not None:
            run += ["--set", f"time.t_end={t_end}"]
        for name, cmd, ready in (
                ("analytics", ["service", "analytics", "--out", str(tmp / "ana"), "--connect", ep], "listening on"),
                ("viewer", ["service", "viewer", "--port", str(grpc), "--connect", ep, "--rrd", str(tmp / "rrd")],
                 "slosh viewer: slosh"),
                ("solver", run, None)):
            log = tmp / f"{name}.log"
            p = subprocess.Popen([SLOSH, *cmd], stdout=open(log, "w"), stderr=subprocess.STDOUT)
            procs.append(p)
            if ready:
                _wait(log, ready, p)
        time.sleep(after)
        shoot(f"rerun+http://127.0.0.1:{grpc}/proxy", out)
        solver = procs[-1]
        solver.wait()  # the run to its end, so that the kept recording is whole
        time.sleep(5.0)
        for p in reversed(procs[:-1]):
            p.send_signal(signal.SIGINT)
            p.wait(60)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", default="lng-iw-quick")
    ap.add_argument("--t-end", type=float, default=None, help="the case's t_end [s, model] instead of its own")
    ap.add_argument("--after", type=float, default=60.0, help="seconds of the run before the screenshot")
    ap.add_argument("--rrd", type=Path, default=None, help="screenshot this .rrd file instead of a live run")
    ap.add_argument("--many", action="store_true", help="screenshot the synthetic many-impact record")
    ap.add_argument("--keep", type=Path, default=None, help="keep the recording, the .rrd and the logs here")
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    if a.rrd is not None:
        shoot(str(a.rrd.resolve()), a.out)
    elif a.many:
        with tempfile.TemporaryDirectory() as tmp:
            shoot(str(many_rrd(Path(tmp))), a.out)
    elif a.keep is not None:
        a.keep.mkdir(parents=True, exist_ok=True)
        live(a.case, a.after, a.out, a.keep.resolve(), a.t_end)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            live(a.case, a.after, a.out, Path(tmp), a.t_end)
    print(f"screenshot: {a.out}")


if __name__ == "__main__":
    main()

"""Viewer memory bound: stream at least ten times the Rerun server's memory limit of data
through the bridge (synthetic 200k-point snapshots + 40 probes at 1,000 steps/s + impacts
from the live analytics), then report the peak resident memory of the bridge and of the
Rerun server, how far behind live the bridge ran, and whether the static data (tank, impact
history) is still served after the oldest data was dropped.

    python tests/bench/viewer_memory.py [--limit-mib 100] [--times 10]
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import tempfile
import time
from collections import Counter
from pathlib import Path

import rerun.chunk as rrc

from services.publisher import StreamOptions, ZenohSink
from services.zsession import credentials
from tests.bench._stack import SLOSH, _port, _wait, peak_rss_mb, router_and_recorder
from tests.services import synthetic

POINTS = 200_000
BYTES_PER_POINT = 12 + 4  # position (3 x f32) + colour (RGBA8) as logged


def descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        kids = subprocess.run(["pgrep", "-P", str(todo.pop())], capture_output=True, text=True).stdout.split()
        out += [int(k) for k in kids]
        todo += [int(k) for k in kids]
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--limit-mib", type=int, default=100)
    ap.add_argument("--times", type=float, default=10.0)
    ap.add_argument("--snapshots-per-s", type=float, default=5.0)
    a = ap.parse_args()
    every = max(1, round(1000 / 256 / a.snapshots_per_s))  # probe batches of 256 steps between snapshots
    n_snap = int(a.times * a.limit_mib * 2**20 / (POINTS * BYTES_PER_POINT)) + 1
    seconds = n_snap * every * 256 / 1000
    n_steps = int(seconds * 1000)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        with router_and_recorder(tmp, recorder=False) as (ep, _):
            port = _port()
            procs = []
            for name, cmd in (("analytics", ["service", "analytics", "--out", str(tmp / "ana"), "--connect", ep]),
                              ("viewer", ["service", "viewer", "--job", "mem", "--connect", ep, "--port", str(port),
                                          "--memory-limit", f"{a.limit_mib}MiB", "--max-points", str(POINTS)])):
                log = tmp / f"{name}.log"
                p = subprocess.Popen([SLOSH, *cmd], stdout=open(log, "w"), stderr=subprocess.STDOUT)
                procs.append((p, log))
                _wait(log, "listening on" if name == "analytics" else "slosh viewer: slosh/mem", p)
            viewer, vlog = procs[1]
            server_pids = descendants(viewer.pid)  # the `rerun` entry point and the server binary it runs
            sink = ZenohSink(StreamOptions(job="mem", connect=[ep], creds=credentials("solver")))
            sink.connect()
            t0 = time.monotonic()
            snaps = synthetic.play([sink], n_steps, 1000.0, snapshot_every=every,
                                   points=POINTS, n_impacts=int(seconds * 5))
            wall = time.monotonic() - t0
            time.sleep(5.0)
            peaks = {"bridge_MB": peak_rss_mb(viewer.pid),
                     "rerun_server_MB": max(peak_rss_mb(p) for p in server_pids)}
            saved = tmp / "served.rrd"  # what a viewer connecting now still gets
            grab = subprocess.Popen([str(Path(SLOSH).parent / "rerun"), "--save", str(saved),
                                     f"rerun+http://127.0.0.1:{port}/proxy"], stdout=subprocess.DEVNULL,
                                    stderr=subprocess.PIPE, env={"RERUN_ANALYTICS": "0"})
            time.sleep(8.0)
            grab.send_signal(signal.SIGINT)
            try:
                grab.wait(10)
            except subprocess.TimeoutExpired:
                grab.kill()
            for p, _log in reversed(procs):
                p.send_signal(signal.SIGINT)
                p.wait(60)
            done = [l for l in vlog.read_text().splitlines() if l.startswith("viewer: done")]
        served = Counter()
        if saved.exists():
            for ch in rrc.RrdReader(str(saved)).stream():
                served[(ch.entity_path, ch.is_static)] += ch.num_rows
        logged_mb = snaps * POINTS * BYTES_PER_POINT / 2**20
        print(json.dumps({
            "memory_limit_MiB": a.limit_mib, "snapshots": snaps, "points_per_snapshot": POINTS,
            "particle_data_logged_MiB": round(logged_mb), "times_limit": round(logged_mb / a.limit_mib, 1),
            "wall_s": round(wall, 1), "peak_rss": peaks,
            "served_after": {"particle_snapshots": served[("/world/tank/particles", False)],
                             "impact_history_static": served[("/impacts/history", True)],
                             "tank_geometry_static": served[("/world/tank/geometry", True)]},
            "bridge": done[-1][:400] if done else None,
        }))


if __name__ == "__main__":
    main()

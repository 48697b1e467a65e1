"""Recorder throughput and memory: the real publisher (``ZenohSink``) fed synthetic data at
a multiple of the reference rate, through a real router, into the real recorder; then
``verify`` on what it wrote.

Reference rate (the telemetry issue): 40 probes every step at 1,000 steps per second of
wall time, plus one 400k-particle snapshot per second (about 8 MB/s on the wire).

    python tests/bench/recorder_throughput.py [--times 10] [--seconds 30]

Prints one JSON line: offered and written rates, losses, the recorder's peak RSS.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from services import verify
from services.publisher import StreamOptions, ZenohSink
from services.zsession import credentials
from solver.library import load_case
from solver.sink import ProbeBatch, RunMeta, Snapshot, Status
from tests.bench._stack import peak_rss_mb, router_and_recorder, rss_mb

REF_STEPS_PER_S, REF_PROBES, REF_POINTS = 1000, 40, 400_000


def synthetic_meta(n_points: int) -> RunMeta:
    c = load_case("lng-iw-quick")
    rng = np.random.default_rng(0)
    return RunMeta(c.resolved_dict(), c.case_hash(), 3, n_points, c.dt, [p.name for p in c.probes],
                   rng.random((REF_PROBES, 3)), np.tile([0.0, 1.0, 0.0], (REF_PROBES, 1)), 0,
                   {"p_reliable": 1.0, "p_hammer": 2.0, "p_cap": 3.0})


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--times", type=float, default=10.0, help="multiple of the reference rate")
    ap.add_argument("--seconds", type=float, default=30.0)
    a = ap.parse_args()
    rng = np.random.default_rng(1)
    n = REF_POINTS
    snap_arrays = (np.arange(n), rng.random((n, 3)), rng.random((n, 3)), rng.random(n) * 1e4, np.full(n, 1e-6))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        with router_and_recorder(tmp) as (ep, rec):
            sink = ZenohSink(StreamOptions(job="thru", connect=[ep], creds=credentials("solver")))
            sink.connect()
            sink.on_start(synthetic_meta(n))
            steps_per_s = REF_STEPS_PER_S * a.times
            batch = 256
            dt_batch = batch / steps_per_s
            dt_snap = 1.0 / a.times
            t0 = time.monotonic()
            step = snaps = batches = 0
            next_b, next_s, next_st = t0, t0, t0
            rss_samples = []
            while (now := time.monotonic()) - t0 < a.seconds:
                if now >= next_b:
                    st = np.arange(step, step + batch)
                    sink.on_probes(ProbeBatch(0, st, st * 1e-4, rng.random((batch, REF_PROBES)) * 1e4,
                                              rng.random((batch, 6))))
                    step += batch
                    batches += 1
                    next_b += dt_batch
                if now >= next_s:
                    sink.on_snapshot(Snapshot(0, step, step * 1e-4, *snap_arrays))
                    snaps += 1
                    next_s += dt_snap
                if now >= next_st:
                    sink.on_status(Status("running", step, step * 1e-4, 1e-4, 1e9, steps_per_s, 1.0, n, 1, 7.0,
                                          0.1, 0.01, 0.0))
                    rss_samples.append(rss_mb(rec.pid))
                    next_st += 1.0
                time.sleep(max(0.0, min(next_b, next_s, next_st) - time.monotonic()))
            wall = time.monotonic() - t0
            sink.on_status(Status("completed", step, step * 1e-4, 1e-4, 1e9, steps_per_s, 0.0, n, 1, 7.0, 0.1, 0.01, 0.0))
            sink.on_finish({"state": "completed", "steps": step, "simulated_time_s": 0, "wall_time_s": wall, "epoch": 0})
            job = tmp / "rec" / "thru"
            end = time.monotonic() + 120
            while time.monotonic() < end:
                idx = job / "index.json"
                if idx.exists() and json.loads(idx.read_text())["segments"][-1]["state"] == "closed":
                    break
                time.sleep(0.2)
            drain = time.monotonic() - t0 - wall
            peak = peak_rss_mb(rec.pid)
        rep = verify.verify([job])
        written = sum(p.stat().st_size for p in job.glob("*.mcap"))
        wire_mb = (batches * batch * REF_PROBES * 8 * 1.75 + snaps * n * 20) / 1e6  # probes (+times, motion) + points
        print(json.dumps({
            "times_reference": a.times, "seconds": round(wall, 2), "probe_batches": batches, "snapshots": snaps,
            "offered_MB_per_s": round(wire_mb / wall, 1), "reference_MB_per_s": round((1000 * 40 * 8 * 1.75 + n * 20) / 1e6, 1),
            "mcap_MB_written": round(written / 1e6, 1), "drain_after_end_s": round(drain, 1),
            "snapshots_superseded_at_publisher": sink.snapshots_dropped,
            "probe_batches_dropped_at_publisher": sink.probe_batches_dropped,
            "probe_steps_recorded": int(len(rep.rows.step)), "probe_steps_missing": int(len(rep.missing_steps)),
            "snapshots_recorded": sum(s.tracker.count for s in rep.streams.values() if s.topic.endswith("particles/0")),
            "verify_ok": rep.ok, "recorder_peak_rss_MB": round(peak, 1),
            "recorder_rss_MB_per_second": [round(x) for x in rss_samples[:: max(1, len(rss_samples) // 10)]],
        }))


if __name__ == "__main__":
    main()

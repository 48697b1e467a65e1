"""Streaming overhead on the solver: the 3D benchmark case (``slosh bench``'s, 100k
particles) stepped by the real run loop, with and without the Zenoh publisher (router and
recorder running), alternating to share the machine's drift. Probes every step, a snapshot
about once per wall second (the reference rate), status at 1 Hz.

    python tests/bench/stream_overhead.py [--particles 100000] [--steps 30] [--pairs 3]

Prints one JSON line: seconds per step of each run and the median ratio stream/plain.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path

import numba

from services.publisher import StreamOptions, ZenohSink
from services.zsession import credentials
from solver.bench import bench_case
from solver.case import build_case
from solver.run import run_case
from tests.bench._stack import router_and_recorder


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--particles", type=int, default=100_000)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--pairs", type=int, default=3)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        with router_and_recorder(tmp) as (ep, _rec):
            base = bench_case(3, a.particles)
            probe = build_case(base)
            per_step_guess = 7.5e-6 * a.particles / numba.get_num_threads()  # [s], slosh bench's figure
            base["time"]["t_end"] = a.steps * probe.dt
            base["output"] = {"snapshot_every": max(1, round(1.0 / per_step_guess)) * probe.dt, "status_every": 1.0}
            case = build_case(base)
            runs = {"plain": [], "stream": []}
            run_case(build_case({**base, "time": {"t_end": 2 * probe.dt}}), tmp / "warm", progress=False)
            for i in range(a.pairs):
                for mode in ("plain", "stream") if i % 2 == 0 else ("stream", "plain"):
                    sinks = []
                    if mode == "stream":
                        s = ZenohSink(StreamOptions(job=f"ovh{i}", connect=[ep], creds=credentials("solver")))
                        s.connect()
                        sinks = [s]
                    summ = run_case(case, tmp / f"{mode}{i}", progress=False, extra_sinks=sinks)
                    runs[mode].append(summ["wall_time_s"] / summ["steps"])
            ratio = statistics.median(s / p for s, p in zip(runs["stream"], runs["plain"]))
            print(json.dumps({"particles": summ["particles"], "steps": summ["steps"], "threads": numba.get_num_threads(),
                              "snapshot_every_steps": round(case.output.snapshot_every / case.dt),
                              "s_per_step": runs, "median_ratio_stream_over_plain": round(ratio, 4)}))


if __name__ == "__main__":
    main()

"""Parallel efficiency of numba's threads: 1 against T threads, step for step, in one process.

    NUMBA_NUM_THREADS=2 python -m tests.bench.threads [--case lng-iw-quick | --particles 100000]
        [--dims 3] [--h-over-dr 1.5] [--threads 2] [--rounds 7] [--steps 3]

The machine's speed drifts (up to 1.5x within minutes on the 2-core VM this was written on), so
two runs one after the other compare the drift as much as the threads. Here one simulation
advances in rounds of ``--steps`` steps on one thread then ``--steps`` on T
(``numba.set_num_threads``), so each pair of timings sees the same machine and the same flow.
Per round: core time per step on 1 thread (its wall time) and on T (wall time x T), and the
efficiency, their ratio. Prints one JSON line with the median efficiency over the rounds, the
per-phase core times (median over rounds, us per particle-step) for both, and the machine.
With ``--case`` a built-in case runs as ``slosh run`` steps it; without, ``slosh bench``'s box.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numba

from solver.bench import _cpu_model, bench_case
from solver.case import build_case
from solver.library import load_case
from solver.simulation import Simulation


def _block(sim: Simulation, steps: int, umax: float, threads: int) -> tuple[float, dict, float]:
    numba.set_num_threads(threads)
    sim.times.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.advance(umax)
        umax = sim.diagnostics().max_mach * sim.prm.c0
    wall = time.perf_counter() - t0
    scale = threads / steps / sim.n * 1e6
    return wall * scale, {k: v * scale for k, v in sim.times.seconds.items()}, umax


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", default=None, help="a built-in case (default: the bench box)")
    ap.add_argument("--dims", type=int, choices=(2, 3), default=3)
    ap.add_argument("--particles", type=int, default=100_000)
    ap.add_argument("--h-over-dr", type=float, default=1.5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--steps", type=int, default=3, help="steps per timed block")
    a = ap.parse_args()
    if a.threads > numba.config.NUMBA_NUM_THREADS:
        raise SystemExit(f"--threads {a.threads} > NUMBA_NUM_THREADS={numba.config.NUMBA_NUM_THREADS}")
    case = load_case(a.case) if a.case else build_case(bench_case(a.dims, a.particles, a.h_over_dr))
    sim = Simulation(case)
    umax = 0.0
    for t in (1, a.threads):  # compiles, and the first steps from rest outside the timing
        _, _, umax = _block(sim, 2, umax, t)
    one, many, ph1, phn = [], [], [], []
    for _ in range(a.rounds):
        c1, p1, umax = _block(sim, a.steps, umax, 1)
        cn, pn, umax = _block(sim, a.steps, umax, a.threads)
        one.append(c1)
        many.append(cn)
        ph1.append(p1)
        phn.append(pn)
    eff = [x / y for x, y in zip(one, many)]

    def phases(rows):
        return {k: round(statistics.median(r[k] for r in rows), 3) for k in rows[0] if max(r[k] for r in rows) > 0.005}

    print(json.dumps({
        "case": a.case or f"bench-{a.dims}d h/dr {a.h_over_dr}", "particles": sim.n, "threads": a.threads,
        "rounds": a.rounds, "steps_per_block": a.steps,
        "core_us_per_particle_step_1": [round(x, 3) for x in one],
        "core_us_per_particle_step_T": [round(x, 3) for x in many],
        "efficiency": [round(x, 3) for x in eff], "median_efficiency": round(statistics.median(eff), 3),
        "phases_1": phases(ph1), "phases_T": phases(phn),
        "machine": f"{_cpu_model()}, {numba.config.NUMBA_NUM_THREADS} hardware threads",
    }))


if __name__ == "__main__":
    main()

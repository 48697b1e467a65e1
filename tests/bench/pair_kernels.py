"""Cost of each fluid-fluid pair loop alone, per pair and call, on the bench box (``slosh bench``'s case).

    python -m tests.bench.pair_kernels [--dims 2] [--particles 20000] [--h-over-dr 2.0] [--rounds 5]

Steps the case 3 times (so the stage arrays hold a real state), then times ``gradients`` and
``fluid_forces`` of ``Simulation.pairs`` on that state, and ``fluid_forces`` of the same scheme at
first order and with the centred flux too (what the reconstruction and the solver cost), in
interleaved rounds of 10 calls, CPU time. Prints one JSON line: per variant the minimum and the
median over the rounds [ns per list entry within the step's pair lists and call; the padding's
self-pairs are not counted as entries, their cost is]. Run it pinned to one core with one thread
(``NUMBA_NUM_THREADS=1 taskset -c 0 ...``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from solver import physics
from solver.bench import bench_case
from solver.case import build_case
from solver.names import LIMITERS, RIEMANN_SOLVERS
from solver.simulation import Simulation


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dims", type=int, choices=(2, 3), default=2)
    ap.add_argument("--particles", type=int, default=20_000)
    ap.add_argument("--h-over-dr", type=float, default=None, help="default: 2.0 in 2D, 1.5 in 3D")
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args()
    hdr = a.h_over_dr or (2.0 if a.dims == 2 else 1.5)
    s = Simulation(build_case(bench_case(a.dims, a.particles, hdr)))
    for _ in range(3):
        s.advance(0.0)
    pos, vel, vol, prm = s.pos_s, s.vel_s, s.vol_s, s.prm
    entries = int(np.sum(s.ff_end - s.ff_in_start[:-1]))  # the padding's self-pairs included
    owner = np.repeat(np.arange(s.n), s.ff_end - s.ff_in_start[:-1])
    within = np.concatenate([s.ff_in[a:b] for a, b in zip(s.ff_in_start[:-1], s.ff_end)])
    pairs = int(np.sum(within != owner))  # real pairs: a list holds no self-pair but the padding

    fb = s.fbody if s.fbody.shape[0] == len(pos) else np.zeros((len(pos), 3))  # body forces (a balanced scheme)

    def forces(k):
        return lambda: k.fluid_forces(pos, vel, vol, s.rho, s.pres, s.gradp, s.gradu, s.mut, s.ff_in_start, s.ff_end,
                                      s.ff_in, prm, fb, s.dudt, s.dvdt)

    first = physics.pair_kernels(a.dims, prm.kernel, prm.riemann, LIMITERS["first-order"])
    centred = physics.pair_kernels(a.dims, prm.kernel, RIEMANN_SOLVERS["centered"], LIMITERS["first-order"])
    variants = {
        "gradients": lambda: s.pairs.gradients(pos, vel, vol, s.pres, s.ff_in_start, s.ff_end, s.ff_in, prm, s.gradp,
                                               s.gradu, s.mut),
        "fluid_forces": forces(s.pairs),
        "fluid_forces_first_order": forces(first),
        "fluid_forces_first_order_centred": forces(centred),
    }
    for f in variants.values():  # compile (or load) and warm
        f()
    times = {k: [] for k in variants}
    for _ in range(a.rounds):
        for k, f in variants.items():
            t0 = time.process_time()
            for _ in range(10):
                f()
            times[k].append((time.process_time() - t0) / 10 / pairs * 1e9)
    print(json.dumps({"dims": a.dims, "particles": s.n, "h_over_dr": hdr, "list_entries_per_particle": pairs / s.n,
                      "padding_per_particle": (entries - pairs) / s.n,
                      "ns_per_pair": {k: {"min": round(min(v), 2), "median": round(statistics.median(v), 2)}
                                      for k, v in times.items()}}))


if __name__ == "__main__":
    main()

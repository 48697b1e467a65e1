"""The storm for T s, then the motion off and the water settled: the still level and the floor
pressure against the still water of the t = 0 volume (``solver.validation.long.still_reference``), with the
volume by both measures (issue 34: is the water's volume kept, or only sum m/rho?).

    python -m tests.bench.settle_after --t 20 [--settle 10] [--tau 0.5] [--set KEY=VALUE ...] [--states FILE.npz]

One thread: ``NUMBA_NUM_THREADS=1``. Prints one JSON line; ``--states`` keeps the settled
positions and volumes for ``tests.bench.settled_field``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from solver.library import load_case
from solver.simulation import Simulation
from solver.validation.long import cloud_size, settled, still_case, still_errors, still_reference


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", default="lng-sw-2d")
    ap.add_argument("--t", type=float, required=True, help="storm length before settling [s, simulated]")
    ap.add_argument("--settle", type=float, default=10.0, help="settling time [s] (default 10)")
    ap.add_argument("--tau", type=float, default=0.5, help="velocity relaxation time while settling [s] (default 0.5)")
    ap.add_argument("--set", action="append", default=["resolution.H_over_dr=20"], help="case overrides")
    ap.add_argument("--states", help="save the settled pos, vol here (.npz)")
    a = ap.parse_args(argv)
    case = load_case(a.case, a.set)
    start = Simulation(still_case(case))
    ref = still_reference(start)
    t0 = time.process_time()
    sim = Simulation(case)
    sim.advance_to(a.t)
    p = sim.p
    s2, _ = settled(case, p.pos, p.vel, p.vol, p.mass, p.gid, sim.ref, sim.step, sim.t, a.settle, a.tau)
    e = still_errors(s2, ref)
    print(json.dumps({"case": a.case, "set": a.set, "t": a.t, "settle": a.settle,
                      **{k: e[k] for k in ("level_error_of_H", "floor_error_of_rho_g_H", "level_change_from_t0_of_H",
                                           "floor_change_from_t0_of_rho_g_H")},
                      "sum_V_drift": float(s2.p.vol.sum() / start.p.vol.sum() - 1.0),
                      "cloud_drift": cloud_size(s2.p.pos, case.dr, case.dims) / cloud_size(start.p.pos, case.dr, case.dims) - 1.0,
                      "kinetic_after_J": s2.diagnostics().kinetic, "cpu_s": time.process_time() - t0}))
    if a.states:
        np.savez(a.states, pos=s2.p.pos, vol=s2.p.vol)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""A long run's water settled from one of its snapshots: the motion off, the velocities relaxed,
then the still level and the floor pressure against the still water of the t = 0 volume
(``solver.validation.long.still_reference``), with the geometric volume (``long.cells_size``)
before and after (issue 34: how far has the field spread by time T?).

    python -m tests.bench.settle_from RUN_DIR --at T [--settle 10] [--tau 0.5] [--set KEY=VALUE ...] [--states F.npz]

RUN_DIR is a ``slosh run`` directory (its newest checkpoint's case and its ``snapshots/``); the
snapshot nearest T is settled with the run's own scheme (a case stored before a scheme field
existed takes the value that release ran, ``solver.run.checkpoint_case``; ``--set`` overrides
it, for a run whose scheme came from elsewhere); the masses are the case's initial ones, by
global id. One thread: ``NUMBA_NUM_THREADS=1``. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import h5py
import numpy as np

from solver import checkpoint
from solver.case import build_case
from solver.library import apply_overrides
from solver.run import checkpoint_case
from solver.simulation import Simulation
from solver.validation.long import cells_size, settled, still_case, still_errors, still_reference


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--at", type=float, required=True, help="settle the snapshot nearest this time [s, simulated]")
    ap.add_argument("--settle", type=float, default=10.0, help="settling time [s] (default 10)")
    ap.add_argument("--tau", type=float, default=0.5, help="velocity relaxation time while settling [s] (default 0.5)")
    ap.add_argument("--set", action="append", default=[], help="case overrides, e.g. resolution.collisions=0.4")
    ap.add_argument("--states", type=Path, help="save the settled pos, vol here (.npz, for tests.bench.settled_field)")
    a = ap.parse_args(argv)
    ck = checkpoint.newest_valid(a.run_dir / "checkpoints", log=lambda *_: None)
    case = build_case(apply_overrides(checkpoint_case(ck.case), a.set))
    files = sorted((a.run_dir / "snapshots").glob("snapshot_*.h5"))
    times = []
    for f in files:
        with h5py.File(f) as h:
            times.append(float(h.attrs["time"]))
    path = files[int(np.argmin(np.abs(np.array(times) - a.at)))]
    with h5py.File(path) as f:
        pos, vel, vol, gid = (f[k][()] for k in ("pos", "vel", "vol", "gid"))
        step, t = int(f.attrs["step"]), float(f.attrs["time"])
    start = Simulation(still_case(case))
    mass = np.empty(start.n)
    mass[start.p.gid[: start.n]] = start.p.mass[: start.n]
    ref = still_reference(start)
    ref0, _ = cells_size(start.p.pos[: start.n], start.p.vol[: start.n], case.dr, case.dims)
    before, _ = cells_size(pos, vol, case.dr, case.dims)
    sim, still = settled(case, pos, vel, vol, mass[gid], gid, pos, step, t, a.settle, a.tau)
    n = sim.n
    e = still_errors(sim, ref)
    after, _ = cells_size(sim.p.pos[:n], sim.p.vol[:n], case.dr, case.dims)
    if a.states:
        np.savez(a.states, pos=sim.p.pos[:n], vol=sim.p.vol[:n], gid=sim.p.gid[:n])
    paired, closest = sim.spacing()
    print(json.dumps({"run": str(a.run_dir), "snapshot": path.name, "t": t, "settle_s": a.settle, "tau_s": a.tau,
                      "scheme": {k: getattr(case.resolution, k)
                                 for k in ("shifting", "collisions", "collisions_part", "balance", "consistency")},
                      **{k: e[k] for k in ("level_error_of_H", "floor_error_of_rho_g_H", "level_change_from_t0_of_H",
                                           "floor_change_from_t0_of_rho_g_H")},
                      "cells_drift_before": before / ref0 - 1.0, "cells_drift_settled": after / ref0 - 1.0,
                      "sum_V_drift": float(sim.p.vol[:n].sum() / start.p.vol[: start.n].sum() - 1.0),
                      "paired_share": paired, "closest_dr": closest}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""One free-decay standing wave of `slosh validate` with the study knobs the suite fixes:
initial amplitude, scheme and fluid fields, a random jitter of the initial lattice.

    python -m tests.bench.standing_wave_study --dims 2 --H-over-dr 40 --periods 2.2 \
        [--amplitude 0.02] [--scheme wall=riemann-first-order] [--fluid c0=50] [--jitter 0.1]

Prints one JSON line: period error of the fit (and per period), amplitude after 10 periods
extrapolated from the fitted decay, CPU seconds. The README's Wave fidelity section quotes
its runs (the amplitude and jitter tables); use NUMBA_NUM_THREADS=1 and two runs at most on
two cores.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from solver.case import build_case
from solver.library import parse_override
from solver.simulation import Simulation
from solver.initial import initial_particles
from solver.validation import standing_wave as sw


def _fields(items: list[str]) -> dict:
    out = {}
    for item in items:
        path, value = parse_override(item)
        out[path[-1]] = value
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dims", type=int, default=2, choices=(2, 3))
    ap.add_argument("--H-over-dr", type=float, default=20.0)
    ap.add_argument("--periods", type=float, default=2.2)
    ap.add_argument("--amplitude", type=float, default=sw.AMPLITUDE_OVER_DEPTH, help="A/H (the suite: 0.02)")
    ap.add_argument("--scheme", action="append", default=[], metavar="FIELD=VALUE", help="a [resolution] field")
    ap.add_argument("--fluid", action="append", default=[], metavar="FIELD=VALUE", help="a [fluid] field")
    ap.add_argument("--jitter", type=float, default=0.0, help="uniform random shift of the lattice, fraction of dr")
    a = ap.parse_args()
    sw.AMPLITUDE_OVER_DEPTH = a.amplitude
    tank = sw.TANKS[a.dims]
    case = sw.make_case(a.dims, a.H_over_dr, a.periods, _fields(a.scheme))
    if a.fluid:
        data = case.resolved_dict()
        data["fluid"].update(_fields(a.fluid))
        case = build_case(data)
    particles = initial_particles(case, case.tank_geometry())
    if a.jitter:
        shift = np.random.default_rng(1).uniform(-a.jitter, a.jitter, particles.pos.shape) * case.dr
        if a.dims == 2:
            shift[:, 0] = 0.0
        lo = 0.5 * case.dr
        hi = np.array([tank["length"], tank["breadth"], np.inf]) - lo
        particles.pos = np.clip(particles.pos + shift, lo, hi)
        if a.dims == 2:
            particles.pos[:, 0] = 0.0
    sim = Simulation(case, particles)
    ts, amps = [], []

    def record(s: Simulation) -> None:
        ts.append(s.t)
        amps.append(sw._amplitude(s.p.pos, s.p.mass, tank["breadth"], tank["H"]))

    record(sim)
    t0 = time.process_time()
    sim.advance_to(case.time.t_end, record)
    T0 = sw.theory_period(a.dims)
    fit = sw.fit_decay(np.array(ts), np.array(amps), T0)
    print(json.dumps({
        "dims": a.dims, "H_over_dr": a.H_over_dr, "amplitude_over_depth": a.amplitude, "jitter": a.jitter,
        "scheme": _fields(a.scheme), "fluid": _fields(a.fluid), "periods": a.periods,
        "period_error": round(float(fit.period / T0 - 1.0), 5),
        "per_period_error": [round(float(p / T0 - 1.0), 4) for p in fit.periods],
        "amplitude_after_10_periods": round(math.exp(-fit.gamma * 10 * fit.period), 4),
        "cpu_s": round(time.process_time() - t0, 1),
    }))


if __name__ == "__main__":
    main()

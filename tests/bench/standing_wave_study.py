"""One free-decay standing wave of `slosh validate` with the study knobs the suite fixes:
initial amplitude, scheme and fluid fields, a random jitter of the initial lattice.

    python -m tests.bench.standing_wave_study --dims 2 --H-over-dr 40 --periods 2.2 \
        [--amplitude 0.02] [--scheme wall=riemann-first-order] [--fluid c0=50] [--jitter 0.1]
        [--relax 1.0 [--damping 0.05]]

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
from solver.initial import Particles, hydrostatic_mass, initial_particles, stretch_to_mode1
from solver.validation import standing_wave as sw


def _fields(items: list[str]) -> dict:
    out = {}
    for item in items:
        path, value = parse_override(item)
        out[path[-1]] = value
    return out


def _jittered(p: Particles, case, tank: dict, jitter: float) -> Particles:
    if jitter:
        shift = np.random.default_rng(1).uniform(-jitter, jitter, p.pos.shape) * case.dr
        lo = 0.5 * case.dr
        hi = np.array([tank["length"], tank["breadth"], np.inf]) - lo
        p.pos = np.clip(p.pos + shift, lo, hi)
        if case.dims == 2:
            p.pos[:, 0] = 0.0
    return p


def _stretched(p: Particles, case, tank: dict) -> Particles:
    """The mode-1 surface on any particle set, as solver.initial does on the lattice, at rest."""
    pos, vol = p.pos.copy(), p.vol.copy()
    surface = stretch_to_mode1(case, case.tank_geometry(), pos, vol)
    return Particles(pos=pos, vel=np.zeros_like(p.vel), vol=vol, mass=hydrostatic_mass(case, pos, vol, surface),
                     gid=p.gid.copy())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dims", type=int, default=2, choices=(2, 3))
    ap.add_argument("--H-over-dr", type=float, default=20.0)
    ap.add_argument("--periods", type=float, default=2.2)
    ap.add_argument("--amplitude", type=float, default=sw.AMPLITUDE_OVER_DEPTH, help="A/H (the suite: 0.02)")
    ap.add_argument("--scheme", action="append", default=[], metavar="FIELD=VALUE", help="a [resolution] field")
    ap.add_argument("--fluid", action="append", default=[], metavar="FIELD=VALUE", help="a [fluid] field")
    ap.add_argument("--jitter", type=float, default=0.0, help="uniform random shift of the lattice, fraction of dr")
    ap.add_argument("--relax", type=float, default=0.0,
                    help="seconds of still-tank relaxation of the (jittered) lattice before the surface is displaced")
    ap.add_argument("--damping", type=float, default=0.05, help="velocity fraction removed per step while relaxing")
    a = ap.parse_args()
    sw.AMPLITUDE_OVER_DEPTH = a.amplitude
    tank = sw.TANKS[a.dims]
    case = sw.make_case(a.dims, a.H_over_dr, a.periods, _fields(a.scheme))
    if a.fluid:
        data = case.resolved_dict()
        data["fluid"].update(_fields(a.fluid))
        case = build_case(data)
    if a.relax:
        # the jittered lattice of the still tank relaxed with damped velocities, then stretched
        still = build_case({**case.resolved_dict(), "water": {**case.resolved_dict()["water"], "mode1_amplitude": 0.0},
                            "time": {"t_end": a.relax}})
        pre = Simulation(still, _jittered(initial_particles(still, still.tank_geometry()), still, tank, a.jitter))
        pre.advance_to(a.relax, lambda s: s.p.vel.__imul__(1.0 - a.damping))
        particles = _stretched(pre.p, case, tank)
    else:
        particles = _jittered(initial_particles(case, case.tank_geometry()), case, tank, a.jitter)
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
        "dims": a.dims, "H_over_dr": a.H_over_dr, "amplitude_over_depth": a.amplitude, "jitter": a.jitter, "relax_s": a.relax,
        "scheme": _fields(a.scheme), "fluid": _fields(a.fluid), "periods": a.periods,
        "period_error": round(float(fit.period / T0 - 1.0), 5),
        "per_period_error": [round(float(p / T0 - 1.0), 4) for p in fit.periods],
        "amplitude_after_10_periods": round(math.exp(-fit.gamma * 10 * fit.period), 4),
        "cpu_s": round(time.process_time() - t0, 1),
    }))


if __name__ == "__main__":
    main()

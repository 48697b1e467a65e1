"""Dam-break impact on the downstream wall: Buchner (2002) sensor P1.

A column 1.2 m wide and H = 0.6 m high collapses in a tank 3.22 m long (2.0 m high will do).
P* = p / (rho g H) against t* = t sqrt(g / H), at two points of the downstream wall:

- ``P1`` at z = 0.2 H = 0.12 m, compared with the experiment and with the delta-SPH of
  Marrone et al. (2011) at the same H/dx. Buchner's sensor sits at 0.16 m, but 2D
  simulations are compared with its record at a lower point (Greco, as cited by Adami, Hu
  & Adams 2012, JCP 231:7057); PySPH's Buchner example and SPHinXsys's dam break read at
  0.2 H. At 0.16 m two independent converged simulations read what slosh reads, half of
  the experiment over t* 2.6-3.4: De Courcy et al. (2024) at H/dx 400 and TrixiParticles'
  WCSPH at H/dx 40-320, so the record is not comparable at 0.16 m in 2D.
- De Courcy et al. (2024)'s four sensors at 6, 30, 60 and 160 mm (8.4 mm faces, the last at
  P1's own height), against their converged delta-SPH at H/dx 400: the criteria of issue 34's
  decision 2 (``solver.validation.buchner_case``), the relative RMS of P* on a uniform t* grid
  over ``DC_HISTORY`` (the reference 0 before its first row) and the impact peak, P* averaged
  over a moving window of ``PEAK_WINDOW`` in t*.
- P1 against Marrone et al. (2011) over the band of heights ``BAND`` (0.10-0.16 m, 9 mm faces):
  reported, no criterion (nobody can confirm the height at which their P1 was read).

These references are single-resolution third-party digitisations.

Probes read the wall's load (``output.probe_reading = "wall-load"``), what a transducer in
the wall measures.

The reference data is not part of this repository: it is read from a directory
(``reference_dir``: ``slosh validate --reference DIR``, else ``$SLOSH_REFERENCE``, else the
``shared/reference`` beside the checkout), each file's first line naming its source; a missing
file is an error that names it and where it comes from (``REFERENCE_FILES``). Also the Martin &
Moyce (1952) surge front, Z = x/a against T = t sqrt(2 g / a), on the built-in ``dam-break-2d``
case.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from solver.case import Case, build_case
from solver.library import load_case
from solver.simulation import Simulation
from solver.validation.stepping import run_measured

#: where the reference files are unless --reference or $SLOSH_REFERENCE say otherwise: the
#: shared/reference directory beside the checkout (the project's shared data, not its code)
DEFAULT_REFERENCE = Path(__file__).resolve().parents[3] / "shared" / "reference"
REFERENCE_ENV = "SLOSH_REFERENCE"
#: the reference files the suite reads, with where each comes from
REFERENCE_FILES = {
    "buchner2002-p1.csv": "Buchner (2002) P1, 9 mm sensor at 0.16 m, as digitised by TrixiParticles.jl "
                          "(validation/dam_break_2d/exp_pressure_sensor_P1.csv)",
    "marrone2011-p1-full.csv": "Marrone et al. (2011) delta-SPH P1 at H/dx 40, 80, 320 with Buchner's record, "
                               "digitised by TrixiParticles.jl (validation/dam_break_2d/sim_pressure_sensor_P1.csv)",
    **{f"decourcy2024-{k.lower()}.csv": f"De Courcy et al. (2024) delta-SPH, sensor {k}, digitised by TrixiParticles.jl "
       f"(validation/dam_break_2d/decourcy_pressure_sensor_{k}.csv)" for k in ("P1", "P2", "P3", "P4")},
    "martin-moyce-1952-front.csv": "Martin & Moyce (1952) Phil. Trans. R. Soc. A 244:312-324, Table 2 (T, Z)",
}
H = 0.6
P1 = (3.22, 0.2 * H)  # where 2D simulations read Buchner's P1 (see the module docstring)
SENSOR = 0.009  # sensor diameter [m]
#: De Courcy et al. (2024)'s sensors on the downstream wall: name -> centre height [m] (P4 at
#: Buchner's P1 height), with their 8.4 mm face
DE_COURCY = {"P1": 0.006, "P2": 0.030, "P3": 0.060, "P4": 0.160}
DE_COURCY_SENSOR = 0.0084
#: t* windows of the issue's criteria: HISTORY for P1 against delta-SPH (Marrone), DC_HISTORY for
#: De Courcy's sensors (the impact included), FIRST_PEAK where the impact peak is looked for
HISTORY = (2.6, 5.5)
DC_HISTORY = (2.3, 5.5)
FIRST_PEAK = (2.3, 3.2)
#: the uniform t* grid of the RMS and the moving window of the impact peak
GRID_STEP = 0.001
PEAK_WINDOW = 0.02
#: P1's band of heights [m] (9 mm faces) read against Marrone's curve; P1 itself is the second
BAND = (0.10, 0.2 * H, 0.14, 0.16)
#: eq. (3) of the paper: c0 >= 10 U_max, the surge front's U_max about 2 sqrt(g H) = 4.9 m/s
C0 = 50.0
PLATEAU = (3.0, 5.5)
#: P* above which the sensor counts as hit (the arrival time)
ARRIVAL_LEVEL = 0.1


def buchner_case(H_over_dr: float, t_star_end: float = 6.0, scheme: dict | None = None) -> Case:
    return build_case({
        "name": "buchner-p1", "dims": 2,
        "description": f"dam break, Buchner (2002) P1, H/dr {H_over_dr:g}",
        "fluid": {"c0": C0},
        "tank": {"breadth": 3.22, "height": 2.0},
        "water": {"kind": "column", "y": [0.0, 1.2], "z": [0.0, H]},
        "resolution": {"H_over_dr": H_over_dr, **(scheme or {})},
        "time": {"t_end": t_star_end / math.sqrt(9.81 / H)},
        # the experiment's 9 mm sensor (Buchner 2002), averaged over
        "probes": [{"name": "P1", "position": list(P1), "normal": [-1.0, 0.0], "size": SENSOR}]
        + [{"name": f"DC-{k}", "position": [3.22, z], "normal": [-1.0, 0.0], "size": DE_COURCY_SENSOR}
           for k, z in DE_COURCY.items()]
        + [{"name": f"band-{z:g}", "position": [3.22, z], "normal": [-1.0, 0.0], "size": SENSOR}
           for z in BAND if z != P1[1]],
    })


@dataclass
class Impact:
    t_star: np.ndarray
    p_star: np.ndarray  # at P1 (0.2 H)
    p_dc: np.ndarray  # (n, 4) at De Courcy's sensors P1-P4 (6, 30, 60, 160 mm)
    p_band: np.ndarray  # (n, len(BAND)) at the heights of BAND (P1's the second)
    dry_while_wet: int  # samples that read 0 while a particle within h of the sensor presses on the wall
    cpu_s: float
    particles: int
    pair_evals: float


def run_impact(case: Case) -> Impact:
    sim = Simulation(case)
    g = case.fluid.g
    scale = case.fluid.rho0 * g * H
    probe = np.array([0.0, *P1])
    ts, ps, dry = [], [], []

    def record(s: Simulation) -> None:
        p = s.probe_pressures()
        ts.append(s.t * math.sqrt(g / H))
        ps.append(p / scale)
        dry.append(p[0] == 0.0 and _pressed_within_h(s, probe))

    cpu, pairs = run_measured(sim, record)
    ps = np.array(ps)
    nd = len(DE_COURCY)
    band = np.column_stack([ps[:, 0], ps[:, 1 + nd:]])[:, [1, 0, 2, 3]]  # probes P1, 0.10, 0.14, 0.16 in BAND order
    return Impact(np.array(ts), ps[:, 0], ps[:, 1:1 + nd], band, int(sum(dry)), cpu, sim.n, pairs)


def _pressed_within_h(sim: Simulation, probe: np.ndarray) -> bool:
    """Is a fluid particle within h of the sensor with a positive pressure extrapolated to it?"""
    d = probe - sim.p.pos
    near = np.sum(d * d, axis=1) < sim.case.h**2
    if not near.any():
        return False
    pres = sim.pressures()[near]
    rho = sim.p.mass[near] / sim.p.vol[near]
    return bool(np.any(pres + rho * sim.frame(sim.t)[2] * d[near, 2] > 0.0))


class ReferenceMissing(ValueError):
    """A reference file is not where the suite reads it; the message names it and its source."""


def reference_dir() -> Path:
    """``$SLOSH_REFERENCE`` when set (``slosh validate --reference`` sets it), else the default."""
    return Path(os.environ.get(REFERENCE_ENV) or DEFAULT_REFERENCE)


def load_reference(name: str) -> np.ndarray:
    """Rows of a reference CSV (its comment line and header skipped) in t order, rows that share
    a t averaged (the De Courcy digitisations interleave two traces in places)."""
    path = reference_dir() / name
    if not path.is_file():
        raise ReferenceMissing(f"reference file {path} is missing: {REFERENCE_FILES[name]}; give its directory with "
                               f"--reference DIR or ${REFERENCE_ENV} (the project keeps it in shared/reference)")
    rows = np.loadtxt(path, delimiter=",", skiprows=2, ndmin=2)
    t, inverse = np.unique(rows[:, 0], return_inverse=True)
    if len(t) == len(rows):
        return rows[np.argsort(rows[:, 0], kind="stable")]
    out = np.zeros((len(t), rows.shape[1]))
    np.add.at(out, inverse, rows)
    return out / np.bincount(inverse)[:, None]


def reference() -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """(experiment rows t*, P*), (delta-SPH rows t*, exp, H/dx 40, 80, 320) and De Courcy et
    al. (2024) per sensor of ``DE_COURCY`` (rows t*, P*)."""
    exp = load_reference("buchner2002-p1.csv")
    full = load_reference("marrone2011-p1-full.csv")  # columns time, exp, h40, h320, h80
    dsph = full[:, [0, 1, 2, 4, 3]]
    dc = {k: load_reference(f"decourcy2024-{k.lower()}.csv") for k in DE_COURCY}
    return exp, dsph, dc


def arrival(t: np.ndarray, p: np.ndarray) -> float:
    hit = np.nonzero(p > ARRIVAL_LEVEL)[0]
    return float(t[hit[0]]) if len(hit) else math.nan


def window_max(t, p, w) -> float:
    s = (t >= w[0]) & (t <= w[1])
    return float(p[s].max())


def window_mean(t, p, w) -> float:
    """Time average over the window (trapezoid on the samples' own times)."""
    s = (t >= w[0]) & (t <= w[1])
    return float(np.trapezoid(p[s], t[s]) / (t[s][-1] - t[s][0]))


def rms_relative(t, p, tr, pr, w) -> float:
    """RMS of (simulation - reference) over the reference's samples in the window, over the
    RMS of the reference there."""
    s = (tr >= w[0]) & (tr <= w[1])
    d = np.interp(tr[s], t, p) - pr[s]
    return float(np.sqrt(np.mean(d**2)) / np.sqrt(np.mean(pr[s] ** 2)))


def rms_uniform(t, p, tr, pr, w, step: float = GRID_STEP) -> float:
    """Relative RMS of (simulation - reference) on a uniform t grid over the window, the
    reference 0 before its first row (it starts at the impact), over the reference's RMS there."""
    grid = np.arange(w[0], w[1] + 0.5 * step, step)
    ref = np.interp(grid, tr, pr, left=0.0)
    d = np.interp(grid, t, p) - ref
    return float(np.sqrt(np.mean(d**2)) / np.sqrt(np.mean(ref**2)))


def impact_peak(t, p, w=FIRST_PEAK, window: float = PEAK_WINDOW, step: float = GRID_STEP / 4) -> float:
    """The impact peak: the largest P* in the window once averaged over a moving window of
    ``window`` in t* (on a uniform grid of ``step``; a reference is 0 before its first row)."""
    grid = np.arange(w[0] - window, w[1] + window + 0.5 * step, step)
    q = np.interp(grid, t, p, left=0.0)
    k = max(1, int(round(window / step)))
    mean = np.convolve(q, np.ones(k) / k, mode="same")
    inside = (grid >= w[0]) & (grid <= w[1])
    return float(mean[inside].max())


def martin_moyce_front(a_over_dr: float = 20.0, scheme: dict | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Front Z(T) of ``dam-break-2d`` at a/dr (the farthest particle within 2 dr of the
    floor) and its RMS relative error against Martin & Moyce Table 2 up to T = 2.5."""
    ref = load_reference("martin-moyce-1952-front.csv")
    ref = ref[ref[:, 0] <= 2.5]
    sets = [f"resolution.{k}={json.dumps(v)}" for k, v in (scheme or {}).items()]
    case = load_case("dam-break-2d", [f"resolution.H_over_dr={2 * a_over_dr:g}", "time.t_end=0.57", *sets])
    a, g, dr = 1.0, case.fluid.g, case.dr
    T, Z = [], []

    def front(s: Simulation) -> None:
        low = s.p.pos[:, 2] < 2 * dr
        T.append(s.t * math.sqrt(2 * g / a))
        Z.append(s.p.pos[low, 1].max() / a)

    Simulation(case).advance_to(case.time.t_end, front)
    z = np.interp(ref[:, 0], T, Z)
    return np.array(T), np.array(Z), float(np.sqrt(np.mean(((z - ref[:, 1]) / ref[:, 1]) ** 2)))

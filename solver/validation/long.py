"""Long-run fidelity (issue 34): what a storm of millions of steps does to the particle field.

``slosh validate --long`` runs each long case with ``slosh run``'s own machinery (checkpoints,
resume, snapshots every ``SNAPSHOT_EVERY`` s) and reads its snapshots into one row per
snapshot: the particle spacing (share of particles within 0.3 dr of another, the closest
pair), the volume by two measures (sum V = sum m/rho, and the area or volume the particles
take, read off their Voronoi cells; the Delaunay cloud beside it), the kinetic energy. The
series goes to ``DIR/<case>/series.csv`` and ``series.png`` as the run goes (every ``--long``
call re-reads the snapshots written so far), so an interrupted study resumes from the run's
latest checkpoint and its series stays whole.

Criteria (the issue's acceptance): fewer than ``MAX_PAIRED`` of the particles paired at every
snapshot and no upward trend of the paired share over the last half; the volume within
``MAX_VOLUME_DRIFT`` by both measures over the whole run, read on their running means over
``DRIFT_WINDOW`` snapshots (sum m/rho breathes with the dynamic pressure by O(Ma^2); the
geometric volume is the particles' Voronoi cells inside the water, ``cells_size``); after the
run, settled with the motion off, the still level and the floor pressure within
``MAX_STILL_ERROR`` of H and rho g H of their t = 0 readings (``settle``).
"""

from __future__ import annotations

import csv
import json
import textwrap
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
from scipy.spatial import ConvexHull, Delaunay, Voronoi, cKDTree

from solver.case import build_case
from solver.simulation import SPACING_CLOSE

#: snapshot interval of the long cases [s of simulated time]
SNAPSHOT_EVERY = 1.0
MAX_PAIRED = 0.01
MAX_VOLUME_DRIFT = 0.001
#: the volume drifts are read on their running mean over this many snapshots (20 s)
DRIFT_WINDOW = 20


@dataclass(frozen=True)
class LongCase:
    name: str
    case: str  # built-in case
    overrides: tuple[str, ...]
    description: str


#: the issue's runs: the built-in 2D SW storm at H/dr 20 for 1,000,000 steps (440 s simulated;
#: its real sea state from t = 0), and the cheapest full 3D LNG case at H/dr 16 for 100,000 steps
LONG_CASES = {
    "storm-2d": LongCase("storm-2d", "lng-sw-2d", ("resolution.H_over_dr=20", "time.t_end=440.0"),
                         "lng-sw-2d at H/dr 20, its sea state from t = 0, 1,000,000 steps (440 s)"),
    "lng-dw-3d": LongCase("lng-dw-3d", "lng-dw", ("resolution.H_over_dr=16", "time.t_end=106.2"),
                          "lng-dw at H/dr 16 (3,512 particles), its sea state from t = 0, 100,000 steps (106 s)"),
}

FIELDS = ("t", "step", "paired_share", "closest_dr", "sum_V", "volume_drift", "cloud", "cloud_drift", "cells",
          "cells_drift", "kinetic_J")


def cloud_size(pos: np.ndarray, dr: float, dims: int) -> float:
    """The area (2D) or volume (3D) the particle cloud covers: the Delaunay triangles
    (tetrahedra) of the particle centres whose edges are all shorter than 1.5 dr, plus a rim
    dr/2 wide outside their boundary (the centres of the surface and wall layers lie dr/2
    inside the water), plus dr^d for each particle in no such cell (a drop). On a lattice it
    reads the water's own area to within the corners of its rim; spray and stretched jets
    move it by up to a few per cent while they last, so its drift is read over the calm
    phases (``drift``)."""
    pts = np.ascontiguousarray(pos[:, 1:] if dims == 2 else pos)
    simp = Delaunay(pts).simplices
    corners = pts[simp]
    k = dims + 1
    longest = np.zeros(len(simp))
    for a in range(k):
        for b in range(a + 1, k):
            longest = np.maximum(longest, np.linalg.norm(corners[:, a] - corners[:, b], axis=1))
    keep = longest < 1.5 * dr
    edges = corners[keep][:, 1:] - corners[keep][:, :1]
    size = float(np.abs(np.linalg.det(edges)).sum()) / (2.0 if dims == 2 else 6.0)
    faces = np.sort(np.concatenate([np.delete(simp[keep], a, axis=1) for a in range(k)]), axis=1)
    uniq, count = np.unique(faces, axis=0, return_counts=True)
    outer = pts[uniq[count == 1]]
    if dims == 2:
        rim = float(np.linalg.norm(outer[:, 1] - outer[:, 0], axis=1).sum())
    else:
        rim = float(0.5 * np.linalg.norm(np.cross(outer[:, 1] - outer[:, 0], outer[:, 2] - outer[:, 0]), axis=1).sum())
    alone = len(pts) - len(np.unique(simp[keep]))
    return size + 0.5 * dr * rim + alone * dr**dims


#: a particle's Voronoi cell is read as its geometric volume when it is bounded and all its
#: vertices lie within this many dr of the particle (the cells of the surface and wall layers
#: are open or reach far out; their particles count with their own volume) [dr]
CELL_REACH = 1.5


def cell_volumes(pos: np.ndarray, dr: float, dims: int) -> np.ndarray:
    """Per particle, the area (2D) or volume (3D) of its Voronoi cell where the cell is closed and
    within ``CELL_REACH`` dr of the particle (inside the water, where the cells tile the space the
    particles take), NaN elsewhere (at the surface and the walls)."""
    pts = np.ascontiguousarray(pos[:, 1:] if dims == 2 else pos)
    vor = Voronoi(pts)
    reach2 = (CELL_REACH * dr) ** 2
    out = np.full(len(pts), np.nan)
    for i, r in enumerate(vor.point_region):
        region = vor.regions[r]
        if not region or -1 in region:
            continue
        v = vor.vertices[region]
        if float(((v - pts[i]) ** 2).sum(axis=1).max()) <= reach2:
            out[i] = ConvexHull(v).volume  # a Voronoi cell is convex; in 2D ConvexHull.volume is the area
    return out


def cells_size(pos: np.ndarray, vol: np.ndarray, dr: float, dims: int) -> tuple[float, float]:
    """(the water's volume read off the particles' positions, the share of the particles read
    geometrically): the sum over the particles of their Voronoi cell (``cell_volumes``) where it
    is closed and near, else of the particle's own volume ``vol`` (at the surface and the walls).
    On the t = 0 lattice it equals ``sum vol``; a field whose particles stand wider apart than
    their volumes say reads larger (issue 34: the spreading), one that pairs reads smaller. Unlike
    ``cloud_size`` it has no edge cut that a spreading field falls through, and no rim that grows
    with the free surface's length."""
    cells = cell_volumes(pos, dr, dims)
    inside = np.isfinite(cells)
    return float(np.where(inside, cells, vol).sum()), float(inside.mean())


def state_row(t: float, step: int, pos, vel, p, vol, dr: float, dims: int, rho0: float, c0: float) -> dict:
    """The series' row of one state (a snapshot's arrays; mass = (rho0 + p / c0^2) V)."""
    pts = pos[:, 1:] if dims == 2 else pos
    d, _ = cKDTree(pts).query(pts, k=2)
    nearest = d[:, 1]
    mass = (rho0 + p / c0**2) * vol
    return {"t": t, "step": step, "paired_share": float(np.mean(nearest < SPACING_CLOSE * dr)),
            "closest_dr": float(nearest.min() / dr), "sum_V": float(vol.sum()), "cloud": cloud_size(pos, dr, dims),
            "cells": cells_size(pos, vol, dr, dims)[0],
            "kinetic_J": float(0.5 * np.sum(mass * np.sum(vel**2, axis=1)))}


def file_row(path: Path, dr: float, dims: int, rho0: float, c0: float) -> dict:
    with h5py.File(path) as f:
        arrays = [f[k][()] for k in ("pos", "vel", "pressure", "vol")]
        return state_row(float(f.attrs["time"]), int(f.attrs["step"]), *arrays, dr, dims, rho0, c0)


def with_drifts(rows: list[dict]) -> list[dict]:
    """Rows in step order with the volume drifts against the first."""
    rows = sorted(rows, key=lambda r: r["step"])
    for r in rows:
        r["volume_drift"] = r["sum_V"] / rows[0]["sum_V"] - 1.0
        r["cloud_drift"] = r["cloud"] / rows[0]["cloud"] - 1.0
        r["cells_drift"] = r["cells"] / rows[0]["cells"] - 1.0
    return rows


class SeriesSink:
    """A run's sink that keeps the series: a row per snapshot (the latest epoch's for a step),
    ``series.csv`` and ``series.png`` rewritten every ``every`` snapshots and at the end. A
    resumed run starts from the rows of the snapshot files up to its checkpoint."""

    def __init__(self, out: Path, run_dir: Path, title: str, every: int = 10):
        self.out, self.run_dir, self.title, self.every = out, run_dir, title, every
        self.rows: dict[int, dict] = {}
        self.case = None
        self._new = 0

    def on_start(self, meta) -> None:
        c = build_case(meta.case)
        self.case = (c.dr, c.dims, c.fluid.rho0, c.fluid.c0)
        self.read_snapshots(meta.resume_step if meta.resume_step is not None else -1)

    def read_snapshots(self, upto: int | None = None) -> None:
        """Rows from the run's snapshot files up to step ``upto`` (all when None)."""
        for path in sorted((self.run_dir / "snapshots").glob("snapshot_*.h5")):
            if upto is None or int(path.stem.split("_")[1]) <= upto:
                r = file_row(path, *self.case)
                self.rows[r["step"]] = r

    def on_probes(self, batch) -> None:
        pass

    def on_snapshot(self, snap) -> None:
        self.rows[snap.step] = state_row(snap.time, snap.step, snap.pos, snap.vel, snap.pressure, snap.vol, *self.case)
        self._new += 1
        if self._new >= self.every:
            self.write()

    def on_status(self, status) -> None:
        pass

    def on_finish(self, summary) -> None:
        self.write()

    def write(self) -> list[dict]:
        self._new = 0
        rows = with_drifts(list(self.rows.values()))
        if rows:
            self.out.mkdir(parents=True, exist_ok=True)
            write_series(rows, self.out / "series.csv")
            plot_series(rows, self.title, self.out / "series.png")
        return rows


def write_series(rows: list[dict], path: Path) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r[k] for k in FIELDS})


def trend(t: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of y over t [1/s]."""
    if len(t) < 3:
        return 0.0
    return float(np.polyfit(t, y, 1)[0])


def checks(rows: list[dict]) -> list[dict]:
    """The acceptance of issue 34 item 0 on a series: each a dict (figure, value, criterion, passed)."""
    t = np.array([r["t"] for r in rows])
    paired = np.array([r["paired_share"] for r in rows])
    vol = np.array([r["volume_drift"] for r in rows])
    cells = np.array([r["cells_drift"] for r in rows])
    half = t >= 0.5 * t[-1]
    # the paired share's rise over the last half, as its fitted slope times that half's length
    rise = trend(t[half], paired[half]) * (t[-1] - t[half][0]) if half.sum() >= 3 else 0.0
    out = [
        {"figure": "max paired share", "value": float(paired.max()), "criterion": f"< {MAX_PAIRED:g} at every snapshot",
         "passed": bool(paired.max() < MAX_PAIRED)},
        {"figure": "rise of the paired share over the last half (fit)", "value": rise,
         "criterion": f"< {0.1 * MAX_PAIRED:g} (no upward trend)", "passed": bool(rise < 0.1 * MAX_PAIRED)},
        {"figure": f"max |sum V drift|, running mean over {DRIFT_WINDOW} snapshots", "value": _max_running(vol),
         "criterion": f"<= {MAX_VOLUME_DRIFT:g}", "passed": bool(_max_running(vol) <= MAX_VOLUME_DRIFT)},
    ]
    # the geometric volume: the Voronoi cells (``cells_size``; the Delaunay cloud, ``cloud_size``, is
    # kept in the series but falls through its 1.5 dr edge cut as a field spreads, and misses much of
    # a disordered 3D field)
    out.append({"figure": f"max |cells drift| (Voronoi), running mean over {DRIFT_WINDOW} snapshots",
                "value": _max_running(cells), "criterion": f"<= {MAX_VOLUME_DRIFT:g}",
                "passed": bool(_max_running(cells) <= MAX_VOLUME_DRIFT)})
    return out


def _max_running(x: np.ndarray) -> float:
    """Largest |running mean| of a drift series over DRIFT_WINDOW snapshots (the whole series if shorter)."""
    w = min(DRIFT_WINDOW, len(x))
    return float(np.abs(np.convolve(x, np.ones(w) / w, mode="valid")).max())


def reported(rows: list[dict]) -> dict:
    """The instantaneous extremes, reported beside the checks: sum m/rho moves with the dynamic
    pressure (|drho/rho| ~ Ma^2: a few 1e-3 in a violent phase), which is compressibility, not
    drift; the running mean over DRIFT_WINDOW snapshots is what the checks read."""
    return {"max_abs_sum_V_drift": float(np.abs([r["volume_drift"] for r in rows]).max()),
            "max_abs_cloud_drift": float(np.abs([r["cloud_drift"] for r in rows]).max()),
            "max_abs_cells_drift": float(np.abs([r["cells_drift"] for r in rows]).max())}


def plot_series(rows: list[dict], title: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array([r["t"] for r in rows])
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    ax[0].plot(t, 100 * np.array([r["paired_share"] for r in rows]), lw=1)
    ax[0].axhline(100 * MAX_PAIRED, color="r", ls="--", lw=0.8, label=f"criterion {100 * MAX_PAIRED:g} %")
    ax[0].set_ylabel(f"within {SPACING_CLOSE:g} dr\nof another [%]")
    ax[0].legend(loc="upper left")
    ax[1].plot(t, [r["closest_dr"] for r in rows], lw=1)
    ax[1].set_ylabel("closest pair [dr]")
    ax[1].set_ylim(bottom=0)
    # sum m/rho on its own scale (right): it moves by tenths of a per cent where the geometry moves by per cents
    vol = ax[2].twinx()
    vol.plot(t, 100 * np.array([r["volume_drift"] for r in rows]), lw=1, color="C0", label="sum m/rho (right)")
    for s in (-1, 1):
        vol.axhline(s * 100 * MAX_VOLUME_DRIFT, color="C0", ls="--", lw=0.8)
    vol.set_ylabel("sum m/rho drift [%]\n(dashed: criterion)", color="C0")
    # the cells only: the Delaunay cloud (in series.csv) reads the water's shape, tens of per cent in
    # 3D, and would flatten the cells' per cents
    ax[2].plot(t, 100 * np.array([r["cells_drift"] for r in rows]), lw=1, color="C1", label="Voronoi cells (left)")
    ax[2].set_ylabel("Voronoi cells drift [%]", color="C1")
    lines = ax[2].get_lines() + vol.get_lines()[:1]
    ax[2].legend(lines, [ln.get_label() for ln in lines], loc="upper left")
    ke = np.array([r["kinetic_J"] for r in rows])
    ax[3].plot(t, ke, lw=0.8, label="kinetic")
    if len(ke) > 20:
        w = 20
        ax[3].plot(t[w - 1:], np.convolve(ke, np.ones(w) / w, mode="valid"), lw=1.5, label=f"running mean ({w} snapshots)")
    ax[3].set_ylabel("kinetic energy [J/m or J]")
    ax[3].set_xlabel("t [s, simulated]")
    ax[3].legend(loc="upper left")
    fig.suptitle(textwrap.fill(title, 90))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def kinetic_thirds(rows: list[dict]) -> tuple[float, float]:
    """Mean kinetic energy over the first and the last third of the series."""
    t = np.array([r["t"] for r in rows])
    ke = np.array([r["kinetic_J"] for r in rows])
    a, b = t[0] + (t[-1] - t[0]) / 3.0, t[-1] - (t[-1] - t[0]) / 3.0
    return float(ke[t <= a].mean()), float(ke[t >= b].mean())


#: the settling after a long run (item 3): the final state, the motion off, the velocities
#: relaxed with time constant SETTLE_TAU for SETTLE_FOR simulated seconds; then the still level
#: and the floor pressure must read within MAX_STILL_ERROR of H and rho g H of their t = 0 values
SETTLE_FOR = 15.0
SETTLE_TAU = 1.0
MAX_STILL_ERROR = 0.01


#: the floor transducer of the still-water check (``still_case``): its name, and its face as a
#: share of the floor's width (2D: the middle third, the span the particle reading averages)
FLOOR_PROBE, FLOOR_FACE = "FLOOR", 1.0 / 3.0


def _span(poly: np.ndarray, at: float) -> tuple[float, float]:
    """The (y) extent of the tank polygon at height ``at``."""
    ys = []
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        if (a[1] - at) * (b[1] - at) <= 0 and a[1] != b[1]:
            ys.append(a[0] + (at - a[1]) * (b[0] - a[0]) / (b[1] - a[1]))
    ys += list(poly[np.isclose(poly[:, 1], at)][:, 0])
    return min(ys), max(ys)


def still_case(case):
    """``case`` with the motion off and a pressure transducer in the middle of the tank floor
    (``FLOOR_PROBE``, its face the middle ``FLOOR_FACE`` of the floor; read as every probe is,
    ``output.probe_reading``), the case the still-water check reads at t = 0 and after settling."""
    d = json.loads(case.model_dump_json())
    tank = case.tank_geometry()
    f0, f1 = _span(tank.polygon, tank.zmin)
    width = FLOOR_FACE * (f1 - f0)
    at = [0.5 * (f0 + f1), tank.zmin] if case.dims == 2 else [0.5 * tank.length, 0.5 * (f0 + f1), tank.zmin]
    normal = [0.0, 1.0] if case.dims == 2 else [0.0, 0.0, 1.0]
    probes = [q for q in d.get("probes", []) if q["name"] != FLOOR_PROBE]
    probes.append({"name": FLOOR_PROBE, "position": at, "normal": normal, "size": width})
    d.update(motion={"kind": "none"}, probes=probes)
    return build_case(d)


def still_reading(sim) -> tuple[float, float]:
    """(still level [m], floor pressure [Pa]) of a field at rest in a ``still_case``: the level
    as the mean over columns 2 dr wide (2 dr square in 3D, over the whole length) across the
    middle half of the free surface of the highest particle centre plus dr/2; the floor pressure
    as the floor transducer ``FLOOR_PROBE`` reads it (the probes' own reading: the wall model's
    load over its face). In 3D a column 2 dr wide in y alone would take the highest of the
    particles along the whole length: a disordered surface's roughness, not its level."""
    dr, tank = sim.case.dr, sim.tank
    pos = sim.p.pos[: sim.n]
    x, y, z = pos[:, 0], pos[:, 1], pos[:, 2]
    y0, y1 = _span(tank.polygon, tank.zmin + sim.case.water_depth)
    c, w = 0.5 * (y0 + y1), 0.25 * (y1 - y0)
    edges = np.arange(c - w, c + w + 1e-12, 2.0 * dr)
    mid = (y >= edges[0]) & (y < edges[-1])
    cols = np.stack([np.digitize(y[mid], edges), (x[mid] / (2.0 * dr)).astype(np.int64) if sim.case.dims == 3
                     else np.zeros(int(mid.sum()), dtype=np.int64)], axis=1)
    _, column = np.unique(cols, axis=0, return_inverse=True)
    tops = np.full(int(column.max()) + 1, -np.inf)
    np.maximum.at(tops, column.ravel(), z[mid])
    level = float(np.mean(tops)) + 0.5 * dr
    names = [q.name for q in sim.case.probes]
    if FLOOR_PROBE not in names:
        raise ValueError(f"still_reading: the case has no {FLOOR_PROBE} probe (build it with still_case)")
    return level, float(sim.probe_pressures()[names.index(FLOOR_PROBE)])


def still_reference(start) -> dict:
    """What a settled field is compared with (item 3), from the t = 0 field ``start`` of a
    ``still_case``: its own readings (``still_reading``) and those of the still water of its
    volume, the level at which the tank holds the t = 0 sum of V (``TankGeometry.fill_level``)
    and the floor pressure moved by rho0 g times the difference. A lattice does not fill a
    sloping wall: at H/dr 20 the ``lng-sw-2d`` lattice leaves 28 dr^2 of its lower chamfers empty
    (its level reads 1.5 % of H above its volume's, 0.45 % at H/dr 40); water that has moved
    fills them, so the t = 0 readings are not what a settled field of the same volume reads."""
    level0, floor0 = still_reading(start)
    fluid = start.case.fluid
    level = start.tank.fill_level(float(start.p.vol[: start.n].sum()))
    return {"level_t0_m": level0, "floor_p_t0_pa": floor0, "level_fill_m": level,
            "floor_fill_pa": floor0 + fluid.rho0 * fluid.g * (level - level0)}


def still_errors(sim, ref: dict) -> dict:
    """A settled field's still readings against ``still_reference``'s: the errors against the
    still water of the t = 0 volume (``level_error_of_H``, ``floor_error_of_rho_g_H``, what item 3
    judges) and the changes from the t = 0 readings."""
    level, floor = still_reading(sim)
    case = sim.case
    H, rgh = case.water_depth, case.fluid.rho0 * case.fluid.g * case.water_depth
    return {**ref, "level_m": level, "floor_p_pa": floor, "level_error_of_H": (level - ref["level_fill_m"]) / H,
            "floor_error_of_rho_g_H": (floor - ref["floor_fill_pa"]) / rgh,
            "level_change_from_t0_of_H": (level - ref["level_t0_m"]) / H,
            "floor_change_from_t0_of_rho_g_H": (floor - ref["floor_p_t0_pa"]) / rgh}


def settled(case, pos, vel, vol, mass, gid, ref, step: int, t: float, for_s: float, tau: float):
    """The Simulation of a state (``Particles`` arrays, copied) in ``case`` with the motion off,
    advanced ``for_s`` s with its velocities relaxed over ``tau`` s (each step times exp(-dt/tau)).
    Returns (it, the still case)."""
    from solver.initial import Particles
    from solver.simulation import Simulation

    still = still_case(case)
    sim = Simulation(still, Particles(pos.copy(), vel.copy(), vol.copy(), mass.copy(), gid.copy()), ref.copy())
    sim.step, sim.t = step, t
    damp = float(np.exp(-still.dt / tau))

    def relax(s):
        s.p.vel *= damp

    sim.advance_to(t + for_s, relax)
    return sim, still


def settle(run_dir: Path, out: Path, log=print) -> dict:
    """Item 3's still-water check after a long run: from the run's newest checkpoint, the motion
    off and the velocities relaxed (``SETTLE_TAU``) for ``SETTLE_FOR`` s, the still level and the
    floor pressure against the still water of the t = 0 volume, and their changes from the t = 0
    field's readings (``still_reference``, ``still_errors``). Writes ``settle.json``."""
    from solver import checkpoint
    from solver.run import checkpoint_case
    from solver.simulation import Simulation

    ck = checkpoint.newest_valid(run_dir / "checkpoints", log=log)
    log(f"  settling from {ck.path.name} (t = {ck.time:.6g} s): motion off, velocities relaxed over {SETTLE_TAU:g} s, "
        f"{SETTLE_FOR:g} s")
    a = ck.arrays
    sim, case = settled(build_case(checkpoint_case(ck.case)), *(a[k] for k in ("pos", "vel", "vol", "mass", "gid", "ref")),
                        ck.step, ck.time, SETTLE_FOR, SETTLE_TAU)
    d = sim.diagnostics()
    e = still_errors(sim, still_reference(Simulation(case)))
    paired, closest = sim.spacing()
    result = {"from_checkpoint_step": ck.step, "from_t_s": ck.time, "settled_for_s": SETTLE_FOR, "relaxation_s": SETTLE_TAU,
              "kinetic_after_J": d.kinetic, **e, "paired_share": paired, "closest_dr": closest,
              "criterion": f"|level error| and |floor error| <= {MAX_STILL_ERROR:g} (of H, of rho g H), against the still "
                           "water of the t = 0 volume (still_reference)",
              "passed": bool(abs(e["level_error_of_H"]) <= MAX_STILL_ERROR and abs(e["floor_error_of_rho_g_H"]) <= MAX_STILL_ERROR)}
    out.mkdir(parents=True, exist_ok=True)
    (out / "settle.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def run_long(out_dir: Path, names: tuple[str, ...] | None = None, log=print, control=None,
             cases: dict[str, LongCase] | None = None) -> dict[str, dict]:
    """Run (or resume, or only re-read when complete) each long case under ``out_dir/<name>/``:
    the run in ``run/``, its series and checks in ``series.csv``, ``series.png``, ``long.json``.
    Returns per case its checks and run state. ``cases``: the long cases (default ``LONG_CASES``)."""
    from solver.library import load_case
    from solver.run import resume_run, run_case

    cases = LONG_CASES if cases is None else cases
    unknown = set(names or ()) - set(cases)
    if unknown:
        raise ValueError(f"unknown long case(s) {sorted(unknown)}; the long cases are {sorted(cases)}")
    results = {}
    for name, lc in cases.items():
        if names and name not in names:
            continue
        out = out_dir / name
        run_dir = out / "run"
        case = load_case(lc.case, [*lc.overrides, f"output.snapshot_every={SNAPSHOT_EVERY}", "output.checkpoint_wall=600"])
        sink = SeriesSink(out, run_dir, f"{name}: {lc.description}")
        if _state(run_dir) in ("completed", "failed"):
            log(f"  {name}: {_state(run_dir)}, re-reading its snapshots")
            sink.case = (case.dr, case.dims, case.fluid.rho0, case.fluid.c0)
            sink.read_snapshots()
        elif (run_dir / "checkpoints").is_dir() and any((run_dir / "checkpoints").iterdir()):
            log(f"  {name}: resuming {run_dir}")
            resume_run(run_dir, [], progress=True, control=control, log=log, extra_sinks=[sink])
        else:
            log(f"  {name}: {lc.description} -> {run_dir}")
            run_case(case, run_dir, progress=True, control=control, extra_sinks=[sink])
        rows = sink.write()
        result = {"description": lc.description, "state": _state(run_dir), "snapshots": len(rows),
                  "t_end_s": rows[-1]["t"] if rows else 0.0, "checks": checks(rows) if len(rows) >= 2 else [],
                  "reported": reported(rows) if rows else {},
                  "kinetic_first_last_third_J": kinetic_thirds(rows) if len(rows) >= 3 else None}
        if result["state"] == "completed":
            path = out / "settle.json"
            st = json.loads(path.read_text()) if path.exists() else None
            if st is None or "level_fill_m" not in st:  # none yet, or judged against the t = 0 readings (before 2026-12-24)
                st = settle(run_dir, out, log)
            result["settle"] = st
            result["checks"] += [
                {"figure": "still level after settling, against the still water of the t = 0 volume [of H]",
                 "value": st["level_error_of_H"], "criterion": f"within +-{MAX_STILL_ERROR:g}",
                 "passed": abs(st["level_error_of_H"]) <= MAX_STILL_ERROR},
                {"figure": "floor pressure after settling, against the still water of the t = 0 volume [of rho g H]",
                 "value": st["floor_error_of_rho_g_H"], "criterion": f"within +-{MAX_STILL_ERROR:g}",
                 "passed": abs(st["floor_error_of_rho_g_H"]) <= MAX_STILL_ERROR}]
        (out / "long.json").write_text(json.dumps(result, indent=2) + "\n")
        results[name] = result
    return results


def _state(run_dir: Path) -> str | None:
    try:
        return json.loads((run_dir / "run.json").read_text())["state"]
    except (OSError, ValueError, KeyError):
        return None

"""What the bridge logs, one function per entity family. Timelines: ``sim_time`` (simulated
time at ship scale, a duration) and ``step``. Static data (tank, probes, legend, the impact
history and the counts) is logged as static, which Rerun's memory limit never drops.

Entity paths:
  world/tank                 the tank pose in the world frame, from the motion stream
  world/tank/geometry        wireframe of the tank (static)
  world/tank/particles       particles coloured by pressure (bar, ship scale)
  world/tank/probes          the probes, lit (red, large) while an impact hits them, fading
  world/tank/sensors         the sensor faces probes average over (those with a size)
  probes/<name>              pressure time series of the critical probes [bar, ship] (spaces -> _)
  motion/<dof>               the six motion DOFs
  impacts/events             one text-log event per impact
  impacts/history            every impact so far, as a table (static, re-logged)
  impacts/counts, impacts/k_ave_3   per-probe bar charts (static, re-logged)
  status                     progress, steps/s, ETA, max Mach, checkpoint
  legend                     the colour scale (static)
"""

from __future__ import annotations

import math

import numpy as np
import rerun as rr

from dashboards.colors import legend_markdown, pressure_colors
from services.analytics import headline
from services.wire import models
from solver.geometry import face_basis

DOFS = ("surge", "sway", "heave", "roll", "pitch", "yaw")
#: the probes the paper's sec. 5 follows, per filling
CRITICAL = {"sw": ["LC P6", "SW P7", "UC P3", "T P2"], "iw": ["T P4", "UC P3", "SW P7", "LC P15"],
            "dw": ["T P2", "T P3", "T P4", "UC P3"]}
GREY = np.array([160, 160, 160, 255], dtype=np.uint8)
LIT = np.array([255, 40, 40, 255], dtype=np.uint8)


def critical_probes(meta: models.Meta) -> list[str]:
    names = [p.name for p in meta.probes]
    for key, probes in CRITICAL.items():
        if f"-{key}" in meta.case_name and all(p in names for p in probes):
            return probes
    return names[:4]


def probe_path(name: str) -> str:
    """``probes/LC_P6`` for ``LC P6``: entity path parts without spaces (the series keeps the name)."""
    return "probes/" + name.replace(" ", "_").replace("/", "_")


def set_time(rec: rr.RecordingStream, t_sim: float, step: int, lam: float) -> None:
    rec.set_time("sim_time", duration=t_sim * math.sqrt(lam))
    rec.set_time("step", sequence=int(step))


def tank_wireframe(meta: models.Meta) -> list[np.ndarray]:
    sec = np.array(meta.tank.section)
    ring = np.vstack([sec, sec[:1]])
    if meta.dims == 2:
        return [np.column_stack([np.zeros(len(ring)), ring])]
    L = meta.tank.length
    strips = [np.column_stack([np.full(len(ring), x), ring]) for x in (0.0, L)]
    strips += [np.array([[0.0, y, z], [L, y, z]]) for y, z in sec]
    return strips


def log_static(rec: rr.RecordingStream, meta: models.Meta, vmax_bar: float) -> None:
    rec.log("world/tank/geometry", rr.LineStrips3D(tank_wireframe(meta), colors=[120, 160, 220]), static=True)
    pos = np.array([p.position for p in meta.probes])
    # positions and labels static; colours and radii over time (a static component would hide them)
    rec.log("world/tank/probes", rr.Points3D.from_fields(positions=pos, labels=[p.name for p in meta.probes],
                                                         show_labels=True), static=True)
    set_time(rec, 0.0, 0, meta.report_scale)
    rec.log("world/tank/probes", rr.Points3D.from_fields(colors=np.tile(GREY, (len(pos), 1)),
                                                         radii=np.full(len(pos), _probe_radius(meta))))
    faces = sensor_faces(meta)
    if faces:
        rec.log("world/tank/sensors", rr.LineStrips3D(faces, colors=[250, 200, 60]), static=True)
    rec.log("legend", rr.TextDocument(legend_markdown(0.0, vmax_bar), media_type=rr.MediaType.MARKDOWN), static=True)
    for name in critical_probes(meta):
        rec.log(probe_path(name), rr.SeriesLines(names=f"{name} [bar, ship]"), static=True)
    for dof in DOFS:
        unit = "m" if dof in ("surge", "sway", "heave") else "deg"
        rec.log(f"motion/{dof}", rr.SeriesLines(names=f"{dof} [{unit}, simulated scale]"), static=True)


def sensor_faces(meta: models.Meta) -> list[np.ndarray]:
    """Outline of each sensor face a probe averages over (wire 1.1 ``size``): a segment along
    the wall in 2D, a circle in the wall plane in 3D; none for point probes."""
    out = []
    for p in meta.probes:
        if p.size <= 0.0:
            continue
        c, n = np.array(p.position), np.array(p.normal) / np.linalg.norm(p.normal)
        t1, t2 = face_basis(n, meta.dims)
        if t2 is None:
            out.append(np.array([c - 0.5 * p.size * t1, c + 0.5 * p.size * t1]))
            continue
        a = np.linspace(0.0, 2.0 * np.pi, 25)[:, None]
        out.append(c + 0.5 * p.size * (np.cos(a) * t1 + np.sin(a) * t2))
    return out


def _probe_radius(meta: models.Meta) -> float:
    sec = np.array(meta.tank.section)
    return float(0.012 * np.ptp(sec[:, 0]))


def log_particles(rec, meta: models.Meta, t: float, step: int, pts: np.ndarray, vmax_bar: float, max_points: int) -> int:
    if max_points and len(pts) > max_points:
        pts = pts[:: -(-len(pts) // max_points)]
    set_time(rec, t, step, meta.report_scale)
    pos = np.column_stack([pts["x"], pts["y"], pts["z"]])
    colors = pressure_colors(pts["pressure"] * meta.report_scale / 1e5, vmax_bar)
    rec.log("world/tank/particles", rr.Points3D(pos, colors=colors, radii=_probe_radius(meta) * 0.4))
    return len(pts)


def log_probes(rec, meta: models.Meta, batch: dict, names: list[str]) -> None:
    idx = {p.name: j for j, p in enumerate(meta.probes)}
    lam = meta.report_scale
    times = [rr.TimeColumn("step", sequence=batch["step"]),
             rr.TimeColumn("sim_time", duration=batch["time"] * math.sqrt(lam))]
    for name in names:
        rec.send_columns(probe_path(name), indexes=times,
                         columns=rr.Scalars.columns(scalars=batch["pressure"][:, idx[name]] * lam / 1e5))


def log_motion(rec, meta: models.Meta, batch: dict, every: int = 1) -> None:
    sel = slice(None, None, max(1, every))
    step, t, dof = batch["step"][sel], batch["time"][sel], batch["dof"][sel]
    lam = meta.report_scale
    times = [rr.TimeColumn("step", sequence=step), rr.TimeColumn("sim_time", duration=t * math.sqrt(lam))]
    for k, name in enumerate(DOFS):
        rec.send_columns(f"motion/{name}", indexes=times, columns=rr.Scalars.columns(scalars=dof[:, k]))
    # the tank pose of the last sample: x_world = R (x - pivot) + pivot + d, R = Rz(yaw) Ry(pitch) Rx(roll)
    set_time(rec, float(t[-1]), int(step[-1]), lam)
    rec.log("world/tank", tank_pose(np.asarray(meta.tank.pivot), dof[-1]))


def tank_pose(pivot: np.ndarray, dof: np.ndarray) -> rr.Transform3D:
    roll, pitch, yaw = np.radians(dof[3:6])
    cx, sx, cy, sy, cz, sz = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    R = (np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]]) @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
         @ np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]]))
    return rr.Transform3D(translation=pivot + dof[:3] - R @ pivot, mat3x3=R)


class ImpactView:
    """Impact events, the probes lighting up, and the history that must survive for weeks."""

    def __init__(self, meta: models.Meta, fade_ship_s: float = 2.0):
        self.meta = meta
        self.names = [p.name for p in meta.probes]
        self.last: dict[str, float] = {}  # probe -> latest peak time [s, ship]
        self.fade = fade_ship_s
        self.rows: list[str] = []
        self.count = 0

    def log(self, rec, m: models.ImpactMsg) -> None:
        lam = self.meta.report_scale
        set_time(rec, m.t_peak, m.step, lam)
        flags = f" [{', '.join(m.flags)}]" if m.flags else ""
        rise = f"{m.rise_half_ship_ms:.1f} ms" if m.rise_half_ship_ms is not None else "-"
        text = f"{m.probe}: {m.p_max_bar_ship:.2f} bar, rise {rise} (ship){flags}"
        level = rr.TextLogLevel.WARN if set(m.flags) & {"beyond_reliable", "beyond_hammer", "capped"} else rr.TextLogLevel.INFO
        rec.log("impacts/events", rr.TextLog(text, level=level))
        t_ship = m.t_peak * math.sqrt(lam)
        self.last[m.probe] = t_ship
        self._light(rec, t_ship)
        rec.set_time("sim_time", duration=t_ship + self.fade)
        self._light(rec, t_ship + self.fade)
        self.count += 1
        self.rows.append(f"| {m.seq} | {t_ship:.2f} | {m.probe} | {m.p_max_bar_ship:.2f} | {rise} | {', '.join(m.flags)} |")
        rec.log("impacts/history", rr.TextDocument(self._history(), media_type=rr.MediaType.MARKDOWN), static=True)

    def _light(self, rec, t_ship: float) -> None:
        colors = np.tile(GREY, (len(self.names), 1))
        radii = np.full(len(self.names), _probe_radius(self.meta))
        for j, n in enumerate(self.names):
            age = t_ship - self.last.get(n, -math.inf)
            if 0 <= age < self.fade:
                w = 1.0 - age / self.fade
                colors[j] = (LIT * w + GREY * (1 - w)).astype(np.uint8)
                radii[j] *= 1 + 2 * w
        rec.log("world/tank/probes", rr.Points3D.from_fields(colors=colors, radii=radii))

    def _history(self, keep: int = 500) -> str:
        head = (f"**{self.count} impacts** (ship scale; the latest {min(keep, len(self.rows))} listed)\n\n"
                "| # | t [s] | probe | P_max [bar] | rise (P_max/2) | flags |\n|---|---|---|---|---|---|\n")
        return head + "\n".join(reversed(self.rows[-keep:]))


def log_stats(rec, meta: models.Meta, m: models.StatsMsg) -> None:
    counts = np.array([r.count for r in m.rows], dtype=np.float64)
    rec.log("impacts/counts", rr.BarChart(counts), static=True)
    rec.log("impacts/k_ave_3", rr.BarChart(np.array([r.k_ave_3 for r in m.rows])), static=True)
    reading = "the wall's load" if meta.probe_reading == "wall-load" else "particle pressures (Shepard)"
    text = (f"{headline.summary_line(m)}; probes read {reading}.\n\n" + headline.markdown(m)
            + "".join(f"\n\n**warning:** {n}" for n in headline.notes(m)))
    rec.log("impacts/table", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)


def log_status(rec, meta: models.Meta, st: models.Status) -> None:
    set_time(rec, st.time, st.step, meta.report_scale)
    eta = "-" if st.eta_s is None else f"{st.eta_s / 3600:.2f} h"
    frac = st.time / st.t_end if st.t_end else 0.0
    text = (f"**{meta.job}** ({meta.case_name}) **{st.state.value}**, {100 * frac:.1f}% "
            f"(t = {st.time * math.sqrt(meta.report_scale):.1f} of {st.t_end * math.sqrt(meta.report_scale):.1f} s ship)\n\n"
            f"step {st.step}, {st.steps_per_s:.1f} steps/s, ETA {eta}, {st.particles} particles on {st.ranks} ranks, "
            f"max Mach {st.max_mach:.3f}, last checkpoint {st.last_checkpoint}, snapshots dropped {st.snapshots_dropped}")
    rec.log("status", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN))

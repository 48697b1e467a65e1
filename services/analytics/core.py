"""What the live service and ``slosh pot`` share: the record's description, the engine
set-up from it, and the analysis of one job (engine + impact list + statistics). Same
code, same samples -> the same impacts."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from services.analytics import stats
from services.analytics.pot import STATIC_MODES, Impact, PotConfig, PotEngine, ProbeSetup, probe_group
from services.wire import models
from solver import compressibility

BAR = 1e5


def _case_json(text) -> dict:
    """The resolved case a probes.h5 carries (its ``case`` dataset; {} in files before 2026-12)."""
    try:
        d = json.loads(text)
    except (ValueError, TypeError):
        return {}
    return d if isinstance(d, dict) else {}


@dataclass(frozen=True)
class RecordInfo:
    """What the analysis needs to know about a run (from its meta or probes.h5)."""

    name: str
    probes: list[str]
    z: list[float]  # probe heights in the tank frame [m]
    rho0: float
    g: float
    surface_z: float  # still-water level [m]
    warmup: float  # [s]
    lam: float  # Froude scale, ship / model
    limits: dict
    dt: float  # [s]
    probe_every: int
    positions: list[tuple[float, float, float]]  # probes in the tank frame [m]
    case: dict = field(default_factory=dict)  # the resolved case, when the record has it (meta, run.json)
    case_hash: str = ""
    code_version: str = ""  # the solver's (probes.h5)
    #: the run's max |drho/rho| and Mach number (run.json, or a recording's status messages)
    extremes: tuple[float | None, float | None] = (None, None)

    @classmethod
    def from_meta(cls, m: models.Meta) -> "RecordInfo":
        zmin = min(v[1] for v in m.tank.section)
        return cls(m.job, [p.name for p in m.probes], [p.position[2] for p in m.probes], m.rho0, m.g,
                   zmin + m.fill_height, m.warmup, m.report_scale, dict(m.limits), m.dt, m.probe_every,
                   [tuple(p.position) for p in m.probes], dict(m.case), m.case_hash, m.code_version)

    @classmethod
    def from_probes_attrs(cls, name: str, a, case_json: str | bytes | None = None) -> "RecordInfo":
        limits = {k[len("limit_"):]: float(v) for k, v in a.items() if k.startswith("limit_")}
        missing = [k for k in ("p_cap", "p_reliable", "p_hammer") if k not in limits]
        if missing:
            raise ValueError(f"probes.h5 has no {', '.join('limit_' + k for k in missing)} attributes (written by an older solver?)")
        surface = float(a["surface_z"]) if "surface_z" in a else float(a["fill_height"])
        return cls(name, [str(x) for x in a["probe_names"]], [float(p[2]) for p in a["probe_positions"]],
                   float(a["rho0"]), float(a["g"]), surface, float(a["warmup"]), float(a["report_scale"]), limits,
                   float(a["dt"]), int(a.get("probe_every", 1)), [tuple(map(float, p)) for p in a["probe_positions"]],
                   case=_case_json(case_json), case_hash=str(a.get("case_hash", "")), code_version=str(a.get("code_version", "")))

    @property
    def time_scale(self) -> float:
        return math.sqrt(self.lam)

    def to_bar_ship(self, pa: float) -> float:
        return pa * self.lam / BAR


@dataclass(frozen=True)
class Settings:
    """The user's choices (ship scale, as the paper states them)."""

    threshold_ship_pa: float = 1.25e5  # 1.25 bar
    static: dict = field(default_factory=dict)  # probe group -> static mode; default hydrostatic
    min_separation_ship: float = 1.0  # [s]
    lowpass_tau_ship: float = 2.0  # [s]
    warmup: float | None = None  # [s, simulated]; default the record's
    e_target: float = 0.01  # exceedance probability reported from the GPD fit

    def config(self, info: RecordInfo) -> PotConfig:
        return PotConfig.for_scale(info.lam, threshold_ship_pa=self.threshold_ship_pa,
                                   min_separation_ship=self.min_separation_ship, lowpass_tau_ship=self.lowpass_tau_ship,
                                   warmup=info.warmup if self.warmup is None else self.warmup, limits=info.limits)

    def setups(self, info: RecordInfo) -> list[ProbeSetup]:
        for g, mode in self.static.items():
            if mode not in STATIC_MODES:
                raise ValueError(f"static mode {mode!r} for group {g}: one of {', '.join(STATIC_MODES)}")
        groups = {probe_group(n) for n in info.probes}
        unknown = [g for g in self.static if g not in groups and g != "*"]
        if unknown:
            raise ValueError(f"no probe group {unknown[0]!r} (groups: {', '.join(sorted(groups))})")
        default = self.static.get("*", "hydrostatic")
        return [ProbeSetup(n, self.static.get(probe_group(n), default),
                           info.rho0 * info.g * max(0.0, info.surface_z - z)) for n, z in zip(info.probes, info.z)]


class JobAnalysis:
    """One job's engine, impacts and statistics."""

    def __init__(self, info: RecordInfo, settings: Settings):
        self.info, self.settings = info, settings
        self.cfg = settings.config(info)
        self.engine = PotEngine(self.cfg, settings.setups(info), info.dt * info.probe_every)
        self.impacts: list[Impact] = []
        self.t_last = 0.0
        self.max_drho: float | None = None  # the run's, as its status messages (or run.json) say
        self.max_mach: float | None = None

    def observe(self, max_drho: float | None, max_mach: float | None) -> None:
        """The run's max |drho/rho| and Mach so far (for the weakly-compressible warnings)."""
        if max_drho is not None:
            self.max_drho = max(self.max_drho or 0.0, max_drho)
        if max_mach is not None:
            self.max_mach = max(self.max_mach or 0.0, max_mach)

    def warnings(self) -> list[str]:
        lim = self.info.limits
        return compressibility.wc_warnings(self.max_drho, self.max_mach, lim.get("wc_drho"), lim.get("wc_mach"))

    def feed(self, step, time, pressure, epoch: int = 0) -> list[Impact]:
        new = self.engine.feed(np.asarray(step), np.asarray(time), np.asarray(pressure), epoch)
        if len(time):
            self.t_last = max(self.t_last, float(time[-1]))
        self.impacts.extend(new)
        return new

    def finish(self) -> list[Impact]:
        new = self.engine.finish()
        self.impacts.extend(new)
        return new

    def selected(self, probe: str) -> list[Impact]:
        """The probe's impacts outside the warm-up (what the statistics use)."""
        return [i for i in self.impacts if i.probe == probe and "warmup" not in i.flags]

    def peaks(self, probe: str) -> tuple[np.ndarray, np.ndarray]:
        """Peaks [bar ship] and peak times [s] of the probe's impacts outside the warm-up."""
        return self._peaks(self.selected(probe))

    def _peaks(self, sel: list[Impact]) -> tuple[np.ndarray, np.ndarray]:
        return (np.array([self.info.to_bar_ship(i.p_max) for i in sel]), np.array([i.t_peak for i in sel]))

    @property
    def record_h(self) -> float:
        """The record after the warm-up [h, ship scale]."""
        return max(0.0, self.t_last - self.cfg.warmup) * self.info.time_scale / 3600

    def rows(self, bootstrap: int = 0, ml: bool = True) -> list[stats.ProbeRow]:
        """Tables 4-6 and the headline per probe. ``bootstrap`` resamples for the 90 %
        intervals; ``ml`` runs the maximum-likelihood cross-check (the live ticks skip both)."""
        thr = self.settings.threshold_ship_pa / BAR
        frac = self.record_h * 3600 / stats.STORM_S or None
        out = []
        for name in self.info.probes:
            sel = self.selected(name)
            p, t = self._peaks(sel)
            out.append(stats.probe_row(name, p, threshold=thr, times=t,
                                       storm_fraction=frac, bootstrap=bootstrap, e_target=self.settings.e_target,
                                       flags=[i.flags for i in sel], ml=ml))
        return out

    def impact_msg(self, imp: Impact, seq: int) -> models.ImpactMsg:
        i, ts = self.info, self.info.time_scale
        ms = lambda x: None if x is None else x * ts * 1e3  # noqa: E731 - [s, model] -> [ms, ship]
        return models.ImpactMsg(
            seq=seq, probe=imp.probe, epoch=imp.epoch, step=imp.step, t_peak=imp.t_peak, p_max=imp.p_max,
            p_max_raw=imp.p_max_raw, p_total=imp.p_total, p_static=imp.p_static, rise_half=imp.rise_half,
            decay_half=imp.decay_half, rise_threshold=imp.rise_threshold, decay_threshold=imp.decay_threshold,
            duration=imp.duration, closed_step=imp.closed_step, flags=imp.flags, report_scale=i.lam, t_peak_ship=imp.t_peak * ts,
            p_max_bar_ship=i.to_bar_ship(imp.p_max), p_total_bar_ship=i.to_bar_ship(imp.p_total),
            rise_half_ship_ms=ms(imp.rise_half), rise_threshold_ship_ms=ms(imp.rise_threshold))

    def stats_msg(self, job: str, rows: list[stats.ProbeRow], final: bool, report: str | None = None) -> models.StatsMsg:
        return models.StatsMsg(job=job, step=self.engine.last_step, time=self.t_last,
                               threshold_bar_ship=self.settings.threshold_ship_pa / BAR, warmup=self.cfg.warmup,
                               e_target=self.settings.e_target, final=final, impacts=len(self.impacts),
                               rows=[models.StatsRow(**r.as_dict()) for r in rows], record_h_ship=self.record_h,
                               storm_h=stats.STORM_S / 3600, min_fit=stats.MIN_FIT,
                               converged_within=stats.CONVERGED_WITHIN, warnings=self.warnings(), report=report)

"""The Peak-Over-Threshold engine: sample batches in, closed impacts out. No I/O.

Sec. 4.7 of the paper: an impact is an excursion of the probe pressure above
``P_threshold`` (1.25 bar ship = 2.5 kPa model at 1:50) after the static component is
subtracted. Choices where the paper is silent, with their reasons:

* static component per probe group: ``hydrostatic`` (default; rho g (H - z)^+, zero above
  the still-water level, so only the low probes change), ``lowpass`` (a causal running mean
  with time constant ``lowpass_tau``, frozen during an impact), or ``none``;
* declustering: an impact ends only after the signal has stayed at or below the threshold
  for ``min_separation`` (default 1.0 s ship = 0.141 s model): longer than the sub-peaks and
  air-pocket oscillations of one impact (tens of ms ship), far shorter than the time between
  two sloshing impacts on one wall (half a natural period, about 4-5 s ship here);
* rise and decay times both ways of sec. 4.7 (from ``P_max/2`` and from ``P_threshold``):
  the last up-crossing of the level before the peak and the first down-crossing after it,
  linearly interpolated between samples; ``None`` when the crossing lies outside the
  recorded window (``lookback`` before the impact, the declustering window after it).

Everything is at the simulated scale, SI, inside; ``Froude`` scaling is for the reports.
The engine is sample-by-sample, so batch boundaries never change the result.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass, field

import numpy as np

STATIC_MODES = ("hydrostatic", "lowpass", "none")


@dataclass(frozen=True)
class PotConfig:
    threshold: float  # [Pa, simulated scale]
    min_separation: float  # [s, simulated]
    lookback: float  # [s] kept before an impact (for the P_max/2 rise crossing)
    max_duration: float  # [s] an excursion longer than this is closed and flagged "long"
    lowpass_tau: float  # [s]
    warmup: float  # [s] impacts peaking earlier are flagged and left out of the statistics
    p_cap: float  # [Pa] statistics use min(P_max, p_cap) (50 bar ship, sec. 5.2)
    p_reliable: float  # [Pa] weakly-compressible reliability limit (Table 3)
    p_hammer: float  # [Pa] water-hammer limit rho c0 U (Table 3)

    @classmethod
    def for_scale(cls, lam: float, *, threshold_ship_pa: float = 1.25e5, min_separation_ship: float = 1.0,
                  lookback_ship: float = 1.0, max_duration_ship: float = 60.0, lowpass_tau_ship: float = 2.0,
                  warmup: float = 0.0, limits: dict) -> "PotConfig":
        """Ship-scale defaults converted to the simulated scale (Froude: p / lam, t / sqrt(lam))."""
        ts = math.sqrt(lam)
        return cls(threshold_ship_pa / lam, min_separation_ship / ts, lookback_ship / ts, max_duration_ship / ts,
                   lowpass_tau_ship / ts, warmup, limits["p_cap"], limits["p_reliable"], limits["p_hammer"])


@dataclass(frozen=True)
class ProbeSetup:
    name: str
    static_mode: str  # one of STATIC_MODES
    hydrostatic: float  # rho g (H - z)^+ [Pa]


def probe_group(name: str) -> str:
    """``LC P6`` -> ``LC``; ``T2`` -> ``T``: the letters before the first digit or space."""
    head = name.split(" ")[0]
    return head.rstrip("0123456789") or head


@dataclass
class Impact:
    """One closed impact (simulated scale, SI)."""

    probe: str
    epoch: int
    step: int  # step of the peak
    t_peak: float  # [s]
    p_max: float  # dynamic peak (static part subtracted), capped at p_cap [Pa]: what the statistics use
    p_max_raw: float  # the same before capping [Pa]
    p_total: float  # total pressure at the peak [Pa]
    p_static: float  # static component at the peak [Pa]
    rise_half: float | None  # [s] from P_max/2
    decay_half: float | None
    rise_threshold: float | None  # [s] from P_threshold
    decay_threshold: float | None
    duration: float  # [s] first up-crossing to last down-crossing of the threshold
    t_start: float  # [s] first up-crossing
    closed_step: int  # the step whose sample closed the impact
    flags: list[str] = field(default_factory=list)  # capped, beyond_reliable, beyond_hammer, warmup, long

    def as_dict(self) -> dict:
        return asdict(self)


class _Probe:
    """Per-probe state: the lookback ring, the open impact, the low-pass."""

    def __init__(self, setup: ProbeSetup, cfg: PotConfig, dt_hint: float):
        n = max(4, int(math.ceil(cfg.lookback / max(dt_hint, 1e-12))) + 2)
        self.setup = setup
        self.ring: deque = deque(maxlen=n)  # (step, t, dyn, static)
        self.event: list | None = None
        self.last_above = -math.inf
        self.t_start = -math.inf
        self.lp: float | None = None
        self.t_lp = 0.0

    def state(self) -> dict:
        return {"ring": list(self.ring), "event": self.event, "last_above": self.last_above, "t_start": self.t_start,
                "lp": self.lp, "t_lp": self.t_lp, "maxlen": self.ring.maxlen}

    def restore(self, d: dict) -> None:
        self.ring = deque((tuple(x) for x in d["ring"]), maxlen=d["maxlen"])
        self.event = [tuple(x) for x in d["event"]] if d["event"] is not None else None
        self.last_above, self.t_start = d["last_above"], d["t_start"]
        self.lp, self.t_lp = d["lp"], d["t_lp"]


class PotEngine:
    """Feed ``(step, time, pressure[n, P])`` in step order; get closed ``Impact``s back."""

    def __init__(self, cfg: PotConfig, probes: list[ProbeSetup], dt_hint: float, epoch: int = 0):
        for p in probes:
            if p.static_mode not in STATIC_MODES:
                raise ValueError(f"probe {p.name}: static mode {p.static_mode!r} is not one of {', '.join(STATIC_MODES)}")
        self.cfg = cfg
        self.probes = [_Probe(p, cfg, dt_hint) for p in probes]
        self.last_step = -1
        self.epoch = epoch
        self.samples = 0

    # ---- feeding -----------------------------------------------------------------
    def feed(self, step: np.ndarray, time: np.ndarray, pressure: np.ndarray, epoch: int = 0) -> list[Impact]:
        """Samples of steps already seen are skipped: a resumed run recomputes them bit for
        bit (the solver's exact restart), so the latest epoch's samples equal those analysed."""
        keep = step > self.last_step
        if not keep.all():
            step, time, pressure = step[keep], time[keep], pressure[keep]
        if len(step) == 0:
            return []
        self.epoch = epoch
        out: list[Impact] = []
        thr = self.cfg.threshold
        sl, tl = step.tolist(), time.tolist()
        for j, pr in enumerate(self.probes):
            col = pressure[:, j]
            mode = pr.setup.static_mode
            if mode == "lowpass":
                for s, t, p in zip(sl, tl, col.tolist()):
                    st = self._lowpass(pr, t, p)
                    imp = self._sample(pr, s, t, p - st, st)
                    if imp is not None:
                        out.append(imp)
                continue
            st = pr.setup.hydrostatic if mode == "hydrostatic" else 0.0
            dyn = col - st
            if pr.event is None and not (dyn > thr).any():
                pr.ring.extend((s, t, d, st) for s, t, d in zip(sl, tl, dyn.tolist()))
                continue
            for s, t, d in zip(sl, tl, dyn.tolist()):
                imp = self._sample(pr, s, t, d, st)
                if imp is not None:
                    out.append(imp)
        self.last_step = int(step[-1])
        self.samples += len(step)
        out.sort(key=lambda i: (i.closed_step, i.t_peak))
        return out

    def _lowpass(self, pr: "_Probe", t: float, p: float) -> float:
        """Causal running mean (time constant lowpass_tau), frozen while an impact is open."""
        if pr.lp is None:
            pr.lp, pr.t_lp = p, t
        elif pr.event is None:
            pr.lp += min(1.0, max(0.0, t - pr.t_lp) / self.cfg.lowpass_tau) * (p - pr.lp)
        pr.t_lp = t
        return pr.lp

    def _sample(self, pr: "_Probe", s: int, t: float, d: float, st: float) -> Impact | None:
        cfg = self.cfg
        if pr.event is None:
            if d > cfg.threshold:
                pr.event = list(pr.ring) + [(s, t, d, st)]
                pr.last_above = pr.t_start = t
            else:
                pr.ring.append((s, t, d, st))
            return None
        pr.event.append((s, t, d, st))
        if d > cfg.threshold:
            pr.last_above = t
            if t - pr.t_start > cfg.max_duration:
                return self._close(pr, s, long=True)
            return None
        if t - pr.last_above >= cfg.min_separation:
            return self._close(pr, s)
        return None

    def finish(self) -> list[Impact]:
        """Close what is open at the end of the record (its decay may be cut short)."""
        out = []
        for pr in self.probes:
            if pr.event is not None:
                out.append(self._close(pr, self.last_step))
        return out

    # ---- closing -----------------------------------------------------------------
    def _close(self, pr: _Probe, closed_step: int, long: bool = False) -> Impact:
        cfg = self.cfg
        ev = pr.event
        pr.event = None
        steps = np.array([e[0] for e in ev], dtype=np.int64)
        t = np.array([e[1] for e in ev])
        d = np.array([e[2] for e in ev])
        st = np.array([e[3] for e in ev])
        above = np.flatnonzero(d > cfg.threshold)
        i0, i1 = int(above[0]), int(above[-1])
        ip = i0 + int(np.argmax(d[i0:i1 + 1]))
        pmax = float(d[ip])
        rise_h, decay_h = _rise(t, d, ip, pmax / 2), _decay(t, d, ip, pmax / 2)
        rise_t, decay_t = _rise(t, d, ip, cfg.threshold), _decay(t, d, ip, cfg.threshold)
        t_up = _cross_up_time(t, d, i0, cfg.threshold)
        t_down = _cross_down_time(t, d, i1, cfg.threshold)
        flags = []
        p_total = pmax + float(st[ip])
        if pmax > cfg.p_cap:
            flags.append("capped")
        if p_total > cfg.p_reliable:
            flags.append("beyond_reliable")
        if p_total > cfg.p_hammer:
            flags.append("beyond_hammer")
        if t[ip] < cfg.warmup:
            flags.append("warmup")
        if long:
            flags.append("long")
        # what follows the last down-crossing is the next impact's look-back
        tail = ev[i1 + 1:] if not long else []
        pr.ring.clear()
        pr.ring.extend(tail)
        return Impact(pr.setup.name, self.epoch, int(steps[ip]), float(t[ip]), min(pmax, cfg.p_cap), pmax, p_total,
                      float(st[ip]), rise_h, decay_h, rise_t, decay_t,
                      (t_down if t_down is not None else float(t[i1])) - (t_up if t_up is not None else float(t[i0])),
                      t_up if t_up is not None else float(t[i0]), int(closed_step), flags)

    # ---- persistence -------------------------------------------------------------
    def state(self) -> dict:
        return {"last_step": self.last_step, "epoch": self.epoch, "samples": self.samples,
                "probes": [p.state() for p in self.probes]}

    def restore(self, d: dict) -> None:
        self.last_step, self.epoch, self.samples = d["last_step"], d["epoch"], d["samples"]
        for p, s in zip(self.probes, d["probes"]):
            p.restore(s)


def _interp(t0: float, d0: float, t1: float, d1: float, level: float) -> float:
    return t0 + (level - d0) * (t1 - t0) / (d1 - d0) if d1 != d0 else t1


def _rise(t, d, ip, level) -> float | None:
    below = np.flatnonzero(d[:ip] < level)
    if len(below) == 0:
        return None
    k = int(below[-1])
    return float(t[ip] - _interp(t[k], d[k], t[k + 1], d[k + 1], level))


def _decay(t, d, ip, level) -> float | None:
    below = np.flatnonzero(d[ip + 1:] < level)
    if len(below) == 0:
        return None
    k = ip + 1 + int(below[0])
    return float(_interp(t[k - 1], d[k - 1], t[k], d[k], level) - t[ip])


def _cross_up_time(t, d, i0, level) -> float | None:
    return None if i0 == 0 else float(_interp(t[i0 - 1], d[i0 - 1], t[i0], d[i0], level))


def _cross_down_time(t, d, i1, level) -> float | None:
    return None if i1 + 1 >= len(d) else float(_interp(t[i1], d[i1], t[i1 + 1], d[i1 + 1], level))

"""Per-probe statistics of the impacts: eq. (8), the K-Ave and M-Ave of Tables 4-6, and a
generalized Pareto fit of the exceedances (beyond the paper). Pressures in, pressures out,
in whatever unit they come (the reports use bar at ship scale)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats as sps

K_LIST = (3, 5, 10)
M_LIST = (3, 5, 10)
STORM_S = 3 * 3600.0  # the 3-hour storm [s, ship scale]


def exceedance(peaks) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (8): distinct peak levels ascending and their probability of exceedance
    ``E_i = 1 - sum_{j<=i} n_j / (n + 1)``; equal peaks share one probability."""
    p = np.sort(np.asarray(peaks, dtype=float))
    if len(p) == 0:
        return p, p
    levels, counts = np.unique(p, return_counts=True)
    return levels, 1.0 - np.cumsum(counts) / (len(p) + 1)


def k_ave(peaks, k: int) -> float:
    """Mean of the k largest peaks; 0.0 when there are fewer than k (Tables 4-6)."""
    p = np.sort(np.asarray(peaks, dtype=float))[::-1]
    return float(p[:k].mean()) if len(p) >= k else 0.0


def m_ave(peaks, m: int) -> float:
    """Mean of the floor(n/m) largest peaks, as Tables 4-6 compute the 1/m average; 0.0
    when floor(n/m) = 0 (check: IW LC P2, n = 16: M-Ave 3 = K-Ave 5)."""
    p = np.sort(np.asarray(peaks, dtype=float))[::-1]
    q = len(p) // m
    return float(p[:q].mean()) if q > 0 else 0.0


@dataclass
class GpdFit:
    shape: float  # xi (scipy's c)
    scale: float  # sigma [pressure unit]
    n: int  # exceedances fitted
    p_at_e: float  # pressure exceeded by one impact in 1/e_target [unit]
    p_at_e_ci: tuple[float, float] | None  # 90% bootstrap interval
    mpm_3h: float | None  # most probable maximum of a 3-hour storm [unit]
    mpm_3h_ci: tuple[float, float] | None
    convergence: float | None  # |change of mpm_3h (or p_at_e)| when the last quarter of the record is added, relative


def _fit(x: np.ndarray) -> tuple[float, float]:
    """GPD (location 0) by probability-weighted moments (Hosking & Wallis 1987): closed form,
    so the bootstrap of 40 probes costs milliseconds; valid for shape < 0.5. Returns (xi, sigma)."""
    xs = np.sort(x)
    n = len(xs)
    a0 = xs.mean()
    a1 = float(np.sum((n - np.arange(1, n + 1)) / (n - 1) * xs) / n)
    k = a0 / (a0 - 2 * a1) - 2.0
    sigma = 2 * a0 * a1 / (a0 - 2 * a1)
    return float(-k), float(sigma)


def _levels(c, scale, u, e_target, n_storm):
    p_e = u + sps.genpareto.isf(e_target, c, 0.0, scale)
    mpm = u + sps.genpareto.isf(1.0 / n_storm, c, 0.0, scale) if n_storm and n_storm > 1 else None
    return float(p_e), (float(mpm) if mpm is not None else None)


def gpd(peaks, threshold: float, *, e_target: float = 0.01, impacts_per_storm: float | None = None,
        times=None, bootstrap: int = 200, seed: int = 0, min_n: int = 10) -> GpdFit | None:
    """Fit a GPD to ``peaks - threshold`` (probability-weighted moments, location 0); None below ``min_n``.

    ``impacts_per_storm``: the expected number of impacts in 3 hours (for the most probable
    maximum: the level exceeded once in that many impacts). ``times`` (peak times) orders
    the record for the convergence indicator.
    """
    p = np.asarray(peaks, dtype=float)
    x = p - threshold
    x = x[x >= 0]
    if len(x) < min_n:
        return None
    c, scale = _fit(x)
    p_e, mpm = _levels(c, scale, threshold, e_target, impacts_per_storm)
    ci_e = ci_m = None
    if bootstrap:
        rng = np.random.default_rng(seed)
        est = []
        for _ in range(bootstrap):
            xb = rng.choice(x, size=len(x), replace=True)
            if np.ptp(xb) == 0:
                continue
            est.append(_levels(*_fit(xb), threshold, e_target, impacts_per_storm))
        if est:
            e = np.array([a for a, _ in est])
            ci_e = (float(np.quantile(e, 0.05)), float(np.quantile(e, 0.95)))
            if mpm is not None:
                m = np.array([b for _, b in est])
                ci_m = (float(np.quantile(m, 0.05)), float(np.quantile(m, 0.95)))
    conv = None
    if times is not None:
        t = np.asarray(times, dtype=float)[p - threshold >= 0]
        early = x[t <= t.min() + 0.75 * (t.max() - t.min())]
        if len(early) >= min_n and len(early) < len(x):
            pe2, mpm2 = _levels(*_fit(early), threshold, e_target, impacts_per_storm)
            ref, old = (mpm, mpm2) if mpm is not None else (p_e, pe2)
            conv = abs(ref - old) / abs(ref) if ref else None
    return GpdFit(c, scale, len(x), p_e, ci_e, mpm, ci_m, conv)


@dataclass
class ProbeRow:
    probe: str
    count: int
    max: float
    k_ave: dict[int, float]
    m_ave: dict[int, float]
    gpd: GpdFit | None = None

    def as_dict(self) -> dict:
        d = {"probe": self.probe, "count": self.count, "max": self.max,
             **{f"k_ave_{k}": v for k, v in self.k_ave.items()}, **{f"m_ave_{m}": v for m, v in self.m_ave.items()}}
        if self.gpd is not None:
            g = self.gpd
            d.update(gpd_shape=g.shape, gpd_scale=g.scale, gpd_n=g.n, p_at_e=g.p_at_e, p_at_e_ci=g.p_at_e_ci,
                     mpm_3h=g.mpm_3h, mpm_3h_ci=g.mpm_3h_ci, convergence=g.convergence)
        return d


def probe_row(name: str, peaks, *, threshold: float | None = None, times=None, storm_fraction: float | None = None,
              bootstrap: int = 200, e_target: float = 0.01) -> ProbeRow:
    """One row of Tables 4-6 (+ the GPD fit when ``threshold`` is given). ``storm_fraction``:
    observed (post warm-up) duration / 3 hours, both at ship scale."""
    p = np.asarray(peaks, dtype=float)
    row = ProbeRow(name, len(p), float(p.max()) if len(p) else 0.0, {k: k_ave(p, k) for k in K_LIST},
                   {m: m_ave(p, m) for m in M_LIST})
    if threshold is not None:
        per_storm = len(p) / storm_fraction if storm_fraction else None
        row.gpd = gpd(p, threshold, e_target=e_target, impacts_per_storm=per_storm, times=times, bootstrap=bootstrap)
    return row


def format_table(rows: list[ProbeRow], unit: str = "bar") -> str:
    """The layout of the paper's Tables 4-6."""
    head = ["Probe", "Peak Nb. #"] + [f"K-Ave {k} ({unit})" for k in K_LIST] + [f"M-Ave {m} ({unit})" for m in M_LIST]
    w = max([len(head[0])] + [len(r.probe) for r in rows])
    lines = ["  ".join([head[0].ljust(w)] + [h.rjust(len(h)) for h in head[1:]])]
    for r in rows:
        vals = [str(r.count)] + [f"{r.k_ave[k]:.1f}" for k in K_LIST] + [f"{r.m_ave[m]:.1f}" for m in M_LIST]
        lines.append("  ".join([r.probe.ljust(w)] + [v.rjust(len(h)) for v, h in zip(vals, head[1:])]))
    return "\n".join(lines)

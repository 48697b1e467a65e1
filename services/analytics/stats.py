"""Per-probe statistics of the impacts: eq. (8), the K-Ave and M-Ave of Tables 4-6, and a
generalized Pareto fit of the exceedances (beyond the paper). Pressures in, pressures out,
in whatever unit they come (the reports use bar at ship scale)."""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy import stats as sps

from services.wire.models import RELIABILITY_FLAGS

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


MIN_FIT = 10  # exceedances below which no GPD is fitted
CONVERGED_WITHIN = 0.05  # the 3-hour maximum moved less than this when the last quarter was added
PWM_SHAPE_LIMIT = 0.5  # probability-weighted moments exist only for shape < 0.5
SHAPE_WARN = 0.4  # warn from here on


def flagged(flags) -> bool:
    """An impact's flags include a reliability one (Table 3 limits, or capped)."""
    return any(f in flags for f in RELIABILITY_FLAGS)


@dataclass
class GpdFit:
    shape: float  # xi (scipy's c) of the fit the levels come from
    scale: float  # sigma [pressure unit]
    n: int  # exceedances fitted
    p_at_e: float  # pressure exceeded by one impact in 1/e_target [unit]
    p_at_e_ci: tuple[float, float] | None  # 90% bootstrap interval
    mpm_3h: float | None  # most probable maximum of a 3-hour storm [unit]
    mpm_3h_ci: tuple[float, float] | None
    convergence: float | None  # |change of mpm_3h (or p_at_e)| when the last quarter of the record is added, relative
    method: str = "pwm"  # "pwm" (probability-weighted moments) or "ml" (maximum likelihood, when PWM is invalid)
    pwm: tuple[float, float] | None = None  # (xi, sigma) by probability-weighted moments; None when they do not exist
    ml: tuple[float, float] | None = None  # (xi, sigma) by scipy's maximum likelihood (location 0); None if not run
    p_at_e_ml: float | None = None
    mpm_3h_ml: float | None = None
    warnings: list[str] = field(default_factory=list)


def _fit(x: np.ndarray) -> tuple[float, float]:
    """GPD (location 0) by probability-weighted moments (Hosking & Wallis 1987): closed form,
    so the bootstrap of 40 probes costs milliseconds; valid for shape < 0.5 (beyond, the
    moments do not exist and sigma comes out <= 0). Returns (xi, sigma)."""
    xs = np.sort(x)
    n = len(xs)
    a0 = xs.mean()
    a1 = float(np.sum((n - np.arange(1, n + 1)) / (n - 1) * xs) / n)
    if a0 - 2 * a1 <= 0:
        return math.inf, math.nan
    k = a0 / (a0 - 2 * a1) - 2.0
    sigma = 2 * a0 * a1 / (a0 - 2 * a1)
    return float(-k), float(sigma)


def _fit_ml(x: np.ndarray) -> tuple[float, float] | None:
    """GPD (location 0) by maximum likelihood (scipy); None when the optimiser fails."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            c, _loc, scale = sps.genpareto.fit(x, floc=0.0)
        except (ValueError, RuntimeError, FloatingPointError):
            return None
    return (float(c), float(scale)) if np.isfinite(c) and scale > 0 else None


def _valid(fit: tuple[float, float]) -> bool:
    return fit[0] < PWM_SHAPE_LIMIT and fit[1] > 0


def bootstrap_fits(x: np.ndarray, method: str, resamples: int, seed: int = 0) -> list[tuple[float, float]]:
    """(xi, sigma) of the fit ``method`` ("pwm" or "ml") on each resample of the excesses ``x``
    (resamples without a valid fit left out)."""
    fitter = _fit if method == "pwm" else _fit_ml
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(resamples):
        xb = rng.choice(x, size=len(x), replace=True)
        if np.ptp(xb) == 0:
            continue
        fb = fitter(xb)
        if fb is not None and (method == "ml" or _valid(fb)):
            out.append(fb)
    return out


def _levels(c, scale, u, e_target, n_storm):
    p_e = u + sps.genpareto.isf(e_target, c, 0.0, scale)
    mpm = u + sps.genpareto.isf(1.0 / n_storm, c, 0.0, scale) if n_storm and n_storm > 1 else None
    return float(p_e), (float(mpm) if mpm is not None else None)


def gpd(peaks, threshold: float, *, e_target: float = 0.01, impacts_per_storm: float | None = None,
        times=None, bootstrap: int = 200, seed: int = 0, min_n: int = MIN_FIT, ml: bool = True) -> GpdFit | None:
    """Fit a GPD to ``peaks - threshold`` (location 0); None below ``min_n``, or when neither
    fit exists.

    Probability-weighted moments give the levels while the shape is below 0.5 (their
    validity limit); there maximum likelihood (``ml``) takes over. With ``ml`` the ML fit is
    always run as a cross-check and its levels kept next to the PWM ones; a warning says
    when the shape nears the limit or the two fits disagree beyond the 90 % interval.
    ``impacts_per_storm``: the expected number of impacts in 3 hours (for the most probable
    maximum: the level exceeded once in that many impacts). ``times`` (peak times) orders
    the record for the convergence indicator.
    """
    p = np.asarray(peaks, dtype=float)
    x = p - threshold
    x = x[x >= 0]
    if len(x) < min_n:
        return None
    pwm = _fit(x)
    mlf = _fit_ml(x) if ml or not _valid(pwm) else None
    notes: list[str] = []
    if _valid(pwm) and (mlf is None or mlf[0] < PWM_SHAPE_LIMIT):
        method, fitter, (c, scale) = "pwm", _fit, pwm
        top = max(pwm[0], mlf[0] if mlf else -math.inf)
        if top >= SHAPE_WARN:
            notes.append(f"GPD shape {pwm[0]:.2f} near the 0.5 limit of probability-weighted moments"
                         + (f" (maximum likelihood: {mlf[0]:.2f})" if mlf else ""))
    elif mlf is not None:
        method, fitter, (c, scale) = "ml", _fit_ml, mlf
        got = f"{pwm[0]:.2f}" if _valid(pwm) else ">= 0.5"
        notes.append(f"GPD shape {mlf[0]:.2f} by maximum likelihood ({got} by probability-weighted moments, which "
                     f"hold only below 0.5): the maximum-likelihood fit is used")
    else:
        return None
    p_e, mpm = _levels(c, scale, threshold, e_target, impacts_per_storm)
    ci_e = ci_m = None
    if bootstrap:
        est = [_levels(*fb, threshold, e_target, impacts_per_storm) for fb in bootstrap_fits(x, method, bootstrap, seed)]
        if est:
            e = np.array([a for a, _ in est])
            ci_e = (float(np.quantile(e, 0.05)), float(np.quantile(e, 0.95)))
            if mpm is not None:
                m = np.array([b for _, b in est])
                ci_m = (float(np.quantile(m, 0.05)), float(np.quantile(m, 0.95)))
    p_e_ml = mpm_ml = None
    if mlf is not None:
        p_e_ml, mpm_ml = _levels(*mlf, threshold, e_target, impacts_per_storm)
        if method == "pwm" and ci_e is not None and not ci_e[0] <= p_e_ml <= ci_e[1]:
            notes.append(f"maximum likelihood gives P(E) {p_e_ml:.3g}, outside the 90 % interval of the "
                         f"probability-weighted fit ({ci_e[0]:.3g}-{ci_e[1]:.3g})")
    conv = None
    if times is not None:
        t = np.asarray(times, dtype=float)[p - threshold >= 0]
        early = x[t <= t.min() + 0.75 * (t.max() - t.min())]
        if len(early) >= min_n and len(early) < len(x):
            fe = fitter(early)
            if fe is not None and (method == "ml" or _valid(fe)):
                pe2, mpm2 = _levels(*fe, threshold, e_target, impacts_per_storm)
                ref, old = (mpm, mpm2) if mpm is not None else (p_e, pe2)
                conv = abs(ref - old) / abs(ref) if ref else None
    return GpdFit(c, scale, len(x), p_e, ci_e, mpm, ci_m, conv, method, pwm if _valid(pwm) else None, mlf,
                  p_e_ml, mpm_ml, notes)


@dataclass
class Headline:
    """What the user came for, per probe: n, max, P at E, the most probable 3-hour maximum
    with its 90 % interval, the convergence figure and a plain verdict. ``why`` names, for
    each value that is None, the reason it cannot be computed."""

    n: int
    max: float | None
    p_at_e: float | None
    p_at_e_ci: tuple[float, float] | None
    mpm_3h: float | None
    mpm_3h_ci: tuple[float, float] | None
    convergence: float | None
    verdict: str
    why: dict[str, str] = field(default_factory=dict)

    def as_dict(self) -> dict:
        return asdict(self)


def headline(peaks, fit: GpdFit | None, *, record_h: float, storm_h: float = STORM_S / 3600, min_n: int = MIN_FIT,
             converged_within: float = CONVERGED_WITHIN) -> Headline:
    p = np.asarray(peaks, dtype=float)
    n = len(p)
    rec = f"record {record_h:.2g} h of {storm_h:g} h"
    why: dict[str, str] = {}
    if n == 0:
        why["max"] = "no impacts"
    if fit is None:
        reason = f"n < {min_n}: no fit" if n < min_n else "no GPD fit exists for these peaks"
        for k in ("p_at_e", "p_at_e_ci", "mpm_3h", "mpm_3h_ci", "convergence"):
            why[k] = reason
        return Headline(n, float(p.max()) if n else None, None, None, None, None, None,
                        f"{rec}: not converged ({reason})", why)
    if fit.p_at_e_ci is None:
        why["p_at_e_ci"] = "no bootstrap (live figures; the final ones have it)"
    if fit.mpm_3h is None:
        why["mpm_3h"] = why["mpm_3h_ci"] = "no record length after the warm-up" if record_h <= 0 \
            else "fewer than one impact per 3 hours"
    elif fit.mpm_3h_ci is None:
        why["mpm_3h_ci"] = why.get("p_at_e_ci", "no bootstrap")
    if fit.convergence is None:
        why["convergence"] = f"n < {min_n} in the first 3/4"
        verdict = f"{rec}: convergence unknown (fewer than {min_n} impacts in the first 3/4 of the record)"
    elif fit.convergence > converged_within:
        what = "3-h max" if fit.mpm_3h is not None else "P(E)"
        verdict = f"{rec}: not converged ({what} moved {fit.convergence * 100:.1f}% with the last quarter)"
    else:
        verdict = f"{rec}: converged to {converged_within:.0%} ({fit.convergence * 100:.1f}% with the last quarter)"
    return Headline(n, float(p.max()), fit.p_at_e, fit.p_at_e_ci, fit.mpm_3h, fit.mpm_3h_ci, fit.convergence,
                    verdict, why)


@dataclass
class ProbeRow:
    probe: str
    count: int
    max: float
    k_ave: dict[int, float]
    m_ave: dict[int, float]
    gpd: GpdFit | None = None
    headline: Headline | None = None
    flagged: dict[str, int] = field(default_factory=dict)  # impacts per reliability flag
    clean: Headline | None = None  # the headline without the flagged impacts

    def as_dict(self) -> dict:
        d = {"probe": self.probe, "count": self.count, "max": self.max,
             **{f"k_ave_{k}": v for k, v in self.k_ave.items()}, **{f"m_ave_{m}": v for m, v in self.m_ave.items()}}
        if self.gpd is not None:
            g = self.gpd
            d.update(gpd_shape=g.shape, gpd_scale=g.scale, gpd_n=g.n, p_at_e=g.p_at_e, p_at_e_ci=g.p_at_e_ci,
                     mpm_3h=g.mpm_3h, mpm_3h_ci=g.mpm_3h_ci, convergence=g.convergence, gpd_method=g.method,
                     gpd_shape_ml=g.ml[0] if g.ml else None, p_at_e_ml=g.p_at_e_ml, mpm_3h_ml=g.mpm_3h_ml,
                     fit_warnings=list(g.warnings))
        if self.headline is not None:
            d["headline"] = self.headline.as_dict()
        if self.clean is not None:
            d["clean"] = self.clean.as_dict()
        d["flagged"] = dict(self.flagged)
        return d


def probe_row(name: str, peaks, *, threshold: float | None = None, times=None, storm_fraction: float | None = None,
              bootstrap: int = 200, e_target: float = 0.01, flags=None, ml: bool = True) -> ProbeRow:
    """One row of Tables 4-6 (+ the GPD fit and the headline when ``threshold`` is given).
    ``storm_fraction``: observed (post warm-up) duration / 3 hours, both at ship scale.
    ``flags``: each peak's flags; the reliability ones are counted, and the headline is
    computed again without the flagged peaks."""
    p = np.asarray(peaks, dtype=float)
    row = ProbeRow(name, len(p), float(p.max()) if len(p) else 0.0, {k: k_ave(p, k) for k in K_LIST},
                   {m: m_ave(p, m) for m in M_LIST})
    flags = [()] * len(p) if flags is None else list(flags)
    row.flagged = {f: sum(f in fl for fl in flags) for f in RELIABILITY_FLAGS}
    if threshold is None:
        return row
    record_h = (storm_fraction or 0.0) * STORM_S / 3600
    t = None if times is None else np.asarray(times, dtype=float)

    def fit(keep) -> tuple[GpdFit | None, Headline]:
        pk = p[keep]
        g = gpd(pk, threshold, e_target=e_target, impacts_per_storm=len(pk) / storm_fraction if storm_fraction else None,
                times=None if t is None else t[keep], bootstrap=bootstrap, ml=ml)
        return g, headline(pk, g, record_h=record_h)

    row.gpd, row.headline = fit(slice(None))
    ok = np.array([not flagged(fl) for fl in flags], dtype=bool)
    row.clean = row.headline if ok.all() else fit(ok)[1]
    return row

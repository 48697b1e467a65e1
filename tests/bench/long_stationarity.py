"""Stationarity of a long run (issue 34 item 3): the impact rate, the peak distribution and the
running mean of the kinetic energy, first third against last third.

    python -m tests.bench.long_stationarity RUN_DIR SERIES_CSV --out DIR [--threshold-bar 1.25]

RUN_DIR is a ``slosh run`` directory (its ``probes.h5``; the impacts are found by the analytics
engine, ``slosh pot``'s, at the given ship-scale threshold), SERIES_CSV the ``series.csv`` that
``slosh validate --long`` wrote for it. Writes ``DIR/stationarity.json`` and
``DIR/impacts.png`` (impacts per 20 s window of simulated time, all probes and the busiest).
The peak distributions of the two thirds are compared with a two-sample Kolmogorov-Smirnov test
(the p-value: small means they differ); the impact rates by their counts' Poisson interval.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np
from scipy import stats as sps

from services.analytics.core import BAR, Settings
from services.analytics.offline import analyse

WINDOW = 20.0  # [s, simulated]


def _rate(n: int, span: float) -> dict:
    lo = sps.chi2.ppf(0.025, 2 * n) / 2 if n else 0.0
    hi = sps.chi2.ppf(0.975, 2 * n + 2) / 2
    return {"impacts": n, "span_s": span, "per_100s": 100 * n / span, "per_100s_95": [100 * lo / span, 100 * hi / span]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("series", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--threshold-bar", type=float, default=1.25, help="ship-scale threshold (default 1.25)")
    ap.add_argument("--warmup", type=float, help="warm-up [s, simulated] (default the record's)")
    a = ap.parse_args(argv)
    job = analyse(a.run / "probes.h5", Settings(threshold_ship_pa=a.threshold_bar * BAR, warmup=a.warmup))
    imp = [i for i in job.impacts if "warmup" not in i.flags]
    with a.series.open() as f:
        rows = list(csv.DictReader(f))
    t = np.array([float(r["t"]) for r in rows])
    ke = np.array([float(r["kinetic_J"]) for r in rows])
    t0, t1 = float(job.settings.config(job.info).warmup), float(t[-1])
    if t1 <= t0:
        raise SystemExit(f"the series ends at t = {t1:g} s, inside the warm-up ({t0:g} s): give --warmup")
    third = (t1 - t0) / 3.0
    first, last = (t0, t0 + third), (t1 - third, t1)

    def inside(x, span):
        return [i for i in x if span[0] <= i.t_peak < span[1]]

    probes = sorted({i.probe for i in imp}, key=lambda p: -sum(1 for i in imp if i.probe == p))
    busiest = probes[0] if probes else None
    out = {"run": str(a.run), "threshold_bar_ship": a.threshold_bar, "warmup_s": t0, "t_end_s": t1,
           "thirds_s": [first, last], "impacts_total": len(imp), "busiest_probe": busiest}
    for name, sel in (("all probes", imp), (f"busiest ({busiest})", [i for i in imp if i.probe == busiest])):
        a1, a3 = inside(sel, first), inside(sel, last)
        p1, p3 = [i.p_max * job.info.lam / BAR for i in a1], [i.p_max * job.info.lam / BAR for i in a3]  # ship scale (Froude)
        ks = sps.ks_2samp(p1, p3) if len(p1) >= 3 and len(p3) >= 3 else None
        out[name] = {"first_third": {**_rate(len(a1), third), "peak_bar_ship_median": float(np.median(p1)) if p1 else None},
                     "last_third": {**_rate(len(a3), third), "peak_bar_ship_median": float(np.median(p3)) if p3 else None},
                     "peaks_ks_pvalue": float(ks.pvalue) if ks else None}
    k1, k3 = ke[(t >= first[0]) & (t < first[1])], ke[(t >= last[0]) & (t <= last[1])]
    out["kinetic_J"] = {"first_third_mean": float(k1.mean()), "last_third_mean": float(k3.mean()),
                        "ratio_last_first": float(k3.mean() / k1.mean()),
                        "welch_pvalue": float(sps.ttest_ind(k1, k3, equal_var=False).pvalue)}
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "stationarity.json").write_text(json.dumps(out, indent=2) + "\n")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # bins over the span counted (impacts in the warm-up are not), equal, about WINDOW s each, the last ending at t1
    edges = np.linspace(t0, t1, max(1, int(round((t1 - t0) / WINDOW))) + 1)
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax[0].hist([i.t_peak for i in imp], bins=edges, histtype="step", lw=1.2, label="all probes")
    if busiest:
        ax[0].hist([i.t_peak for i in imp if i.probe == busiest], bins=edges, histtype="step", lw=1.2, label=busiest)
    for span in (first, last):
        ax[0].axvspan(*span, color="0.9", zorder=0)
    ax[0].axvline(t0, color="k", ls=":", lw=0.8, label="warm-up end")
    ax[0].set_ylabel(f"impacts per {edges[1] - edges[0]:.3g} s\n(> {a.threshold_bar:g} bar ship)")
    ax[0].set_xlim(0.0, t1)
    ax[0].legend(loc="upper left")
    ax[1].plot(t, ke, lw=0.6, label="kinetic energy")
    w = 20
    if len(ke) > w:
        ax[1].plot(t[w - 1:], np.convolve(ke, np.ones(w) / w, mode="valid"), lw=1.5, label=f"running mean ({w} s)")
    ax[1].set_ylabel("kinetic energy [J/m or J]")
    ax[1].set_xlabel("t [s, simulated]")
    ax[1].legend(loc="upper left")
    name = a.run.parent.name if a.run.name == "run" else a.run.name
    fig.suptitle(f"{name}: impacts and kinetic energy; shaded: first and last thirds after the warm-up")
    fig.tight_layout()
    fig.savefig(a.out / "impacts.png", dpi=110)
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""``slosh report``: PNG figures like the paper's and a Markdown summary embedding them.

Figures: peak sequences of the four most critical probes (Fig. 14; "critical" = largest
K-Ave 3, then count), peak vs rise time at model scale (Fig. 15), probability of
exceedance on a log axis (Fig. 17), the largest impact enlarged with its rise and decay
marked both ways (Fig. 11), and impact count, K-Ave 3 and M-Ave 3 on the unfolded tank
walls (Figs. 33-35; probes ordered around the section, unfolded by the distance between
neighbours).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from services.analytics import headline, stats  # noqa: E402
from services.analytics.core import BAR, JobAnalysis  # noqa: E402
from services.analytics.offline import open_record  # noqa: E402


def critical(job: JobAnalysis, rows, n: int = 4) -> list[str]:
    ranked = sorted((r for r in rows if r.count), key=lambda r: (r.k_ave[3], r.count), reverse=True)
    return [r.probe for r in ranked[:n]]


def _fig_sequences(job, probes, out: Path) -> Path:
    fig, axes = plt.subplots(len(probes), 1, figsize=(8, 2.2 * len(probes)), sharex=True, squeeze=False)
    ts = job.info.time_scale
    for ax, name in zip(axes[:, 0], probes):
        sel = [i for i in job.impacts if i.probe == name]
        t = [i.t_peak * ts for i in sel]
        p = [job.info.to_bar_ship(i.p_max) for i in sel]
        ax.vlines(t, 0, p, lw=1)
        ax.plot(t, p, "o", ms=3)
        ax.axhline(job.settings.threshold_ship_pa / BAR, color="grey", ls="--", lw=0.8)
        ax.axvspan(0, job.cfg.warmup * ts, color="0.9", label="warm-up")
        ax.set_ylabel(f"{name}\nP [bar]")
    axes[-1, 0].set_xlabel("time [s, ship scale]")
    axes[0, 0].set_title("Peak sequences of the most critical probes (ship scale)")
    return _save(fig, out / "peak-sequences.png")


def _fig_rise(job, probes, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for name in probes:
        sel = [i for i in job.impacts if i.probe == name and i.rise_half is not None]
        ax.plot([i.rise_half * 1e3 for i in sel], [i.p_max / 1e3 for i in sel], "o", ms=4, label=name)
    ax.set_xlabel("rise time from P_max/2 [ms, model scale]")
    ax.set_ylabel("P_max [kPa, model scale]")
    ax.set_title("Pressure peak vs rise time (model scale)")
    ax.legend()
    return _save(fig, out / "peak-vs-rise.png")


def _fig_exceedance(job, probes, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for name in probes:
        p, _ = job.peaks(name)
        lev, e = stats.exceedance(p)
        ax.semilogy(lev, e, "o-", ms=3, label=f"{name} (n = {len(p)})")
    ax.set_xlabel("P_max [bar, ship scale]")
    ax.set_ylabel("probability of exceedance E, eq. (8)")
    ax.set_title("Probability of exceedance (ship scale)")
    ax.legend()
    return _save(fig, out / "exceedance.png")


def _fig_enlarged(job, source, out: Path) -> Path | None:
    if not job.impacts or source is None:
        return None
    imp = max(job.impacts, key=lambda i: i.p_max)
    info, batches = open_record(source)
    j = info.probes.index(imp.probe)
    dt = job.info.dt * job.info.probe_every
    w = max(4 * imp.duration, 40 * dt)
    tt, pp = [], []
    for step, t, p, _e in batches:
        m = (t >= imp.t_peak - w) & (t <= imp.t_peak + w)
        tt.append(t[m])
        pp.append(p[m, j])
    t = np.concatenate(tt) * job.info.time_scale * 1e3
    dyn = (np.concatenate(pp) - imp.p_static) * job.info.lam / BAR
    fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=False)
    tp = imp.t_peak * job.info.time_scale * 1e3
    pmax, thr = job.info.to_bar_ship(imp.p_max_raw), job.settings.threshold_ship_pa / BAR
    for ax, (level, rise, decay, label) in zip(axes, ((pmax / 2, imp.rise_half, imp.decay_half, "P_max/2"),
                                                      (thr, imp.rise_threshold, imp.decay_threshold, "P_threshold"))):
        ts = job.info.time_scale * 1e3
        left = 4 * max(rise or 0.0, 10 * dt) * ts
        right = 1.3 * max(decay or 0.0, 10 * dt) * ts
        keep = (t >= tp - left) & (t <= tp + right)
        ax.set_xlim(tp - left, tp + right)
        ax.plot(t[keep], dyn[keep], ".-", lw=1, ms=3)
        ax.axhline(level, color="C1", ls="--", lw=0.8, label=label)
        ax.axhline(pmax, color="C3", ls=":", lw=0.8, label="P_max")
        if rise is not None:
            ax.axvspan(tp - rise * ts, tp, color="C2", alpha=0.2, label=f"rise {rise * ts:.1f} ms")
        if decay is not None:
            ax.axvspan(tp, tp + decay * ts, color="C4", alpha=0.2, label=f"decay {decay * ts:.1f} ms")
        ax.set_ylabel("P - static [bar, ship]")
        ax.legend(fontsize=8)
    axes[0].set_title(f"Largest impact: {imp.probe} at t = {imp.t_peak * job.info.time_scale:.2f} s (ship scale)")
    axes[1].set_xlabel("time [ms, ship scale] (each panel zoomed to its rise and decay)")
    return _save(fig, out / "enlarged-impact.png")


def _unfold(job) -> np.ndarray:
    """An along-the-wall coordinate per probe [m, ship]: probes ordered by angle around the
    section's centre, unfolded by the distance between neighbours."""
    yz = np.array([(p[1], p[2]) for p in job.info.positions])
    c = yz.mean(axis=0)
    order = np.argsort(np.arctan2(yz[:, 1] - c[1], yz[:, 0] - c[0]))
    s = np.zeros(len(yz))
    s[order[1:]] = np.cumsum(np.linalg.norm(np.diff(yz[order], axis=0), axis=1))
    return s * job.info.lam


def _fig_maps(job, rows, out: Path) -> Path:
    s = _unfold(job)
    x = np.array([p[0] for p in job.info.positions]) * job.info.lam
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for ax, (vals, label) in zip(axes, (([r.count for r in rows], "impact count"),
                                        ([r.k_ave[3] for r in rows], "K-Ave 3 [bar, ship]"),
                                        ([r.m_ave[3] for r in rows], "M-Ave 3 [bar, ship]"))):
        sc = ax.scatter(s, x, c=vals, s=140, marker="s", cmap="inferno_r", edgecolors="k")
        fig.colorbar(sc, ax=ax, label=label)
        for si, xi, r in zip(s, x, rows):
            ax.annotate(r.probe, (si, xi), fontsize=6, ha="center", va="bottom", xytext=(0, 6), textcoords="offset points")
        ax.set_ylabel("x [m, ship]")
    axes[-1].set_xlabel("along the walls, unfolded around the section [m, ship scale]")
    axes[0].set_title("Impacts on the unfolded tank walls")
    return _save(fig, out / "wall-maps.png")


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_report(job: JobAnalysis, source, out: Path, rows=None, bootstrap: int = 200) -> Path:
    """Figures and ``report.md`` (the headline first, then Tables 4-6 and the figures).
    ``rows``: the statistics already computed (the live service's final ones); else they are
    computed here with ``bootstrap`` resamples."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = job.rows(bootstrap=bootstrap) if rows is None else rows
    msg = job.stats_msg(job.info.name, rows, final=True)
    probes = critical(job, rows) or job.info.probes[:4]
    figs = [("Peak sequences (cf. Fig. 14)", _fig_sequences(job, probes, out)),
            ("Peak vs rise time, model scale (cf. Fig. 15)", _fig_rise(job, probes, out)),
            ("Probability of exceedance (cf. Fig. 17)", _fig_exceedance(job, probes, out)),
            ("The largest impact, rise and decay both ways (cf. Fig. 11)", _fig_enlarged(job, source, out)),
            ("Count, K-Ave 3 and M-Ave 3 on the unfolded walls (cf. Figs. 33-35)", _fig_maps(job, rows, out))]
    i = job.info
    md = [f"# Impact report: {i.name}", "",
          f"{len(job.impacts)} impacts; threshold {job.settings.threshold_ship_pa / BAR:g} bar at ship scale "
          f"(lambda = {i.lam:g}); warm-up {job.cfg.warmup:g} s simulated excluded from the statistics; "
          f"analysed to t = {job.t_last:.4g} s simulated ({job.t_last * i.time_scale:.4g} s ship); "
          f"record after the warm-up {job.record_h:.2g} h of the {stats.STORM_S / 3600:g}-hour storm.", "",
          "## Headline (bar, ship scale)", "",
          f"P(E) and the {stats.STORM_S / 3600:g}-hour most probable maximum from a generalized Pareto fit of the "
          f"peaks over the threshold (90 % bootstrap intervals); no fit below n = {stats.MIN_FIT}. flagged: impacts "
          "beyond the weakly-compressible reliability limit / the water-hammer limit / capped (Table 3).", "",
          headline.markdown(msg), ""]
    notes = list(msg.warnings) + [f"{r.probe}: {w}" for r in msg.rows for w in r.fit_warnings]
    md += [f"- warning: {n}" for n in notes] + ([""] if notes else [])
    md += ["## Tables 4-6 layout (bar, ship scale)", "", "```", headline.tables_4_6(msg), "```", ""]
    for title, path in figs:
        if path is not None:
            md += [f"## {title}", "", f"![{title}]({path.name})", ""]
    (out / "report.md").write_text("\n".join(md))
    return out / "report.md"

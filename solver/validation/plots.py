"""The validation figures: measured against reference, resolutions overlaid."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)
import numpy as np  # noqa: E402


def standing_wave(series: dict, dims: int, T0: float, path: Path) -> None:
    """Mode amplitude over t/T (theory: undamped linear mode) and the per-period error."""
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(10, 7), height_ratios=(2, 1), constrained_layout=True)
    tt = np.linspace(0, max(s[0][-1] for s in series.values()), 2000)
    ax.plot(tt, np.cos(2 * math.pi * tt), color="0.6", lw=1.0, ls="--", label="linear theory (inviscid)")
    colors = plt.cm.viridis(np.linspace(0.0, 0.85, len(series)))
    for c, (hdr, (t, a, fit)) in zip(colors, series.items()):
        amp10 = math.exp(-fit.gamma * 10 * fit.period)
        ax.plot(t, a, color=c, lw=1.2,
                label=f"H/dr {hdr}: T error {100 * (fit.period / T0 - 1):+.2f} %, A(10T)/A0 = {amp10:.2f}")
        ax.plot(t, np.exp(-fit.gamma * t * T0), color=c, lw=0.8, ls=":")
        ax.plot(t, -np.exp(-fit.gamma * t * T0), color=c, lw=0.8, ls=":")
        bx.plot(np.arange(1, len(fit.periods) + 1), 100 * (fit.periods / T0 - 1), "o-", color=c, label=f"H/dr {hdr}")
    ax.set_xlabel("t / T_linear")
    ax.set_ylabel("mode-1 amplitude / initial")
    ax.set_title(f"Standing wave, {dims}D: first-mode free decay (dotted: fitted envelopes)")
    ax.legend(fontsize=8, loc="lower left")
    ax.grid(alpha=0.3)
    bx.axhspan(-1, 1, color="tab:green", alpha=0.12, label="tolerance +-1 %")
    bx.axhline(0, color="0.5", lw=0.8)
    bx.set_xlabel("period index")
    bx.set_ylabel("period error [%]")
    bx.legend(fontsize=8)
    bx.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def buchner(series: dict, exp: np.ndarray, dsph: np.ndarray, dc: dict, path: Path) -> None:
    """Wall pressure histories: P1 (0.2 H) against the experiment and delta-SPH at H/dx
    40/80/320; De Courcy et al. (2024)'s four sensors against their H/dx 400; runs overlaid."""
    from solver.validation.dam_break import DC_HISTORY, DE_COURCY, HISTORY

    fig = plt.figure(figsize=(12, 12), constrained_layout=True)
    grid = fig.add_gridspec(3, 2, height_ratios=(1.3, 1, 1))
    ax = fig.add_subplot(grid[0, :])
    small = [fig.add_subplot(grid[1 + j // 2, j % 2], sharex=ax) for j in range(4)]
    ax.plot(exp[:, 0], exp[:, 1], "o", ms=3, color="k", label="Buchner (2002) experiment (sensor at 0.16 m)")
    for col, hdx, ls in ((2, 40, "--"), (3, 80, "-."), (4, 320, ":")):
        ax.plot(dsph[:, 0], dsph[:, col], ls, color="0.45", lw=1.2, label=f"delta-SPH H/dx {hdx} (Marrone 2011)")
    colors = plt.cm.plasma(np.linspace(0.0, 0.8, len(series)))
    for c, (hdr, (t, p, pdc)) in zip(colors, series.items()):
        ax.plot(t, p, color=c, lw=1.0, label=f"slosh H/dr {hdr}")
        for j, bx in enumerate(small):
            bx.plot(t, pdc[:, j], color=c, lw=1.0, label=f"slosh H/dr {hdr}")
    for bx, (k, z) in zip(small, DE_COURCY.items()):
        bx.plot(dc[k][:, 0], dc[k][:, 1], "-", color="0.25", lw=1.6, label=f"De Courcy (2024) {k}, H/dx 400")
        bx.set_title(f"De Courcy's {k}: z = {1000 * z:g} mm, 8.4 mm face", fontsize=10)
    ax.set_title("Dam break, downstream wall: P1 read at z = 0.2 H = 0.12 m (9 mm face), as 2D simulations "
                 "compare with Buchner's P1", fontsize=10)
    for a, w in ((ax, HISTORY), *((b, DC_HISTORY) for b in small)):
        a.axvspan(*w, color="tab:blue", alpha=0.05, label=f"RMS window t* {w[0]:g}-{w[1]:g}")
        a.set_xlim(2.0, 6.0)
        a.set_ylabel("P* = p / (rho g H)")
        a.legend(fontsize=7, loc="upper right")
        a.grid(alpha=0.3)
    ax.set_ylim(-0.1, 1.4)
    for a in small[2:]:
        a.set_xlabel("t* = t sqrt(g/H)")
    fig.suptitle("Probes read the wall's load (output.probe_reading = wall-load)", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def martin_moyce(series: dict, path: Path) -> None:
    """Surge front against Martin & Moyce (1952) Table 2."""
    from solver.validation.dam_break import load_reference

    ref = load_reference("martin-moyce-1952-front.csv")
    fig, ax = plt.subplots(figsize=(8, 5.5), constrained_layout=True)
    ax.plot(ref[:, 0], ref[:, 1], "o", color="k", label="Martin & Moyce (1952)")
    colors = plt.cm.plasma(np.linspace(0.0, 0.8, len(series)))
    for c, (aodr, (T, Z)) in zip(colors, series.items()):
        ax.plot(T, Z, color=c, label=f"slosh a/dr {aodr}")
    ax.set_xlim(0, 2.6)
    ax.set_xlabel("T = t sqrt(2g/a)")
    ax.set_ylabel("Z = x_front / a")
    ax.set_title("Dam break: surge front")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)

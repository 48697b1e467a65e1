"""Colours for points, computed in numpy (Rerun has no colormap for points): a fixed,
labelled pressure scale in bar at ship scale."""

from __future__ import annotations

import numpy as np
from matplotlib import colormaps

#: 256-entry RGBA lookup table of the "turbo" map (perceptually ordered, high contrast)
LUT = (colormaps["turbo"](np.linspace(0.0, 1.0, 256)) * 255).astype(np.uint8)


def pressure_colors(p_bar: np.ndarray, vmax: float, vmin: float = 0.0) -> np.ndarray:
    """(n, 4) uint8 colours of pressures [bar, ship scale] on the fixed scale vmin..vmax."""
    k = np.clip((np.asarray(p_bar, dtype=np.float64) - vmin) / (vmax - vmin), 0.0, 1.0)
    return LUT[(k * 255).astype(np.int64)]


def legend_markdown(vmin: float, vmax: float) -> str:
    stops = np.linspace(vmin, vmax, 6)
    cells = " | ".join(f"{v:.3g}" for v in stops)
    return (f"**Particle pressure**, bar at ship scale, colour map *turbo*: dark blue = {vmin:g} bar, "
            f"dark red = {vmax:g} bar and above.\n\n| {cells} |\n|{'---|' * len(stops)}\n")

"""Colours for points, computed in numpy (Rerun has no colormap for points): a fixed,
labelled pressure scale in bar at ship scale, and its colour bar as an image."""

from __future__ import annotations

import numpy as np
from matplotlib import colormaps

CMAP = "turbo"  # perceptually ordered, high contrast
#: 256-entry RGBA lookup table of the map
LUT = (colormaps[CMAP](np.linspace(0.0, 1.0, 256)) * 255).astype(np.uint8)


def pressure_colors(p_bar: np.ndarray, vmax: float, vmin: float = 0.0) -> np.ndarray:
    """(n, 4) uint8 colours of pressures [bar, ship scale] on the fixed scale vmin..vmax."""
    k = np.clip((np.asarray(p_bar, dtype=np.float64) - vmin) / (vmax - vmin), 0.0, 1.0)
    return LUT[(k * 255).astype(np.int64)]


BAR_PX = (600, 100)  # the colour bar image (width, height) [px]


def colour_bar(vmin: float, vmax: float, width_px: int = BAR_PX[0], height_px: int = BAR_PX[1]) -> np.ndarray:
    """The scale of :func:`pressure_colors` as an (h, w, 3) uint8 image: the bar, its ticks in
    bar and the quantity, on the viewer's dark background."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure
    from matplotlib.cm import ScalarMappable

    dpi = 100
    fig = Figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi, facecolor="#0d1011")
    ax = fig.add_axes((0.03, 0.62, 0.90, 0.30))
    cb = fig.colorbar(ScalarMappable(Normalize(vmin, vmax), colormaps[CMAP]), cax=ax, orientation="horizontal",
                      extend="max")
    cb.set_label("particle pressure [bar, ship]; the arrow: above", color="#e0e0e0", fontsize=17)
    cb.ax.tick_params(colors="#e0e0e0", labelsize=17)
    cb.outline.set_edgecolor("#808080")
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()

"""The viewer layout, built in code (and saved as ``.rbl`` by ``slosh service viewer
--save-blueprint``). Top: the impact log (a tab beside it: the history), the tank, and on the
right the status, the colour bar, each impact's peak over time and the headline over the
record. Bottom: the headline table, wide enough for its columns, and the followed probes'
pressures in a trailing window (WINDOW_SHIP_S) on the colour bar's scale, with the motion.
The blueprint and selection panels start collapsed (the layout needs the width).

The time axis is ``sim_time`` (seconds at ship scale) and the cursor follows the newest data,
live and in a file (a recording opens at its end, with the particles and the last status)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun.blueprint as rrb
from rerun.blueprint.archetypes import TextLogColumns
from rerun.blueprint.encodings import TextLogColumn, TimelineColumn

from dashboards.colors import BAR_PX
from dashboards.entities import probe_path
from services.wire import models

APP_ID = "slosh"
WINDOW_SHIP_S = 60.0  # the probe plots' trailing window [s, ship scale]


def _eye(meta: models.Meta | None) -> rrb.EyeControls3D | None:
    """A camera that frames the tank: from the side for a 2D case (its plane is x = 0), from
    above a corner for a 3D one."""
    if meta is None:
        return None
    sec = np.array(meta.tank.section)
    lo, hi = sec.min(axis=0), sec.max(axis=0)
    size = float(max(hi - lo))
    if meta.dims == 2:
        c = np.array([0.0, *(0.5 * (lo + hi))])
        return rrb.EyeControls3D(position=c + [1.3 * size, 0.0, 0.0], look_target=c, eye_up=[0.0, 0.0, 1.0])
    L = meta.tank.length
    c = np.array([0.5 * L, *(0.5 * (lo + hi))])
    d = max(size, L)
    return rrb.EyeControls3D(position=c + np.array([-0.7, -1.0, 0.6]) * d, look_target=c, eye_up=[0.0, 0.0, 1.0])


def blueprint(meta: models.Meta | None = None, critical: list[str] | None = None, vmax_bar: float = 10.0
              ) -> rrb.Blueprint:
    # the probes and the motion: the last WINDOW_SHIP_S before the cursor; the impact peaks and
    # the headline: the whole record (each axis its own: linked, one window would zoom them all)
    trail = rrb.TimeRange(start=rrb.TimeRangeBoundary.cursor_relative(seconds=-WINDOW_SHIP_S),
                          end=rrb.TimeRangeBoundary.cursor_relative())
    window = rrb.VisibleTimeRange("sim_time", range=trail)
    recent = rrb.TimeAxis(link="Independent", view_range=trail)
    whole = rrb.TimeAxis(link="Independent", view_range=rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                                                                      end=rrb.TimeRangeBoundary.infinite()))
    series = [rrb.TimeSeriesView(origin=probe_path(n), name=f"{n} [bar]", axis_x=recent,
                                 axis_y=rrb.ScalarAxis(range=(0.0, vmax_bar), zoom_lock=False), time_ranges=window,
                                 plot_legend=rrb.PlotLegend(visible=False))
              for n in (critical or [])]
    motion = rrb.TimeSeriesView(origin="motion", name="Motion (model; hover: DOF)", time_ranges=window, axis_x=recent,
                                plot_legend=rrb.PlotLegend(visible=False))
    log = rrb.TextLogView(origin="impacts/events", name="Impacts (ship scale)", columns=TextLogColumns(
        timeline_columns=[TimelineColumn("sim_time"), TimelineColumn("step", visible=False)],
        text_log_columns=[TextLogColumn("LogLevel"), TextLogColumn("Body")]))
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Tabs(log, rrb.TextDocumentView(origin="impacts/history", name="Impact history")),
                rrb.Spatial3DView(origin="world", name="Tank (simulated scale; probes named on hover)",
                                  eye_controls=_eye(meta)),
                rrb.Vertical(
                    rrb.TextDocumentView(origin="status", name="Status"),
                    rrb.Spatial2DView(origin="legend", name="Colour scale", visual_bounds=rrb.VisualBounds2D(
                        x_range=(0.0, BAR_PX[0]), y_range=(0.0, BAR_PX[1]))),
                    rrb.TimeSeriesView(origin="impacts/peaks", name="Impact peaks [bar, ship]", axis_x=whole,
                                       plot_legend=rrb.PlotLegend(corner="LeftTop")),
                    rrb.TimeSeriesView(origin="headline", name="Headline vs record [bar] (largest of probes)",
                                       axis_x=whole,
                                       plot_legend=rrb.PlotLegend(corner="LeftTop")),
                    row_shares=[2.2, 1.2, 3, 2.4],
                ),
                column_shares=[2, 2.6, 2.4],
            ),
            rrb.Horizontal(
                rrb.TextDocumentView(origin="impacts/table", name="Statistics (the headline)"),
                *([rrb.Grid(*series, grid_columns=2)] if series else []),
                motion,
                column_shares=[5, 5, 2] if series else [5, 2],
            ),
            row_shares=[1, 1],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="sim_time", play_state="following"),
    )


def save(path: Path, meta: models.Meta | None = None, critical: list[str] | None = None) -> Path:
    blueprint(meta, critical).save(APP_ID, str(path))
    return Path(path)

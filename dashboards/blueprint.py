"""The viewer layout, built in code (and saved as ``.rbl`` by ``slosh service viewer
--save-blueprint``): the impact log and the counts where the eye lands first (top left),
the tank with particles and probes beside them, the probe series and motion below, the
status on the right."""

from __future__ import annotations

from pathlib import Path

import rerun.blueprint as rrb

from dashboards.entities import probe_path

APP_ID = "slosh"


def blueprint(critical: list[str] | None = None) -> rrb.Blueprint:
    series = [rrb.TimeSeriesView(origin=probe_path(n), name=f"{n} [bar, ship]") for n in (critical or [])]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.TextLogView(origin="impacts/events", name="Impacts"),
                rrb.Horizontal(rrb.BarChartView(origin="impacts/counts", name="Impact count per probe"),
                               rrb.BarChartView(origin="impacts/k_ave_3", name="K-Ave 3 per probe [bar]")),
                rrb.TextDocumentView(origin="impacts/table", name="Statistics"),
                row_shares=[3, 2, 2],
            ),
            rrb.Vertical(
                rrb.Spatial3DView(origin="world", name="Tank (simulated scale)"),
                rrb.Grid(*series, rrb.TimeSeriesView(origin="motion", name="Motion")) if series
                else rrb.TimeSeriesView(origin="motion", name="Motion"),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                rrb.TextDocumentView(origin="status", name="Status"),
                rrb.TextDocumentView(origin="legend", name="Colour scale"),
                rrb.TextDocumentView(origin="impacts/history", name="Impact history"),
                row_shares=[2, 1, 4],
            ),
            column_shares=[2, 3, 2],
        ),
        rrb.TimePanel(state="collapsed"),
        collapse_panels=False,
    )


def save(path: Path, critical: list[str] | None = None) -> Path:
    blueprint(critical).save(APP_ID, str(path))
    return Path(path)

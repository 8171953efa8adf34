"""``identify --rrd``: measured and re-simulated angles overlaid in a Rerun recording.

Entities (timeline ``sim_time``, the log's period index times the control period):

=========================  =========================================================  ====
``identify/roll``          measured (the log's roll_meas_deg), re-simulated (the       deg
                           windows' replay with the fitted plant, from each window's
                           fitted start state; it jumps at window starts; a closed-loop
                           fit: the one closed loop from the log's start)
``identify/pitch``         the same for pitch                                          deg
``identify/yaw``           the same for yaw (both wrapped to (-180, 180])              deg
``identify/residual``      re-simulated minus measured, roll, pitch, yaw               deg
``identify/window_start``  1 at the first period of each window (points)               1
``identify/report``        the printed report (TextDocument, static)
=========================  =========================================================  ====
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..quat import wrap_angle
from ..recording.document import TIMELINE, rrd_document, send_series
from .identification import Identification, format_report

APPLICATION_ID = "hover_twin_identify"
AXES = ("roll", "pitch", "yaw")
MEASURED_COLOR, SIMULATED_COLOR = (120, 120, 120), (230, 90, 20)
RESIDUAL_COLORS = ((220, 50, 50), (50, 160, 50), (50, 90, 220))


def write_overlay(ident: Identification, path: Path, report: str | None = None) -> None:
    """An .rrd at ``path``, written to a temporary name beside it and renamed when complete."""
    r = ident.result
    dt = ident.base.rates.control_dt
    (first, end), starts = r.replay_periods, r.replay_starts  # windows (open loop), or one closed loop from the log's start
    simulated = r.replayed_deg()
    t = np.arange(first, end) * dt
    measured = ident.log.angles_deg[first:end].copy()
    measured[:, 2] = np.degrees(wrap_angle(np.radians(measured[:, 2])))
    simulated[:, 2] = np.degrees(wrap_angle(np.radians(simulated[:, 2])))
    residual = simulated - measured
    residual[:, 2] = np.degrees(wrap_angle(np.radians(residual[:, 2])))
    blueprint = rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                *(
                    rrb.TimeSeriesView(
                        origin=f"identify/{a}", name=f"{a.capitalize()} [deg]", plot_legend=rrb.PlotLegend(visible=True)
                    )
                    for a in AXES
                ),
                rrb.TimeSeriesView(
                    origin="identify/residual", name="Re-simulated minus measured [deg]", plot_legend=rrb.PlotLegend(visible=True)
                ),
            ),
            rrb.TextDocumentView(origin="identify/report", name="Identification"),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE),
    )
    with rrd_document(path, APPLICATION_ID, f"identify {ident.log.path.name}", blueprint) as rec:
        for i, axis in enumerate(AXES):
            table = np.column_stack([measured[:, i], simulated[:, i]])
            send_series(rec, f"identify/{axis}", t, table, ["measured", "re-simulated"], [MEASURED_COLOR, SIMULATED_COLOR])
        send_series(rec, "identify/residual", t, residual, AXES, RESIDUAL_COLORS)
        starts = starts * dt
        rec.log("identify/window_start", rr.SeriesPoints(names=["window start"], colors=[(0, 0, 0)]), static=True)
        rec.send_columns(
            "identify/window_start",
            indexes=[rr.TimeColumn(TIMELINE, duration=starts)],
            columns=rr.Scalars.columns(scalars=np.ones(starts.size)),
        )
        rec.log("identify/report", rr.TextDocument(report if report is not None else format_report(ident)), static=True)

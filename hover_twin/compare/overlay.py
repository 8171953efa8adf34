"""``compare --rrd``: rig and twin in one Rerun recording.

Entities (timeline ``sim_time``, the log's time from its start):

========================  ==========================================================  ====
``compare/roll``          reference, rig (the log's encoder angle), twin (closed loop)  deg
``compare/pitch``         the same for pitch                                           deg
``compare/yaw``           the same for yaw                                             deg
``compare/difference``    twin minus rig, roll, pitch, yaw                             deg
``compare/rig_voltage``   the rig's V1..V4 (rotor order of the twin)                   V
``compare/twin_voltage``  the twin's V1..V4                                            V
``compare/report``        the Markdown report (TextDocument, static)
``compare/<axis>``        with ``--band``: also the band's 2.5 and 97.5 % quantiles     deg
========================  ==========================================================  ====
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..recording.document import TIMELINE, rrd_document, send_series
from .comparison import AXES, Comparison

APPLICATION_ID = "hover_twin_compare"
REFERENCE_COLOR, RIG_COLOR, TWIN_COLOR = (120, 120, 120), (31, 95, 191), (224, 96, 26)
AXIS_COLORS = ((220, 50, 50), (50, 160, 50), (50, 90, 220))
ROTOR_COLORS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40))


BAND_COLOR = (240, 170, 120)


def write_overlay(c: Comparison, path: Path, report: str, band=None) -> None:
    """An .rrd at ``path``, complete before it appears there."""
    n = c.difference_deg.shape[0]
    t = c.time_s
    blueprint = rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                *(rrb.TimeSeriesView(origin=f"compare/{a}", name=f"{a.capitalize()} [deg]", plot_legend=rrb.PlotLegend(visible=True)) for a in AXES),
                rrb.TimeSeriesView(origin="compare/difference", name="Twin minus rig [deg]", plot_legend=rrb.PlotLegend(visible=True)),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="compare/rig_voltage", name="Rig voltages [V]", plot_legend=rrb.PlotLegend(visible=True)),
                rrb.TimeSeriesView(origin="compare/twin_voltage", name="Twin voltages [V]", plot_legend=rrb.PlotLegend(visible=True)),
                rrb.TextDocumentView(origin="compare/report", name="Report"),
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE),
    )
    with rrd_document(path, APPLICATION_ID, f"compare {c.log.path.name}", blueprint) as rec:
        for i, axis in enumerate(AXES):
            table = np.column_stack([c.log.desired_deg[:n, i], c.log.angles_deg[:n, i], c.twin.euler_meas_deg[:n, i]])
            names, colors = ["reference", "rig", "twin"], [REFERENCE_COLOR, RIG_COLOR, TWIN_COLOR]
            if band is not None:  # the band's edges beside the twin (a time series view draws lines, not areas)
                m = min(n, band.time_s.size)
                table = np.column_stack([table[:m], band.lo_deg[:m, i], band.hi_deg[:m, i]])
                names, colors = names + ["band 2.5 %", "band 97.5 %"], colors + [BAND_COLOR, BAND_COLOR]
            send_series(rec, f"compare/{axis}", t[: table.shape[0]], table, names, colors)
        send_series(rec, "compare/difference", t, c.difference_deg, AXES, AXIS_COLORS)
        for entity, volts in (("compare/rig_voltage", c.log.voltage_V[:n]), ("compare/twin_voltage", c.twin.voltage_V[:n])):
            send_series(rec, entity, t, volts, [f"V{j}" for j in range(1, 5)], ROTOR_COLORS)
        rec.log("compare/report", rr.TextDocument(report, media_type=rr.MediaType.MARKDOWN), static=True)

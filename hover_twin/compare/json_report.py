"""``compare --json PATH``: every figure compare prints, as one JSON document, written whole or not at all."""

from __future__ import annotations

import math

import numpy as np

from .coverage import band_dict
from .comparison import AXES, Comparison

SCHEMA = 1


def _axes(values) -> dict:
    return {a: (float(v) if math.isfinite(float(v)) else None) for a, v in zip(AXES, np.asarray(values, dtype=float))}


def report_dict(c: Comparison, band=None) -> dict:
    """The comparison (closed loop per part, open-loop horizons, controller check) and, given a
    :class:`~hover_twin.compare.coverage.BandComparison`, its band."""
    n = c.difference_deg.shape[0]
    end = n * c.config.rates.control_dt
    parts = [{"name": "whole log", "from_s": 0.0, "to_s": end, "rms_deg": _axes(c.rms_deg()), "max_deg": _axes(c.max_deg())}]
    if c.from_s > 0:
        parts.append({"name": "held out", "from_s": c.from_s, "to_s": end, "rms_deg": _axes(c.rms_deg(True)), "max_deg": _axes(c.max_deg(True))})
    rig_zero, twin_zero = c.zero_voltage_fraction()
    out = {
        "schema": SCHEMA,
        "log": {"name": c.log.path.name, "source": c.log.source, "rows": int(c.log.n), "duration_s": float(c.log.n * c.log.dt)},
        "controller": c.config.controller.name,
        "twin_status": c.twin.status.value,
        "closed_loop": parts,
        "open_loop": [
            {
                "horizon_s": p.horizon_s,
                "windows": p.windows,
                "rms_deg": _axes(p.rms_deg),
                "max_deg": _axes(p.max_deg),
                "held_out_windows": p.held_out_windows,
                "held_out_rms_deg": _axes(p.held_out_rms_deg),
                "held_out_max_deg": _axes(p.held_out_max_deg),
                "faulted": p.faulted,
            }
            for p in c.predictions
        ],
        "controller_check_rms_V": [float(v) for v in c.controller_rms_V()],
        "zero_voltage_fraction": {"rig": rig_zero, "twin": twin_zero},
    }
    if band is not None:
        out["band"] = band_dict(band)
    return out

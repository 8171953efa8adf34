"""``compare --band``: the prediction band of the fitted twin on the log's references, against the rig.

The members replay the log as the nominal twin does (:func:`hover_twin.compare.comparison.replay_config`:
the rig's controller and sensor, from the log's first attitude); :mod:`hover_twin.band` draws and
runs them. Per axis and part (the whole log, and from ``--from`` on: the held-out part of
:attr:`Comparison.held_out`): the band's median width and the share of the rig's samples inside it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..band import DEFAULT_MEMBERS, LEVEL, Band, band
from ..fit_table import FitTable
from .comparison import Comparison


@dataclass(frozen=True)
class BandPart:
    name: str  # "whole log" or "from S s"
    start_s: float
    end_s: float
    median_width_deg: np.ndarray  # (3,)
    inside: np.ndarray  # (3,) share of the rig's samples inside the band


@dataclass(frozen=True)
class BandComparison:
    band: Band
    parts: tuple[BandPart, ...]
    wall_time_s: float


def band_parts(c: Comparison, b: Band) -> tuple[BandPart, ...]:
    n = b.time_s.size
    rig = c.log.angles_deg[:n]
    end = n * c.config.rates.control_dt
    whole = np.ones(n, dtype=bool)
    parts = [BandPart(f"whole log (0-{end:g} s)", 0.0, end, b.median_width(whole), b.inside(rig, whole))]
    if c.from_s > 0:
        held = c.held_out[:n]
        parts.append(BandPart(f"held out ({c.from_s:g}-{end:g} s)", c.from_s, end, b.median_width(held), b.inside(rig, held)))
    return tuple(parts)


def compare_band(c: Comparison, fit: FitTable, members: int = DEFAULT_MEMBERS, seed: int = 0) -> BandComparison:
    """The band of ``members`` twins about the comparison's nominal twin (its closed loop, not run again)."""
    start = time.perf_counter()
    _, b = band(c.config, fit, members, seed, nominal=c.twin)
    return BandComparison(b, band_parts(c, b), time.perf_counter() - start)


def _pct(values) -> list[str]:
    return [f"{100 * v:.1f} %" if np.isfinite(v) else "-" for v in values]


def _deg(values) -> list[str]:
    return [f"{v:.3f}" if np.isfinite(v) else "-" for v in values]


def format_band(bc: BandComparison) -> str:
    """The report's section on the band (Markdown)."""
    b = bc.band
    drawn = "the fitted keys from the fit's covariance"
    if b.undetermined:
        drawn += f"; {', '.join(b.undetermined)} (not determined by the fit's log) from their prior ranges"
    lines = [
        "",
        f"## Prediction band: {b.members} twins drawn from the fit ({100 * LEVEL:g} %)",
        "",
        f"Drawn: {drawn}; sensor and controller the rig's. The fit's residual "
        + " / ".join(f"{v:.3g}" for v in b.residual_rms_deg)
        + " deg RMS (roll / pitch / yaw) is added about each twin: model error the keys do not explain."
        + (f" {b.faulted} of {b.members} twins faulted before the end (left out from there)." if b.faulted else ""),
        "",
        "| part | roll width | pitch width | yaw width | roll inside | pitch inside | yaw inside |",
        "|---|---|---|---|---|---|---|",
    ]
    for part in bc.parts:
        lines.append(f"| {part.name} | " + " | ".join(_deg(part.median_width_deg) + _pct(part.inside)) + " |")
    lines += ["", "Width: the band's median width (deg); inside: the share of the rig's samples inside the band."]
    return "\n".join(lines) + "\n"


def band_summary_lines(bc: BandComparison) -> list[str]:
    out = []
    for part in bc.parts:
        label = "band, whole log" if part.start_s == 0 else f"band, from {part.start_s:g} s"
        out.append(
            f"{label:<27}median width roll / pitch / yaw {' / '.join(_deg(part.median_width_deg))} deg, "
            f"inside {' / '.join(_pct(part.inside))}"
        )
    out.append(f"band                       {bc.band.members} twins, {bc.wall_time_s:.1f} s")
    return out


def band_dict(bc: BandComparison) -> dict:
    b = bc.band
    return {
        "members": b.members,
        "level": LEVEL,
        "seed": b.seed,
        "faulted": b.faulted,
        "undetermined": list(b.undetermined),
        "residual_rms_deg": [float(v) for v in b.residual_rms_deg],
        "wall_time_s": bc.wall_time_s,
        "parts": [
            {
                "name": p.name,
                "from_s": p.start_s,
                "to_s": p.end_s,
                "median_width_deg": dict(zip(("roll", "pitch", "yaw"), (float(v) for v in p.median_width_deg))),
                "inside": dict(zip(("roll", "pitch", "yaw"), (float(v) for v in p.inside))),
            }
            for p in bc.parts
        ],
    }


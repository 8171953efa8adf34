"""The text summary of a sweep's rows."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .rows import CONVERGED_DEG


def _pct(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) if values.size else float("nan")


def summarize(rows: Sequence[dict]) -> str:
    """Worst case, percentiles, counts of diverged/faulted and saturated runs."""
    if not rows:
        return "no runs"
    n = len(rows)
    status_counts: dict[str, int] = {}
    for r in rows:
        status_counts[r["status"]] = status_counts.get(r["status"], 0) + 1
    diverged = sum(r["diverged"] for r in rows)
    not_converged = sum(not r["converged"] for r in rows)
    saturated = sum(r["saturated"] for r in rows)
    ok = [r for r in rows if not r["diverged"]]
    lines = [
        f"runs: {n} ({', '.join(f'{v} {k}' for k, v in sorted(status_counts.items()))})",
        f"diverged or faulted: {diverged}; not converged (error >= {CONVERGED_DEG:g} deg over the last quarter): {not_converged}; "
        f"with a motor at V_max: {saturated}",
    ]
    for key, label, unit in (
        ("max_error_deg", "max error angle, t >= 4 s", "deg"),
        ("rms_error_deg", "RMS error angle, t >= 10 s", "deg"),
        ("max_yaw_error_deg", "max |yaw| error, t >= 4 s", "deg"),
        ("settling_time_s", "settling time (error < 2 deg)", "s"),
        ("max_voltage_V", "max voltage", "V"),
    ):
        vals = np.array([r[key] for r in ok], dtype=float)
        never = int(np.isnan(vals).sum())
        vals = vals[~np.isnan(vals)]
        extra = f"; {never} never settled" if key == "settling_time_s" and never else ""
        if vals.size:
            lines.append(
                f"{label}: p50 {_pct(vals, 50):.3f}, p90 {_pct(vals, 90):.3f}, p99 {_pct(vals, 99):.3f}, max {vals.max():.3f} {unit}{extra}"
            )
    rated = [r for r in ok if not math.isnan(r["max_error_deg"])]
    if rated:
        worst = max(rated, key=lambda r: r["max_error_deg"])
        lines.append(
            f"worst case: run {worst['run']} ({worst['scenario']}, initial ({worst['roll0_deg']:g}, {worst['pitch0_deg']:g}, "
            f"{worst['yaw0_deg']:g}) deg, sample {worst['sample']}): max error {worst['max_error_deg']:.3f} deg"
        )
    bad = [r for r in rows if r["diverged"]]
    for r in bad[:5]:
        lines.append(f"  run {r['run']} {r['status']}: {r['message']}")
    if len(bad) > 5:
        lines.append(f"  ... and {len(bad) - 5} more")
    return "\n".join(lines)

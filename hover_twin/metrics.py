"""Tracking and actuation figures of one run."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .result import SimResult

MAX_ERROR_FROM_S = 4.0  # the paper: "effective tracking ... within 4 seconds"
RMS_ERROR_FROM_S = 10.0
SETTLE_BAND_DEG = 2.0  # error angle band for the settling time


@dataclass(frozen=True)
class Metrics:
    max_error_deg: float  # attitude error angle 2 acos|e_s|, max over t >= 4 s
    rms_error_deg: float  # RMS of the error angle over t >= 10 s
    max_axis_error_deg: tuple[float, float, float]  # |roll|, |pitch|, |yaw| Euler error, max over t >= 4 s
    rms_axis_error_deg: tuple[float, float, float]  # per-axis RMS over t >= 10 s
    settling_time_s: float  # last time the error angle was outside SETTLE_BAND_DEG (nan if never inside)
    min_voltage_V: float
    max_voltage_V: float
    saturated_fraction: float  # fraction of control periods with any motor at V_max
    saturated_fraction_per_motor: tuple[float, float, float, float]
    duration_s: float  # simulated time covered by the rows

    def as_dict(self) -> dict:
        return asdict(self)


def _masked_max(values: np.ndarray, mask: np.ndarray) -> float:
    return float(np.max(values[mask], axis=0)) if mask.any() else float("nan")


def compute(result: SimResult) -> Metrics:
    t = result.time_s
    err = result.error_angle_deg
    axis = np.abs(result.euler_error_deg)
    late, later = t >= MAX_ERROR_FROM_S, t >= RMS_ERROR_FROM_S
    nan3 = (float("nan"),) * 3
    outside = np.nonzero(err > SETTLE_BAND_DEG)[0]
    if result.n == 0:
        settling = float("nan")
    elif outside.size == 0:
        settling = 0.0
    elif outside[-1] == result.n - 1:
        settling = float("nan")  # still outside at the end
    else:
        settling = float(t[outside[-1] + 1])
    volts = result.voltage_V
    sat = result.saturated
    return Metrics(
        max_error_deg=_masked_max(err, late),
        rms_error_deg=float(np.sqrt(np.mean(err[later] ** 2))) if later.any() else float("nan"),
        max_axis_error_deg=tuple(float(v) for v in axis[late].max(axis=0)) if late.any() else nan3,
        rms_axis_error_deg=tuple(float(v) for v in np.sqrt(np.mean(axis[later] ** 2, axis=0))) if later.any() else nan3,
        settling_time_s=settling,
        min_voltage_V=float(volts.min()) if result.n else float("nan"),
        max_voltage_V=float(volts.max()) if result.n else float("nan"),
        saturated_fraction=float(sat.any(axis=1).mean()) if result.n else 0.0,
        saturated_fraction_per_motor=tuple(float(v) for v in sat.mean(axis=0)) if result.n else (0.0,) * 4,
        duration_s=float(result.n * result.config.rates.control_dt),
    )

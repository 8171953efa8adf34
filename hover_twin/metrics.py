"""Tracking and actuation figures of one run, accumulated chunk by chunk (so streamed runs of any
length get them too)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .params import RunConfig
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
    settling_time_s: float  # first time after which the error angle stays within SETTLE_BAND_DEG (nan: never)
    min_voltage_V: float
    max_voltage_V: float
    saturated_fraction: float  # fraction of control periods with any motor at V_max
    saturated_fraction_per_motor: tuple[float, float, float, float]
    duration_s: float  # simulated time covered by the rows

    def as_dict(self) -> dict:
        return asdict(self)


class MetricsAccumulator:
    """Feed consecutive chunks of one run with :meth:`update`; :meth:`result` gives the figures so far."""

    def __init__(self, config: RunConfig):
        self.dt = config.rates.control_dt
        self.rows = 0
        self.max_err = -math.inf
        self.max_axis = np.full(3, -math.inf)
        self.sum_sq, self.sum_sq_axis, self.n_late = 0.0, np.zeros(3), 0
        self.last_outside = -1  # index of the last row outside the settling band
        self.v_min, self.v_max = math.inf, -math.inf
        self.sat_any, self.sat_motor = 0, np.zeros(4)

    def update(self, chunk: SimResult) -> None:
        if chunk.n == 0:
            return
        t = chunk.time_s
        err = chunk.error_angle_deg
        axis = np.abs(chunk.euler_error_deg)
        late, later = t >= MAX_ERROR_FROM_S - 1e-12, t >= RMS_ERROR_FROM_S - 1e-12
        if late.any():
            self.max_err = max(self.max_err, float(err[late].max()))
            self.max_axis = np.maximum(self.max_axis, axis[late].max(axis=0))
        if later.any():
            self.sum_sq += float(np.sum(err[later] ** 2))
            self.sum_sq_axis += np.sum(axis[later] ** 2, axis=0)
            self.n_late += int(later.sum())
        outside = np.nonzero(err > SETTLE_BAND_DEG)[0]
        if outside.size:
            self.last_outside = chunk.first_period + int(outside[-1])
        volts = chunk.voltage_V
        self.v_min = min(self.v_min, float(volts.min()))
        self.v_max = max(self.v_max, float(volts.max()))
        sat = chunk.saturated
        self.sat_any += int(sat.any(axis=1).sum())
        self.sat_motor += sat.sum(axis=0)
        self.rows = chunk.first_period + chunk.n

    def result(self) -> Metrics:
        n = self.rows
        nan, nan3 = math.nan, (math.nan,) * 3
        if self.last_outside < 0:
            settling = 0.0 if n else nan
        elif self.last_outside == n - 1:
            settling = nan  # still outside at the end
        else:
            settling = (self.last_outside + 1) * self.dt
        has_late = math.isfinite(self.max_err)
        return Metrics(
            max_error_deg=self.max_err if has_late else nan,
            rms_error_deg=math.sqrt(self.sum_sq / self.n_late) if self.n_late else nan,
            max_axis_error_deg=tuple(float(v) for v in self.max_axis) if has_late else nan3,  # type: ignore[arg-type]
            rms_axis_error_deg=tuple(float(v) for v in np.sqrt(self.sum_sq_axis / self.n_late)) if self.n_late else nan3,  # type: ignore[arg-type]
            settling_time_s=settling,
            min_voltage_V=self.v_min if n else nan,
            max_voltage_V=self.v_max if n else nan,
            saturated_fraction=self.sat_any / n if n else 0.0,
            saturated_fraction_per_motor=tuple(float(v) for v in (self.sat_motor / n if n else np.zeros(4))),  # type: ignore[arg-type]
            duration_s=n * self.dt,
        )


def compute(result: SimResult) -> Metrics:
    """The figures of a run: from its rows, or its running summary when it kept only the last ones."""
    if result.summary is not None:
        return result.summary
    acc = MetricsAccumulator(result.config)
    acc.update(result)
    return acc.result()

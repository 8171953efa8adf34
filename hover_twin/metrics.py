"""Tracking and actuation figures of one run, accumulated chunk by chunk (so streamed runs of any
length get them too).

:func:`compute` gives a run's :class:`Metrics`::

    from hover_twin import metrics
    m = metrics.compute(result)
    print(m.max_error_deg, m.settling_time_s)

The windows follow the paper: the maximum error over t >= ``MAX_ERROR_FROM_S`` (4 s, "effective
tracking within 4 seconds"), the RMS over t >= ``RMS_ERROR_FROM_S`` (10 s); the settling time is the
first time after which the error angle stays within ``SETTLE_BAND_DEG`` (2 deg). A figure whose
window holds no row is NaN. :class:`MetricsAccumulator` gives the same figures chunk by chunk, as a
streamed run (``keep_history=False``) needs them.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from . import _jit  # noqa: F401  (numba's cache folder, before any cached function)
from numba import njit

from . import quat
from .params import RunConfig
from .result import COL_QUAT, COL_SAT_MASK, COL_VOLTAGE, SimResult

MAX_ERROR_FROM_S = 4.0  # the paper: "effective tracking ... within 4 seconds"
RMS_ERROR_FROM_S = 10.0
SETTLE_BAND_DEG = 2.0  # error angle band for the settling time


@dataclass(frozen=True)
class Metrics:
    """The figures of one run (:func:`compute`); NaN where the window of a figure holds no row.

    Attributes:
        max_error_deg: The attitude error angle 2 acos|e_s|, deg, max over t >= ``MAX_ERROR_FROM_S``.
        rms_error_deg: Its RMS over t >= ``RMS_ERROR_FROM_S``, deg.
        max_axis_error_deg: (3,) |roll|, |pitch|, |yaw| Euler error, deg, max over t >= ``MAX_ERROR_FROM_S``.
        rms_axis_error_deg: (3,) their RMS over t >= ``RMS_ERROR_FROM_S``, deg.
        settling_time_s: The first time after which the error angle stays within
            ``SETTLE_BAND_DEG``, s (NaN: still outside at the end).
        min_voltage_V: The lowest applied motor voltage, V.
        max_voltage_V: The highest applied motor voltage, V.
        saturated_fraction: The fraction of control periods with any motor at V_max.
        saturated_fraction_per_motor: (4,) that fraction per motor 1..4.
        duration_s: Simulated time the rows cover, s.
    """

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
        """The figures by field name (tuples for the per-axis and per-motor ones).

        Returns:
            A dict of the fields, in their order.
        """
        return asdict(self)


# The running figures of one run, in a float array so that one compiled pass over each chunk updates them.
ACC_MAX_ERR = 0  # max error angle, t >= MAX_ERROR_FROM_S (-inf: no such row yet)
ACC_MAX_AXIS = 1  # 3: max |Euler error| per axis, t >= MAX_ERROR_FROM_S
ACC_SUM_SQ = 4  # sum of squared error angles, t >= RMS_ERROR_FROM_S
ACC_SUM_SQ_AXIS = 5  # 3: the same per axis
ACC_N_LATE = 8  # rows with t >= RMS_ERROR_FROM_S
ACC_LAST_OUTSIDE = 9  # period index of the last row outside the settling band (-1: none)
ACC_V_MIN, ACC_V_MAX = 10, 11
ACC_SAT_ANY = 12  # rows with any motor at V_max
ACC_SAT_MOTOR = 13  # 4: rows with motor i at V_max
ACC_ROWS = 17  # rows seen (the period index after the last)
ACC_SIZE = 18

_Q, _V = COL_QUAT.start, COL_VOLTAGE.start


def initial_accumulator() -> np.ndarray:
    """The running figures before any row.

    Returns:
        (``ACC_SIZE``,) float64, the slots ``ACC_*`` at their start values (maxima at -inf,
        minima at +inf, sums and counts at 0, the last period outside the band at -1).
    """
    acc = np.zeros(ACC_SIZE)
    acc[ACC_MAX_ERR] = acc[ACC_MAX_AXIS] = acc[ACC_MAX_AXIS + 1] = acc[ACC_MAX_AXIS + 2] = -math.inf
    acc[ACC_LAST_OUTSIDE] = -1.0
    acc[ACC_V_MIN], acc[ACC_V_MAX] = math.inf, -math.inf
    return acc


@njit(cache=True, nogil=True)  # a sweep makes rows beside the simulating thread
def accumulate(acc, raw, quat_des_wxyz, first_period, dt):
    """Update the running figures with the rows of one chunk (compiled; releases the GIL).

    Args:
        acc: (``ACC_SIZE``,) float64 running figures (:func:`initial_accumulator`), updated in place.
        raw: (n, columns) the chunk's rows, :attr:`~hover_twin.result.SimResult.raw`.
        quat_des_wxyz: (n, 4) float64 the chunk's desired attitudes.
        first_period: The run index of ``raw[0]``: row i is period k = first_period + i, at t = k dt.
        dt: The control period, s.
    """
    n = raw.shape[0]
    for i in range(n):
        k = first_period + i
        t = k * dt
        q, qd = raw[i, _Q : _Q + 4], quat_des_wxyz[i]
        err = math.degrees(quat.error_angle(q, qd))
        if err > SETTLE_BAND_DEG:
            acc[ACC_LAST_OUTSIDE] = k
        if t >= MAX_ERROR_FROM_S - 1e-12:
            axis = quat.euler_error(q, qd)
            acc[ACC_MAX_ERR] = max(acc[ACC_MAX_ERR], err)
            late = t >= RMS_ERROR_FROM_S - 1e-12
            if late:
                acc[ACC_SUM_SQ] += err * err
                acc[ACC_N_LATE] += 1.0
            for j in range(3):
                a = math.degrees(abs(axis[j]))
                acc[ACC_MAX_AXIS + j] = max(acc[ACC_MAX_AXIS + j], a)
                if late:
                    acc[ACC_SUM_SQ_AXIS + j] += a * a
        for j in range(4):
            v = raw[i, _V + j]
            acc[ACC_V_MIN] = min(acc[ACC_V_MIN], v)
            acc[ACC_V_MAX] = max(acc[ACC_V_MAX], v)
        mask = int(raw[i, COL_SAT_MASK])
        if mask:
            acc[ACC_SAT_ANY] += 1.0
            for j in range(4):
                if (mask >> j) & 1:
                    acc[ACC_SAT_MOTOR + j] += 1.0
    if n:
        acc[ACC_ROWS] = first_period + n


class MetricsAccumulator:
    """Feed consecutive chunks of one run with :meth:`update`; :meth:`result` gives the figures so far.

    Args:
        config: The run's configuration (its control period).
    """

    def __init__(self, config: RunConfig):
        self.dt = config.rates.control_dt
        self.acc = initial_accumulator()

    @property
    def rows(self) -> int:
        """Rows seen: the period index after the last one."""
        return int(self.acc[ACC_ROWS])

    def update(self, chunk: SimResult) -> None:
        """Take the rows of the next chunk.

        Args:
            chunk: The rows following those seen so far (its ``first_period`` says where they are).
        """
        if chunk.n:
            accumulate(self.acc, chunk.raw, np.asarray(chunk.quat_des_wxyz, dtype=np.float64), chunk.first_period, self.dt)

    def result(self) -> Metrics:
        """The figures of the rows seen so far.

        Returns:
            The figures as :func:`compute` gives them for a run of those rows.
        """
        a = self.acc
        n = self.rows
        n_late = a[ACC_N_LATE]
        last_outside = int(a[ACC_LAST_OUTSIDE])
        nan, nan3 = math.nan, (math.nan,) * 3
        if last_outside < 0:
            settling = 0.0 if n else nan
        elif last_outside == n - 1:
            settling = nan  # still outside at the end
        else:
            settling = (last_outside + 1) * self.dt
        has_late = math.isfinite(a[ACC_MAX_ERR])
        axis = slice(ACC_MAX_AXIS, ACC_MAX_AXIS + 3)
        sq_axis = slice(ACC_SUM_SQ_AXIS, ACC_SUM_SQ_AXIS + 3)
        motors = slice(ACC_SAT_MOTOR, ACC_SAT_MOTOR + 4)
        return Metrics(
            max_error_deg=float(a[ACC_MAX_ERR]) if has_late else nan,
            rms_error_deg=math.sqrt(a[ACC_SUM_SQ] / n_late) if n_late else nan,
            max_axis_error_deg=tuple(float(v) for v in a[axis]) if has_late else nan3,  # type: ignore[arg-type]
            rms_axis_error_deg=tuple(float(v) for v in np.sqrt(a[sq_axis] / n_late)) if n_late else nan3,  # type: ignore[arg-type]
            settling_time_s=settling,
            min_voltage_V=float(a[ACC_V_MIN]) if n else nan,
            max_voltage_V=float(a[ACC_V_MAX]) if n else nan,
            saturated_fraction=float(a[ACC_SAT_ANY]) / n if n else 0.0,
            saturated_fraction_per_motor=tuple(float(v) / n if n else 0.0 for v in a[motors]),  # type: ignore[arg-type]
            duration_s=n * self.dt,
        )


def compute(result: SimResult) -> Metrics:
    """The figures of a run: from its rows, or its running summary when it kept only the last ones.

    Args:
        result: A run (:func:`~hover_twin.core.simulation.simulate`), or a chunk of one.

    Returns:
        Its tracking and actuation figures.
    """
    if result.summary is not None:
        return result.summary
    acc = MetricsAccumulator(result.config)
    acc.update(result)
    return acc.result()

"""Checking a flight log (:mod:`hover_twin.logs`: a CSV or a QUARC folder) for identification.

Every problem is a :class:`~hover_twin.logs.LogError` with one line that names it.
"""

from __future__ import annotations

import math

import numpy as np

from ..logs import FlightLog, LogError
from ..params import RunConfig

SAMPLE_JITTER = 0.01  # a sample interval may differ from the control period by this fraction
# excitation: what the fitted parameters need to be seen in the log at all
MIN_MOTION_COUNTS = 10  # peak-to-peak of some measured angle, in encoder counts (8192/rev: 0.44 deg)
MIN_MOTION_DEG = 0.4  # the same for an unquantised log (counts_per_rev = 0)
MIN_TORQUE_INPUT_V2 = 1e-3  # RMS of the virtual input u (eq. 5) on the axes a key acts on, V^2


def check_sampling(log: FlightLog, config: RunConfig, min_duration_s: float) -> None:
    """The log is sampled at the control rate of ``config`` and is at least ``min_duration_s`` long."""
    name = log.path.name
    dt = config.rates.control_dt
    if log.n < 2 or log.n * dt < min_duration_s - 1e-9:
        raise LogError(
            f"{name}: too short: {log.n} rows ({log.n * dt:.3g} s at {config.rates.control_hz:g} Hz); "
            f"the fit needs at least {min_duration_s:g} s"
        )
    step = np.diff(log.time_s)
    worst = float(np.max(np.abs(step - dt)))
    if worst > SAMPLE_JITTER * dt:
        if abs(log.dt - dt) > SAMPLE_JITTER * dt:
            raise LogError(
                f"{name}: sampled every {log.dt:.6g} s, but rates.control_hz = {config.rates.control_hz:g} gives {dt:.6g} s "
                "(set [rates] control_hz in the config)"
            )
        k = int(np.argmax(np.abs(step - dt)))
        raise LogError(
            f"{name}: not uniformly sampled: {step[k]:.6g} s between data rows {k + 1} and {k + 2}, expected {dt:.6g} s"
        )


def check_excitation(log: FlightLog, config: RunConfig, needs_roll_pitch: bool, needs_yaw: bool) -> None:
    """The log shows motion, and torque input on the axes the fitted keys act on."""
    name = log.path.name
    counts = config.sensor.counts_per_rev
    span = np.ptp(np.unwrap(np.radians(log.angles_deg), axis=0), axis=0)
    least = MIN_MOTION_COUNTS * 2 * math.pi / counts if counts else math.radians(MIN_MOTION_DEG)
    if float(span.max()) < least:
        raise LogError(
            f"{name}: no excitation: the measured angles span at most {math.degrees(float(span.max())):.3g} deg "
            f"(a run at rest?); the fit needs motion of at least {math.degrees(least):.2g} deg"
        )
    u = log.virtual_input
    rms = np.sqrt(np.mean(u**2, axis=0))
    if needs_roll_pitch and max(rms[0], rms[1]) < MIN_TORQUE_INPUT_V2:
        raise LogError(f"{name}: no excitation: V4^2 - V2^2 and V3^2 - V1^2 stay at 0 (no roll or pitch torque to fit b from)")
    if needs_yaw and rms[2] < MIN_TORQUE_INPUT_V2:
        raise LogError(f"{name}: no excitation: V1^2 - V2^2 + V3^2 - V4^2 stays at 0 (no yaw torque to fit d from)")

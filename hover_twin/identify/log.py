"""Reading and checking a flight log for identification.

Only the columns of :data:`LOG_COLUMNS` are read: time, the four applied motor voltages and the
three measured (encoder) angles. The twin's own CSV (``hover-twin run --csv``) also holds the
true angles and rates; they are never read, so a fit of a twin's log sees what a fit of the rig's
would. Every problem is a :class:`LogError` with one line that names it.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..params import RunConfig

TIME, VOLTAGES, ANGLES = "time_s", ("V1", "V2", "V3", "V4"), ("roll_meas_deg", "pitch_meas_deg", "yaw_meas_deg")
LOG_COLUMNS = (TIME, *VOLTAGES, *ANGLES)
SAMPLE_JITTER = 0.01  # a sample interval may differ from the control period by this fraction
# excitation: what the fitted parameters need to be seen in the log at all
MIN_MOTION_COUNTS = 10  # peak-to-peak of some measured angle, in encoder counts (8192/rev: 0.44 deg)
MIN_MOTION_DEG = 0.4  # the same for an unquantised log (counts_per_rev = 0)
MIN_TORQUE_INPUT_V2 = 1e-3  # RMS of the virtual input u (eq. 5) on the axes a key acts on, V^2


class LogError(ValueError):
    """A log the fit cannot use, as one line."""


@dataclass(frozen=True)
class FlightLog:
    """Uniformly sampled rows: row k holds the measured angles at t_k and the voltages held over [t_k, t_k+1)."""

    path: Path
    time_s: np.ndarray  # (n,)
    voltage_V: np.ndarray  # (n, 4)
    angles_deg: np.ndarray  # (n, 3) measured roll, pitch, yaw (yaw as logged, wrapped)
    dt: float  # the sample interval

    @property
    def n(self) -> int:
        return self.time_s.shape[0]

    @property
    def duration_s(self) -> float:
        return self.n * self.dt

    @property
    def virtual_input(self) -> np.ndarray:
        """u of eq. (5), (n, 3), V^2."""
        s = self.voltage_V**2
        return np.column_stack([s[:, 3] - s[:, 1], s[:, 2] - s[:, 0], s[:, 0] - s[:, 1] + s[:, 2] - s[:, 3]])


def read_log(path: Path) -> FlightLog:
    """The columns of :data:`LOG_COLUMNS` of a CSV file with a header row; nothing else is read."""
    path = Path(path)
    name = path.name
    try:
        with path.open(newline="") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None:
                raise LogError(f"{name}: empty file (expected a header row with {', '.join(LOG_COLUMNS)})")
            header = [h.strip() for h in header]
            missing = [c for c in LOG_COLUMNS if c not in header]
            if missing:
                raise LogError(f"{name}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}")
            index = [header.index(c) for c in LOG_COLUMNS]
            values = []
            for line, row in enumerate(reader, start=2):
                if not row:
                    continue
                try:
                    values.append([float(row[i]) for i in index])
                except IndexError:
                    raise LogError(f"{name}: line {line} has {len(row)} fields, the header {len(header)}") from None
                except ValueError:
                    bad = next(c for c, i in zip(LOG_COLUMNS, index) if not _is_float(row[i]))
                    raise LogError(f"{name}: line {line}: {bad} is not a number: {row[header.index(bad)]!r}") from None
    except FileNotFoundError:
        raise LogError(f"{name}: no such file: {path}") from None
    except IsADirectoryError:
        raise LogError(f"{path}: is a directory, not a CSV log") from None
    except UnicodeDecodeError:
        raise LogError(f"{name}: not a text (CSV) file") from None
    except OSError as exc:
        raise LogError(f"{name}: cannot read: {exc.strerror}") from None
    table = np.array(values, dtype=np.float64).reshape(-1, len(LOG_COLUMNS))
    bad = ~np.isfinite(table)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise LogError(f"{name}: {LOG_COLUMNS[col]} is not finite ({table[row, col]!r}) in data row {row + 1}")
    t = table[:, 0]
    if t.size >= 2:
        step = np.diff(t)
        if not (step > 0).all():
            k = int(np.argmax(step <= 0))
            raise LogError(f"{name}: time_s does not increase: {t[k]:.6g} s in data row {k + 1}, then {t[k + 1]:.6g} s")
    dt = float(np.median(np.diff(t))) if t.size >= 2 else math.nan
    return FlightLog(path=path, time_s=t, voltage_V=table[:, 1:5], angles_deg=table[:, 5:8], dt=dt)


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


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
                "(set [rates] control_hz in --config)"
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

"""Exit statuses and messages of what ends a run in the compiled loop, and a run's bookkeeping between
stretches of periods (:class:`RunLog`: status, messages, events, first saturation, time checks): one
wording and one order for every driver."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from ..controllers.base import OUTPUT_VIRTUAL
from ..result import ExitStatus
from . import loop
from .mujoco_c import warning_message

OMEGA_MAX_RAD_S = 50.0  # |omega_B| beyond this is no test bed any more: the run diverged
QUAT_NORM_TOLERANCE = 1e-9  # | |q|^2 - 1 | of MuJoCo's ball joint; it stays at ~1e-15


def new_fault() -> np.ndarray:
    return np.zeros(loop.N_FAULT)


def describe(fault: np.ndarray, rows: int, control_dt: float, output: int, data: mujoco.MjData) -> tuple[ExitStatus, str]:
    """Status and message of a fault the loop left in ``fault`` after ``rows`` complete rows."""
    code = int(fault[0])
    t = rows * control_dt
    if code == loop.CONTROLLER_FAULT:
        if output == OUTPUT_VIRTUAL:
            values = "u = ({!r}, {!r}, {!r})".format(*(float(v) for v in fault[1:4]))
        else:
            values = "V = ({!r}, {!r}, {!r}, {!r})".format(*(float(v) for v in fault[1:5]))
        return ExitStatus.CONTROLLER_FAULT, f"non-finite or out-of-range command {values}"
    if code == loop.PHYSICS_WARNING:
        return ExitStatus.PHYSICS_FAULT, f"MuJoCo warning: {warning_message(data)}"
    if code == loop.DIVERGED:
        return ExitStatus.DIVERGED, f"|omega_B| = {fault[1]:.1f} rad/s exceeds {OMEGA_MAX_RAD_S:g} rad/s at t = {t:.3f} s"
    if code == loop.BAD_NORM:
        return ExitStatus.PHYSICS_FAULT, f"attitude quaternion off unit norm by {fault[1]:.2e} at t = {t:.3f} s"
    return ExitStatus.COMPLETED, ""


def time_fault(data: mujoco.MjData, rows: int, control_dt: float, physics_dt: float) -> tuple[ExitStatus, str] | None:
    """MuJoCo's clock against the periods done: a reset without a warning would show here."""
    expected = rows * control_dt
    if abs(data.time - expected) > 0.5 * physics_dt:
        return ExitStatus.PHYSICS_FAULT, f"MuJoCo time {data.time:.4f} s, expected {expected:.4f} s (a reset?)"
    return None


def scheduled_events(config) -> list[tuple[float, str]]:
    """The injected faults and disturbances of a run as events, at the time each begins (or ends)."""
    f, d, dt = config.faults, config.disturbance, config.rates.control_dt
    events: list[tuple[float, str]] = []
    if f.motor and f.motor_efficiency != 1.0:
        start = config.rates.first_period_at(f.motor_fault_time) * dt
        events.append((start, f"fault: motor {f.motor} at {100 * f.motor_efficiency:g} % thrust and drag torque"))
    if f.sensor_delay_periods:
        events.append((0.0, f"fault: measurements {f.sensor_delay_periods} control periods ({1000 * f.sensor_delay_periods * dt:g} ms) late"))
    if f.encoder_dropout_probability:
        events.append((0.0, f"fault: encoder samples drop out with probability {f.encoder_dropout_probability:g} (the reading repeats)"))
    if any(d.torque_body):
        events.append((d.torque_start, f"disturbance: body torque {list(d.torque_body)} N m on"))
        if math.isfinite(d.torque_end):
            events.append((d.torque_end, "disturbance: body torque off"))
    if any(d.sinusoid_amplitude):
        events.append((0.0, f"disturbance: sinusoidal body torque {list(d.sinusoid_amplitude)} N m at {d.sinusoid_frequency:g} rad/s"))
    if d.has_gust:
        events.append((0.0, f"disturbance: gusts, std {list(d.gust_std)} N m, time constant {d.gust_time_constant:g} s"))
    return sorted(events, key=lambda e: e[0])


class EventSchedule:
    """Hands out the scheduled events of a run as its rows reach them."""

    def __init__(self, config):
        self.pending = scheduled_events(config)
        self.dt = config.rates.control_dt

    def due(self, rows: int) -> list[tuple[float, str]]:
        """Events at times before the end of ``rows`` rows (at t < rows dt), each once."""
        horizon = rows * self.dt - 1e-12
        out = [e for e in self.pending if e[0] < horizon]
        self.pending = [e for e in self.pending if e not in out]
        return out


def outcome(fault: np.ndarray, rows: int, control_dt: float, physics_dt: float, output: int, data: mujoco.MjData) -> tuple[ExitStatus, str]:
    """Status and message after ``rows`` complete rows: the fault the loop left (:func:`describe`),
    else MuJoCo's clock against the periods done (:func:`time_fault`)."""
    status, message = describe(fault, rows, control_dt, output, data)
    if status is ExitStatus.COMPLETED:
        late = time_fault(data, rows, control_dt, physics_dt)
        if late is not None:
            return late
    return status, message


def interrupted(rows: int, control_dt: float) -> tuple[ExitStatus, str]:
    """The status and message of a run stopped by SIGINT/SIGTERM after ``rows`` rows."""
    return ExitStatus.INTERRUPTED, f"interrupted at t = {rows * control_dt:.3f} s"


def physics_warning(fault: np.ndarray, data: mujoco.MjData) -> str | None:
    """MuJoCo's message if the loop's ``fault`` is a physics warning (else None)."""
    return warning_message(data) if int(fault[0]) == loop.PHYSICS_WARNING else None


class RunLog:
    """One run's bookkeeping between stretches of compiled periods, the same in every driver (single
    run, batch, environment recordings, the real-time server's outputs): the scheduled events as the
    rows reach them, the status and message of what ended the run, a MuJoCo warning's event, the
    first saturation's event and, at the end, the exit status's event. ``events`` is the run's list
    of (t, text), in the order they were found."""

    def __init__(self, config, output: int = OUTPUT_VIRTUAL):
        self.dt, self.physics_dt = config.rates.control_dt, config.rates.physics_dt
        self.max_voltage = config.actuator.max_voltage
        self.output = output
        self.events: list[tuple[float, str]] = []
        self.schedule = EventSchedule(config)
        self.saturated = False

    def due(self, rows: int) -> None:
        """The scheduled events that ``rows`` rows reach."""
        self.events.extend(self.schedule.due(rows))

    def warning(self, rows: int, text: str) -> None:
        """MuJoCo's warning ``text`` after ``rows`` rows."""
        self.events.append((rows * self.dt, f"MuJoCo: {text}"))

    def saturation(self, sat: np.ndarray, k0: int) -> None:
        """The first period with a motor at V_max among ``sat`` (saturation masks of periods k0..), once per run."""
        if not self.saturated and sat.shape[0] and sat.any():
            self.saturated = True
            first = k0 + int(np.argmax(sat != 0))
            self.events.append((first * self.dt, f"a motor reached V_max = {self.max_voltage:g} V"))

    def chunk(self, fault: np.ndarray, k0: int, rows: int, sat: np.ndarray, data: mujoco.MjData) -> tuple[ExitStatus, str]:
        """After the compiled loop ran periods k0..rows-1 (``sat``: their saturation masks): the
        events due, the status and message (a physics warning also as an event), the first saturation."""
        self.due(rows)
        status, message = outcome(fault, rows, self.dt, self.physics_dt, self.output, data)
        if status is not ExitStatus.COMPLETED and int(fault[0]) == loop.PHYSICS_WARNING:
            self.warning(rows, warning_message(data))
        self.saturation(sat, k0)
        return status, message

    def end(self, status: ExitStatus, message: str, rows: int, warning: str | None = None) -> list[tuple[float, str]]:
        """The end of a run whose last period's fault was not read through :meth:`chunk` (an env's
        recording, the real-time server's outputs): the events due, MuJoCo's ``warning`` (see
        :func:`physics_warning`) and the exit status; the events."""
        self.due(rows)
        if warning is not None:
            self.warning(rows, warning)
        return self.close(status, message, rows)

    def close(self, status: ExitStatus, message: str, rows: int) -> list[tuple[float, str]]:
        """The exit status as the last event (a run that completed has none); the events."""
        if message:
            self.events.append((rows * self.dt, f"{status.value}: {message}"))
        return self.events

"""The result of one run: named signals over the control periods and an exit status."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from . import quat
from .params import RunConfig

# Column layout of the raw per-period table (one row per control period, state at its start).
COL_QUAT = slice(0, 4)  # true quat_wxyz
COL_ROTOR_ANGLE = slice(4, 8)  # rad, rotor hinge angles (0 without rotors)
COL_OMEGA = slice(8, 11)  # rad/s, omega_B
COL_ROTOR_SPEED = slice(11, 15)  # rad/s, rotor speed relative to the frame about z_B
COL_QUAT_MEAS = slice(15, 19)  # measured quat_wxyz
COL_VOLTAGE = slice(19, 23)  # V, applied (after the limit) over the period
COL_SAT_MASK = 23  # bit i: motor i+1 at V_max
COL_DISTURBANCE = slice(24, 27)  # N m, external torque on the frame in body axes at t_k ([disturbance])
COL_FAULT_MASK = 27  # injected faults active in the period: FAULT_MOTOR | FAULT_DELAY | FAULT_DROPOUT
COL_CONTROLLER = 28  # first controller signal (u1, u2, u3, then the controller's own)
N_STATE_COLS = 28

FAULT_MOTOR, FAULT_DELAY, FAULT_DROPOUT = 1, 2, 4  # bits of COL_FAULT_MASK


class ExitStatus(enum.Enum):
    """How a run ended (:attr:`SimResult.status`); the value is its name in reports and sweep rows.

    Attributes:
        COMPLETED: Every period ran.
        DIVERGED: The state left the physical range (|omega_B| beyond ``OMEGA_MAX_RAD_S``).
        CONTROLLER_FAULT: The controller's command was not finite (or out of any sane range).
        PHYSICS_FAULT: MuJoCo warned (instability), its clock jumped (a reset), or the attitude
            quaternion lost its unit norm.
        OUTPUT_ERROR: An output (CSV, recording) could not be written; the run stopped there.
        INTERRUPTED: A KeyboardInterrupt (or a stop request) ended the run between chunks.
    """

    COMPLETED = "completed"
    DIVERGED = "diverged"  # the state left the physical range
    CONTROLLER_FAULT = "controller fault"  # non-finite command
    PHYSICS_FAULT = "physics fault"  # MuJoCo warning or automatic reset
    OUTPUT_ERROR = "output error"  # an output could not be written (the run stopped there)
    INTERRUPTED = "interrupted"

    @property
    def ok(self) -> bool:
        """Whether the run completed."""
        return self is ExitStatus.COMPLETED


@dataclass
class SimResult:
    """Per-period signals of one run; row k holds the state at t_k and the command held over [t_k, t_k+1).

    n is the number of rows (:attr:`n`); the columns of ``raw`` are the ``COL_*`` slices of
    :mod:`hover_twin.result` (state, measurement, voltages, saturation, disturbance, faults), then
    the controller's signals in the order of ``controller_signals``. The properties below are
    views of those columns (no copy); those derived from quaternions are computed once.

    Attributes:
        config: The run's configuration.
        raw: (n, ``N_STATE_COLS`` + len(controller_signals)) float64, one row per control period
            run (only the rows of periods that ran).
        controller_signals: The names of the controller's columns, ``u1``, ``u2``, ``u3`` first
            (the virtual input of eq. 5, V^2), then the controller's own.
        quat_des_wxyz: (n, 4) the desired attitude at each t_k.
        status: How the run ended.
        message: Why it ended, for any status but ``COMPLETED`` (else empty).
        wall_time_s: Wall-clock time of the run, s (a batch: its time per run).
        events: (time_s, text) of what happened during the run: injected faults and disturbances
            as they begin, the first time a motor reached V_max, MuJoCo's warnings, the exit
            status of a run that did not complete.
        first_period: Run index of the first row (> 0 for a chunk, or for a streamed run's last rows).
        summary: The :class:`~hover_twin.metrics.Metrics` over all rows of a streamed run (whose
            rows are not all here), else None.
    """

    config: RunConfig
    raw: np.ndarray  # (n, N_STATE_COLS + len(controller_signals)), only valid rows
    controller_signals: tuple[str, ...]
    quat_des_wxyz: np.ndarray  # (n, 4)
    status: ExitStatus = ExitStatus.COMPLETED
    message: str = ""
    wall_time_s: float = 0.0
    events: list[tuple[float, str]] = field(default_factory=list)  # (time_s, text)
    first_period: int = 0  # run index of the first row (> 0 for a chunk or a streamed run's tail)
    summary: Any = None  # metrics.Metrics over all rows of a streamed run, whose rows are not all here

    @property
    def n(self) -> int:
        """Number of rows (control periods) held."""
        return self.raw.shape[0]

    @cached_property
    def time_s(self) -> np.ndarray:
        """(n,) t_k of each row, s."""
        return np.arange(self.first_period, self.first_period + self.n) * self.config.rates.control_dt

    @property
    def quat_wxyz(self) -> np.ndarray:
        """(n, 4) the true attitude, quat_wxyz rotating B into W (MuJoCo's sign; see :attr:`error_wxyz`)."""
        return self.raw[:, COL_QUAT]

    @property
    def quat_meas_wxyz(self) -> np.ndarray:
        """(n, 4) the measured attitude the controller got in the period (quantised, noisy, delayed as configured)."""
        return self.raw[:, COL_QUAT_MEAS]

    @property
    def omega_B(self) -> np.ndarray:
        """(n, 3) angular velocity in body axes, rad/s."""
        return self.raw[:, COL_OMEGA]

    @property
    def rotor_angle_rad(self) -> np.ndarray:
        """(n, 4) rotor hinge angles, rad (zeros for a plant without rotor bodies)."""
        return self.raw[:, COL_ROTOR_ANGLE]

    @property
    def rotor_speed_rad_s(self) -> np.ndarray:
        """(n, 4) rotor speeds relative to the frame about z_B, rad/s (zeros without rotor bodies)."""
        return self.raw[:, COL_ROTOR_SPEED]

    @property
    def voltage_V(self) -> np.ndarray:
        """(n, 4) the motor voltages V1..V4 applied over the period (after the V_max limit), V."""
        return self.raw[:, COL_VOLTAGE]

    @property
    def disturbance_torque_B(self) -> np.ndarray:
        """(n, 3) N m, the external torque on the frame in body axes at t_k."""
        return self.raw[:, COL_DISTURBANCE]

    @property
    def fault_mask(self) -> np.ndarray:
        """(n,) int: bits FAULT_MOTOR, FAULT_DELAY, FAULT_DROPOUT of the faults active in each period."""
        return self.raw[:, COL_FAULT_MASK].astype(np.int64)

    @cached_property
    def saturated(self) -> np.ndarray:
        """(n, 4) bool: motor i at V_max during the period."""
        mask = self.raw[:, COL_SAT_MASK].astype(np.int64)
        return (mask[:, None] >> np.arange(4)) & 1 == 1

    def signal(self, name: str) -> np.ndarray:
        """One controller signal.

        Args:
            name: One of :attr:`controller_signals`.

        Returns:
            (n,) its values.
        """
        return self.raw[:, COL_CONTROLLER + self.controller_signals.index(name)]

    @property
    def u(self) -> np.ndarray:
        """(n, 3) the virtual input u of eq. (5) the controller asked for, V^2."""
        return self.raw[:, COL_CONTROLLER : COL_CONTROLLER + 3]

    def controller_block(self, prefix: str) -> np.ndarray:
        """A triple of controller signals ``PREFIX1``, ``PREFIX2``, ``PREFIX3``.

        Args:
            prefix: The signals' common name, e.g. ``"p"``, ``"eta"``, ``"ef"``, ``"ev_meas"``.

        Returns:
            (n, 3) their values.
        """
        idx = [COL_CONTROLLER + self.controller_signals.index(f"{prefix}{i}") for i in (1, 2, 3)]
        return self.raw[:, idx]

    @cached_property
    def error_wxyz(self) -> np.ndarray:
        """True error quaternion q_des^-1 (x) q, (n, 4) [e_s, e_v], signed so that e_s >= 0.

        MuJoCo's qpos may come out as q or -q (the same attitude); the sign is fixed here so that
        the reported e_v does not flip with it.
        """
        e = quat.error_array(self.quat_wxyz, self.quat_des_wxyz)
        return np.where(e[:, :1] < 0.0, -e, e)

    @property
    def e_v(self) -> np.ndarray:
        """(n, 3) the vector part of :attr:`error_wxyz`, which the control drives to 0."""
        return self.error_wxyz[:, 1:]

    @cached_property
    def error_angle_deg(self) -> np.ndarray:
        """(n,) the attitude error angle 2 acos|e_s|, deg (independent of any Euler convention)."""
        return quat.angle_deg_array(self.error_wxyz)

    @cached_property
    def euler_deg(self) -> np.ndarray:
        """(n, 3) true Z-Y-X Euler angles [roll, pitch, yaw], deg."""
        return np.degrees(quat.to_euler_array(self.quat_wxyz))

    @cached_property
    def euler_des_deg(self) -> np.ndarray:
        """(n, 3) desired Z-Y-X Euler angles [roll, pitch, yaw], deg."""
        return np.degrees(quat.to_euler_array(self.quat_des_wxyz))

    @cached_property
    def euler_meas_deg(self) -> np.ndarray:
        """(n, 3) measured Z-Y-X Euler angles [roll, pitch, yaw], deg (the encoders' reading)."""
        return np.degrees(quat.to_euler_array(self.quat_meas_wxyz))

    @cached_property
    def euler_error_deg(self) -> np.ndarray:
        """Per-axis Euler error, actual minus desired, wrapped to [-180, 180)."""
        return np.degrees(quat.euler_error_array(self.quat_wxyz, self.quat_des_wxyz))

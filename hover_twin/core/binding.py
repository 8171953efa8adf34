"""A run described to the compiled loop: the arrays of :mod:`hover_twin.core.loop`'s layouts."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from ..params import RunConfig
from ..plant import Plant, pivot_axes
from ..quat import from_euler
from . import loop
from .disturbance import N_DIST, disturbance_params
from .sensor import encoder_resolution, initial_measurement
from .status import OMEGA_MAX_RAD_S, QUAT_NORM_TOLERANCE


def initial_quat(config: RunConfig) -> tuple[float, float, float, float]:
    """The run's initial attitude, quat_wxyz, of its scenario's initial Z-Y-X angles (deg)."""
    roll, pitch, yaw = (math.radians(a) for a in config.scenario.initial_euler_deg)
    return from_euler(roll, pitch, yaw)


def set_initial_state(plant: Plant, data: mujoco.MjData, config: RunConfig) -> None:
    """The run's initial attitude into ``data.qpos`` (at rest): the ball joint's quat_wxyz, or the
    gimbal's hinge angles yaw, pitch, roll (rad), which are the scenario's Z-Y-X angles themselves."""
    i = plant.pivot_qpos
    if plant.gimbal:
        roll, pitch, yaw = (math.radians(a) for a in config.scenario.initial_euler_deg)
        data.qpos[i : i + 3] = (yaw, pitch, roll)
    else:
        data.qpos[i : i + 4] = initial_quat(config)


def run_params(config: RunConfig) -> np.ndarray:
    c, f = config, config.faults
    out = np.zeros(loop.R_DIST + N_DIST)
    out[loop.R_RESOLUTION] = encoder_resolution(c.sensor.counts_per_rev)
    out[loop.R_BIAS] = c.actuator.bias_voltage
    out[loop.R_VMAX] = c.actuator.max_voltage
    out[loop.R_OMEGA_MAX_SQ] = OMEGA_MAX_RAD_S**2
    out[loop.R_NORM_TOL] = QUAT_NORM_TOLERANCE
    out[loop.R_DT] = c.rates.control_dt
    out[loop.R_PHYSICS_DT] = c.rates.physics_dt
    out[loop.R_SUBSTEPS] = c.rates.substeps
    active = f.motor and f.motor_efficiency != 1.0
    out[loop.R_MOTOR] = f.motor - 1 if active else -1
    out[loop.R_EFFICIENCY] = f.motor_efficiency
    # the first period at or after motor_fault_time: exact to the control period
    out[loop.R_FAULT_PERIOD] = c.rates.first_period_at(f.motor_fault_time)
    out[loop.R_DELAY] = f.sensor_delay_periods
    out[loop.R_DROPOUT] = f.encoder_dropout_probability
    out[loop.R_DEADZONE] = c.plant.thrust_deadzone_V
    out[loop.R_LINEAR] = c.plant.thrust_linear_V
    out[loop.R_STICTION] = 1.0 if c.plant.has_stiction else 0.0
    # per dof of the pivot: the ball joint's body axes x, y, z, or the gimbal's hinges yaw, pitch, roll
    out[loop.R_BREAKAWAY : loop.R_BREAKAWAY + 3] = np.asarray(c.plant.joint_breakaway)[list(pivot_axes(c.plant))]
    out[loop.R_STRIBECK] = 1.0 / c.plant.stribeck_speed**2
    out[loop.R_SLEW] = c.plant.motor_slew_V_s * c.rates.control_dt
    out[loop.R_GIMBAL] = 1.0 if c.plant.joint == "gimbal" else 0.0
    out[loop.R_DIST :] = disturbance_params(c.disturbance, c.rates.physics_dt)
    return out


def initial_run_state(config: RunConfig, gust0: np.ndarray, width: int | None = None) -> np.ndarray:
    """The state before the first period; ``width`` pads it for a batch of runs with other delays."""
    out = np.zeros(width if width is not None else loop.run_state_size(config.faults.sensor_delay_periods))
    out[loop.S_SAMPLE : loop.S_SAMPLE + 4] = initial_measurement()
    out[loop.S_GUST : loop.S_GUST + 3] = gust0
    return out


def pointers(plant: Plant, data: mujoco.MjData) -> np.ndarray:
    return np.array(
        [
            plant.model._address, data._address, data.qpos.ctypes.data, data.qvel.ctypes.data, data.ctrl.ctypes.data,
            data.warning.number.ctypes.data, data.qfrc_applied.ctypes.data,
        ],
        dtype=np.uintp,
    )  # fmt: skip


def sizes(data: mujoco.MjData) -> np.ndarray:
    warn = data.warning.number
    return np.array([data.qpos.size, data.qvel.size, data.ctrl.size, warn.size, warn.strides[0] // warn.itemsize], dtype=np.int64)

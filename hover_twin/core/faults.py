"""Statuses and messages of the faults the compiled loop reports: one wording for every driver."""

from __future__ import annotations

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
            values = f"u = ({fault[1]!r}, {fault[2]!r}, {fault[3]!r})"
        else:
            values = f"V = ({fault[1]!r}, {fault[2]!r}, {fault[3]!r}, {fault[4]!r})"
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

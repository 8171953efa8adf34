"""The compiled closed loop: one control period after another, calling MuJoCo's ``mj_step`` itself.

Per period k: check the true state (|omega_B|, |q|), measure, run the controller, form the
voltages, check the command, record row k (state at t_k, then what was measured and commanded),
write ctrl (held over the period: zero-order hold), step the physics ``substeps`` times, read
MuJoCo's warning counters. A fault ends the run at that period with a code in ``fault``; the
message is formed once, in :mod:`hover_twin.core.faults`, for single runs and batches alike.

:func:`run_periods` advances one run over a chunk of periods; :func:`run_batch_periods` advances
many, each on its own MjData, in threads (``prange``); both call the same per-period functions, so
a run gives the same rows alone and in any batch. :func:`sense`, :func:`command`, :func:`record`
are also called one at a time by the loop of a plain-Python controller.
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray, njit, prange, types
from numba.core import cgutils
from numba.extending import intrinsic

from ..controllers import dispatch
from ..result import COL_CONTROLLER, N_STATE_COLS
from .actuator import actuate
from .mujoco_c import mj_step
from .sensor import measure

# fault codes (fault[0]); fault[1:5] the values the message names
OK, CONTROLLER_FAULT, PHYSICS_WARNING, DIVERGED, BAD_NORM = 0, 1, 2, 3, 4
N_FAULT = 5
# MuJoCo treats |ctrl| > 1e10 (ctrl = V^2, i.e. V > 1e5 V) like NaN: it zeroes every actuator force
MAX_SANE_VOLTAGE_SUM = 1e5
N_U = 3
COL_INTERNALS = COL_CONTROLLER + N_U


@intrinsic
def _as_pointer(typingctx, address):
    """An integer address as a void pointer (for carray over MjData's memory)."""

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return types.voidptr(address), codegen


@njit(cache=True)
def check_state(qpos, qvel, omega_max_sq, norm_tolerance, fault):
    """The true state at the start of a period: |omega_B| and the ball joint's unit norm."""
    wx, wy, wz = qvel[0], qvel[1], qvel[2]
    speed_sq = wx * wx + wy * wy + wz * wz
    if speed_sq > omega_max_sq:
        fault[0] = DIVERGED
        fault[1] = math.sqrt(speed_sq)
        return False
    norm_error = abs(qpos[0] * qpos[0] + qpos[1] * qpos[1] + qpos[2] * qpos[2] + qpos[3] * qpos[3] - 1.0)
    if norm_error > norm_tolerance:  # MuJoCo normalises the ball joint every step: a broken state
        fault[0] = BAD_NORM
        fault[1] = norm_error
        return False
    return True


@njit(cache=True)
def sense(qpos, noise, resolution_rad, q_meas):
    measure(qpos[0], qpos[1], qpos[2], qpos[3], noise, resolution_rad, q_meas)


@njit(cache=True)
def command(output, cmd, bias_voltage, max_voltage, voltage_V, u, scratch, fault):
    """Voltages of a controller command; False (and the fault) for a non-finite or absurd one."""
    mask = actuate(output, cmd, bias_voltage, max_voltage, voltage_V, u, scratch)
    if not voltage_V[0] + voltage_V[1] + voltage_V[2] + voltage_V[3] < MAX_SANE_VOLTAGE_SUM:  # also False for NaN
        fault[0] = CONTROLLER_FAULT
        for i in range(4):
            fault[1 + i] = cmd[i]
        return -1
    return mask


@njit(cache=True)
def record(row, qpos, qvel, q_meas, voltage_V, mask, u, internals):
    """Row layout of :mod:`hover_twin.result`: quat, rotor angles, omega_B, rotor speeds, measured
    quat, V, mask, u, the controller's internals."""
    nq = qpos.shape[0]
    for i in range(4):
        row[i] = qpos[i]
        row[4 + i] = qpos[4 + i] if nq >= 8 else 0.0
        row[11 + i] = qvel[3 + i] if nq >= 8 else 0.0
        row[15 + i] = q_meas[i]
        row[19 + i] = voltage_V[i]
    for i in range(3):
        row[8 + i] = qvel[i]
        row[COL_CONTROLLER + i] = u[i]
    row[N_STATE_COLS - 1] = mask
    for i in range(internals.shape[0]):
        row[COL_INTERNALS + i] = internals[i]


@njit(cache=True)
def apply(ctrl, voltage_V):
    """ctrl = V_i^2 for the thrust actuators, then V_i for the spin servos when the model has them."""
    for i in range(4):
        ctrl[i] = voltage_V[i] * voltage_V[i]
    if ctrl.shape[0] >= 8:
        for i in range(4):
            ctrl[4 + i] = voltage_V[i]


@njit(cache=True)
def warned(warning_numbers):
    for i in range(warning_numbers.shape[0]):
        if warning_numbers[i] != 0:
            return True
    return False


@njit(cache=True)
def run_periods(
    kind, output, params, state, model_ptr, data_ptr, qpos, qvel, ctrl, warning_numbers, substeps,
    resolution_rad, q_meas, bias_voltage, max_voltage, omega_max_sq, norm_tolerance, q_des, noise, rows, fault,
):  # fmt: skip
    """Advance one run over len(q_des) periods; returns how many rows are complete (``fault`` says why fewer)."""
    cmd = np.zeros(4)
    internals = np.zeros(rows.shape[1] - COL_INTERNALS)
    voltage_V = np.empty(4)
    u = np.empty(N_U)
    scratch = np.empty(4)
    for k in range(q_des.shape[0]):
        if not check_state(qpos, qvel, omega_max_sq, norm_tolerance, fault):
            return k
        sense(qpos, noise[k], resolution_rad, q_meas)
        dispatch.step(kind, params, state, q_meas, q_des[k], cmd, internals)
        mask = command(output, cmd, bias_voltage, max_voltage, voltage_V, u, scratch, fault)
        if mask < 0:
            return k
        record(rows[k], qpos, qvel, q_meas, voltage_V, mask, u, internals)
        apply(ctrl, voltage_V)
        for _ in range(substeps):
            mj_step(model_ptr, data_ptr)
        if warned(warning_numbers):  # MuJoCo warned inside this period (and may have reset): row k stands
            fault[0] = PHYSICS_WARNING
            return k + 1
    return q_des.shape[0]


@njit(cache=True, parallel=True, nogil=True)
def run_batch_periods(
    kind, output, params, states, pointers, sizes, substeps, resolution_rad, q_meas, bias_voltage, max_voltage,
    omega_max_sq, norm_tolerance, q_des, noise, rows, faults, active, k0, k1, done,
):  # fmt: skip
    """Periods k0..k1-1 of every active run i (its MjData at ``pointers[i]``: model, data, qpos,
    qvel, ctrl, warning counters; ``sizes`` = nq, nv, nu, number of warnings, warning stride);
    ``done[i]`` = rows complete after the call."""
    nq, nv, nu, nwarn, wstride = sizes[0], sizes[1], sizes[2], sizes[3], sizes[4]
    for i in prange(pointers.shape[0]):
        if not active[i]:
            continue
        p = pointers[i]
        qpos = carray(_as_pointer(p[2]), (nq,), np.float64)
        qvel = carray(_as_pointer(p[3]), (nv,), np.float64)
        ctrl = carray(_as_pointer(p[4]), (nu,), np.float64)
        warnings = carray(_as_pointer(p[5]), ((nwarn - 1) * wstride + 1,), np.int32)[::wstride]
        m = run_periods(
            kind, output, params[i], states[i], p[0], p[1], qpos, qvel, ctrl, warnings, substeps, resolution_rad,
            q_meas[i], bias_voltage[i], max_voltage[i], omega_max_sq, norm_tolerance,
            q_des[i, k0:k1], noise[i, k0:k1], rows[i, k0:k1], faults[i],
        )  # fmt: skip
        done[i] = k0 + m

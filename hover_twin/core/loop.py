"""The compiled closed loop: one control period after another, calling MuJoCo's ``mj_step`` itself.

Per period k: check the true state (|omega_B|, |q|), sample the encoders (unless the sample drops
out), pick the measurement the controller gets (``sensor_delay_periods`` old), run the controller,
form the voltages, check the command, record row k (state at t_k, then what was measured and
commanded), write ctrl (held over the period: zero-order hold; a faulty motor's thrust scaled),
then per physics step the disturbance torque and stiction's Stribeck excess into ``qfrc_applied``
and ``mj_step``; then read MuJoCo's warning counters. A fault ends the run at that period with a code in ``fault``; the
message is formed once, in :mod:`hover_twin.core.status`, for every driver.

:func:`run_periods` advances one run over a chunk of periods; :func:`run_batch_periods` advances
many, each on its own MjData, in threads (``prange``); both use the same per-period functions, so
a run gives the same rows alone and in any batch. :func:`sense`, :func:`command`, :func:`record`
are also called one at a time by the loop of a plain-Python controller.

A run is described to compiled code by a few arrays (layouts below): ``pointers`` (MjModel,
MjData and the MjData arrays the loop touches), ``sizes``, ``run_params`` (sensor, limits,
checks, rates, injected faults, the plant's thrust curve, stiction and motor slew, disturbance) and
``run_state`` (the last encoder sample, the gust, the motors' slewed voltages, the delay line),
besides the controller's own params and state.

The pivot is the ball joint (quat_wxyz in qpos[0:4], omega_B in qvel[0:3]) or, with
``run_params[R_GIMBAL]`` set, the rig's gimbal: hinge angles yaw, pitch, roll in qpos[0:3] and their
rates in qvel[0:3]. Whatever reads the attitude goes through :func:`pivot_state` (or, for the
encoders, reads the hinges themselves); the rotors' joints follow the pivot's in qpos and qvel.
"""

from __future__ import annotations

import math

import numpy as np
from .. import _jit  # noqa: F401  (numba's cache folder, before any cached function)
from numba import carray, njit, prange, types
from numba.core import cgutils
from numba.extending import intrinsic

from ..controllers import dispatch
from ..quat import from_euler
from ..result import COL_CONTROLLER, COL_DISTURBANCE, COL_FAULT_MASK, COL_SAT_MASK, FAULT_DELAY, FAULT_DROPOUT, FAULT_MOTOR
from .actuator import MAX_SANE_VOLTAGE, actuate, effective_voltage
from .disturbance import D_ON, advance_gust, torque_B
from .mujoco_c import mj_step
from .sensor import measure, measure_hinges

# fault codes (fault[0]); fault[1:5] the values the message names
OK, CONTROLLER_FAULT, PHYSICS_WARNING, DIVERGED, BAD_NORM = 0, 1, 2, 3, 4
N_FAULT = 5
MAX_SANE_VOLTAGE_SUM = MAX_SANE_VOLTAGE  # a command beyond it is a controller fault
N_U = 3
COL_INTERNALS = COL_CONTROLLER + N_U

# pointers: MjModel, MjData, then MjData's qpos, qvel, ctrl, warning counters, qfrc_applied
P_MODEL, P_DATA, P_QPOS, P_QVEL, P_CTRL, P_WARN, P_QFRC, N_POINTERS = 0, 1, 2, 3, 4, 5, 6, 7
# sizes: nq, nv, nu, number of warning counters, their stride in int32
Z_NQ, Z_NV, Z_NU, Z_NWARN, Z_WSTRIDE, N_SIZES = 0, 1, 2, 3, 4, 5
# run_params
R_RESOLUTION, R_BIAS, R_VMAX, R_OMEGA_MAX_SQ, R_NORM_TOL, R_DT, R_PHYSICS_DT, R_SUBSTEPS = 0, 1, 2, 3, 4, 5, 6, 7
R_MOTOR, R_EFFICIENCY, R_FAULT_PERIOD, R_DELAY, R_DROPOUT = 8, 9, 10, 11, 12  # motor 0-based, -1: none
R_DEADZONE, R_LINEAR = 13, 14  # the plant's thrust curve (V0, c)
R_STICTION = 15  # 1 when some axis has a breakaway excess, else 0 (the physics steps then skip it)
R_BREAKAWAY = 16  # 3: the breakaway excess F_b per body axis, N m
R_STRIBECK = 19  # 1 / v_s^2, (s/rad)^2
R_SLEW = 20  # the motors' largest change of effective voltage per control period, V; 0: no limit
R_GIMBAL = 21  # 1.0: the pivot is the gimbal (plant.joint = "gimbal"), 0.0: the ball joint
R_DIST = 22  # disturbance_params from here
# run_state: the last encoder sample (quat_wxyz), the gust torque, the motors' slew-limited effective
# voltages (from rest), the delay line of samples
S_SAMPLE, S_GUST, S_MOTOR, S_RING = 0, 4, 7, 11


def run_state_size(delay_periods: int) -> int:
    return S_RING + 4 * (delay_periods + 1)


@intrinsic
def _as_pointer(typingctx, address):
    """An integer address as a void pointer (for carray over MjData's memory)."""

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return types.voidptr(address), codegen


@njit(cache=True)
def gimbal_omega(qpos, qvel):
    """omega_B (x, y, z) of the gimbal's hinge angles and rates (yaw, pitch, roll):
    omega_B = e_x roll_dot + R_x(roll)^T (e_y pitch_dot + R_y(pitch)^T e_z yaw_dot)."""
    pitch, roll = qpos[1], qpos[2]
    yaw_dot, pitch_dot, roll_dot = qvel[0], qvel[1], qvel[2]
    sp, cp = math.sin(pitch), math.cos(pitch)
    sr, cr = math.sin(roll), math.cos(roll)
    return roll_dot - sp * yaw_dot, cr * pitch_dot + sr * cp * yaw_dot, cr * cp * yaw_dot - sr * pitch_dot


@njit(cache=True)
def pivot_state(qpos, qvel, gimbal, quat_wxyz, omega_B):
    """The frame's attitude and body rates into ``quat_wxyz`` (4) and ``omega_B`` (3): the ball joint's
    own state, or the gimbal's hinges converted (from_euler of the Z-Y-X angles, :func:`gimbal_omega`)."""
    if gimbal:
        w, x, y, z = from_euler(qpos[2], qpos[1], qpos[0])
        quat_wxyz[0], quat_wxyz[1], quat_wxyz[2], quat_wxyz[3] = w, x, y, z
        wx, wy, wz = gimbal_omega(qpos, qvel)
        omega_B[0], omega_B[1], omega_B[2] = wx, wy, wz
    else:
        for i in range(4):
            quat_wxyz[i] = qpos[i]
        for i in range(3):
            omega_B[i] = qvel[i]


@njit(cache=True)
def check_state(qpos, qvel, gimbal, omega_max_sq, norm_tolerance, fault):
    """The true state at the start of a period: |omega_B| and the ball joint's unit norm (the
    gimbal's hinge angles have no norm to lose)."""
    if gimbal:
        wx, wy, wz = gimbal_omega(qpos, qvel)
    else:
        wx, wy, wz = qvel[0], qvel[1], qvel[2]
    speed_sq = wx * wx + wy * wy + wz * wz
    if speed_sq > omega_max_sq:
        fault[0] = DIVERGED
        fault[1] = math.sqrt(speed_sq)
        return False
    if gimbal:
        return True
    norm_error = abs(qpos[0] * qpos[0] + qpos[1] * qpos[1] + qpos[2] * qpos[2] + qpos[3] * qpos[3] - 1.0)
    if norm_error > norm_tolerance:  # MuJoCo normalises the ball joint every step: a broken state
        fault[0] = BAD_NORM
        fault[1] = norm_error
        return False
    return True


@njit(cache=True)
def sense(k_run, qpos, noise, dropout, run_params, run_state):
    """Sample the encoders into the delay line; returns the fault bits and the row of the ring the
    controller gets (quat_wxyz in run_state[S_RING + 4 row : ...])."""
    sample = run_state[S_SAMPLE : S_SAMPLE + 4]
    bits = 0
    if k_run > 0 and dropout.shape[0] > 0 and dropout[0] < run_params[R_DROPOUT]:
        bits |= FAULT_DROPOUT  # the encoders repeat their last reading (the first one is always read: nothing to repeat)
    elif run_params[R_GIMBAL] != 0.0:  # the encoders read the hinges themselves
        measure_hinges(qpos[2], qpos[1], qpos[0], noise, run_params[R_RESOLUTION], sample)
    else:
        measure(qpos[0], qpos[1], qpos[2], qpos[3], noise, run_params[R_RESOLUTION], sample)
    delay = int(run_params[R_DELAY])
    ring = delay + 1
    slot = k_run % ring
    for i in range(4):
        run_state[S_RING + 4 * slot + i] = sample[i]
    if delay > 0:
        bits |= FAULT_DELAY
        slot = max(k_run - delay, 0) % ring  # before the first delayed sample: the first one
    return bits, slot


@njit(cache=True)
def command(output, cmd, bias_voltage, max_voltage, voltage_V, u, scratch, fault):
    """Voltages of a controller command; -1 (and the fault) for a non-finite or absurd one, else the saturation mask."""
    mask = actuate(output, cmd, bias_voltage, max_voltage, voltage_V, u, scratch)
    if not voltage_V[0] + voltage_V[1] + voltage_V[2] + voltage_V[3] < MAX_SANE_VOLTAGE_SUM:  # also False for NaN
        fault[0] = CONTROLLER_FAULT
        for i in range(4):
            fault[1 + i] = cmd[i]
        return -1
    return mask


@njit(cache=True)
def record(row, qpos, qvel, gimbal, q_meas, voltage_V, mask, u, internals, torque, fault_bits):
    """Row layout of :mod:`hover_twin.result`."""
    rotors = qvel.shape[0] >= 7  # the pivot's 3 dofs, then the 4 spin joints
    spin = qpos.shape[0] - 4  # the first spin joint's qpos: after the ball joint's 4 or the gimbal's 3
    pivot_state(qpos, qvel, gimbal, row[0:4], row[8:11])
    for i in range(4):
        row[4 + i] = qpos[spin + i] if rotors else 0.0
        row[11 + i] = qvel[3 + i] if rotors else 0.0
        row[15 + i] = q_meas[i]
        row[19 + i] = voltage_V[i]
    for i in range(3):
        row[COL_DISTURBANCE.start + i] = torque[i]
        row[COL_CONTROLLER + i] = u[i]
    row[COL_SAT_MASK] = mask
    row[COL_FAULT_MASK] = fault_bits
    for i in range(internals.shape[0]):
        row[COL_INTERNALS + i] = internals[i]


@njit(cache=True)
def slew(target, previous, max_step):
    """``previous`` moved towards ``target`` by at most ``max_step``."""
    if target > previous + max_step:
        return previous + max_step
    if target < previous - max_step:
        return previous - max_step
    return target


@njit(cache=True)
def motor_voltage(voltage_V, i, run_params, run_state):
    """W_i of motor i this period: the effective voltage of V_i on the plant's thrust curve (V_i itself
    on eq. 2's), moved at most R_SLEW from the last period's when the motors slew (kept in run_state)."""
    w = effective_voltage(voltage_V, run_params[R_DEADZONE], run_params[R_LINEAR])
    max_step = run_params[R_SLEW]
    if max_step > 0.0:
        w = slew(w, run_state[S_MOTOR + i], max_step)
        run_state[S_MOTOR + i] = w
    return w


@njit(cache=True)
def motor_history(voltages, run_params, run_state, out):
    """The motors from rest through the periods of ``voltages`` (n, 4): W per period into ``out`` (n, 4;
    or none: (0, 4)) and run_state as :func:`apply` leaves it after them (a replay that starts later in a log)."""
    for i in range(4):
        run_state[S_MOTOR + i] = 0.0
    keep = out.shape[0] > 0
    for k in range(voltages.shape[0]):
        for i in range(4):
            w = motor_voltage(voltages[k, i], i, run_params, run_state)
            if keep:
                out[k, i] = w


@njit(cache=True)
def apply(ctrl, voltage_V, k_run, run_params, run_state):
    """ctrl = W_i^2 for the thrust actuators (a faulty motor's scaled), then W_i for the spin servos
    when the model has them, W_i of :func:`motor_voltage`; returns the motor-fault bit."""
    for i in range(4):
        w = motor_voltage(voltage_V[i], i, run_params, run_state)
        ctrl[i] = w * w
        if ctrl.shape[0] >= 8:
            ctrl[4 + i] = w
    motor = int(run_params[R_MOTOR])
    if motor >= 0 and k_run >= run_params[R_FAULT_PERIOD]:
        ctrl[motor] *= run_params[R_EFFICIENCY]  # thrust and drag torque, through the actuator's gear
        return FAULT_MOTOR
    return 0


@njit(cache=True)
def warned(warning_numbers):
    for i in range(warning_numbers.shape[0]):
        if warning_numbers[i] != 0:
            return True
    return False


@njit(cache=True)
def stribeck_excess(omega, breakaway, inv_speed_sq):
    """The torque along the motion that the breakaway level F_c + F_b (MuJoCo's frictionloss, which
    opposes a sliding axis with all of it) has above the Stribeck curve F(v) = F_c + F_b exp(-(v/v_s)^2)
    at body rate omega: F_b (1 - exp(-(omega/v_s)^2)) sign(omega). At rest 0: the constraint holds up to F_c + F_b."""
    excess = -breakaway * math.expm1(-omega * omega * inv_speed_sq)
    return excess if omega > 0.0 else -excess


@njit(cache=True)
def physics(model_ptr, data_ptr, qvel, qfrc, k_run, run_params, run_state, gust_normals, torque):
    """The physics steps of one period; before each, into qfrc_applied: the disturbance torque plus
    the Stribeck excess of the body rates at the start of the step (each only when on)."""
    substeps = int(run_params[R_SUBSTEPS])
    dist = run_params[R_DIST:]
    gust = run_state[S_GUST : S_GUST + 3]
    on = dist[D_ON] != 0.0
    sticky = run_params[R_STICTION] != 0.0
    gusty = gust_normals.shape[0] > 0
    for s in range(substeps):
        if on:
            physics_step = k_run * substeps + s
            torque_B(dist, physics_step, physics_step * run_params[R_PHYSICS_DT], gust, torque)
        if sticky:
            for i in range(3):
                excess = stribeck_excess(qvel[i], run_params[R_BREAKAWAY + i], run_params[R_STRIBECK])
                qfrc[i] = torque[i] + excess if on else excess
        elif on:
            for i in range(3):
                qfrc[i] = torque[i]
        mj_step(model_ptr, data_ptr)
        if gusty:
            advance_gust(dist, gust, gust_normals[s])


@njit(cache=True)
def first_torque(k_run, run_params, run_state, torque):
    """The disturbance torque at the start of period k_run (for its row)."""
    dist = run_params[R_DIST:]
    if dist[D_ON] != 0.0:
        physics_step = k_run * int(run_params[R_SUBSTEPS])
        torque_B(dist, physics_step, physics_step * run_params[R_PHYSICS_DT], run_state[S_GUST : S_GUST + 3], torque)


def scratch_size(columns: int) -> int:
    """Length of :func:`run_periods`' ``work`` for a table of ``columns`` columns."""
    return 4 + 4 + N_U + 4 + 3 + (columns - COL_INTERNALS)


@njit(cache=True, nogil=True)  # the GIL is free while a run computes: recording and output threads go on
def run_periods(kind, output, ctl_params, ctl_state, pointers, sizes, run_params, run_state, k0, q_des, noise, gust_normals, dropout, rows, fault, work):
    """Advance one run over len(q_des) periods from period k0; returns how many rows are complete
    (``fault`` says why fewer). ``gust_normals`` has substeps rows per period (or none), ``dropout``
    one uniform per period (or none). ``work``: the caller's scratch (:func:`scratch_size` values),
    so that a call allocates nothing (the env calls it once per step); zeroed here."""
    qpos = carray(_as_pointer(pointers[P_QPOS]), (sizes[Z_NQ],), np.float64)
    qvel = carray(_as_pointer(pointers[P_QVEL]), (sizes[Z_NV],), np.float64)
    ctrl = carray(_as_pointer(pointers[P_CTRL]), (sizes[Z_NU],), np.float64)
    qfrc = carray(_as_pointer(pointers[P_QFRC]), (sizes[Z_NV],), np.float64)
    wstride = sizes[Z_WSTRIDE]
    warnings = carray(_as_pointer(pointers[P_WARN]), ((sizes[Z_NWARN] - 1) * wstride + 1,), np.int32)[::wstride]
    model_ptr, data_ptr = pointers[P_MODEL], pointers[P_DATA]
    substeps = int(run_params[R_SUBSTEPS])
    omega_max_sq, norm_tol = run_params[R_OMEGA_MAX_SQ], run_params[R_NORM_TOL]
    gimbal = run_params[R_GIMBAL] != 0.0
    bias, vmax = run_params[R_BIAS], run_params[R_VMAX]
    work[:] = 0.0
    cmd, voltage_V, u, scratch, torque = work[0:4], work[4:8], work[8 : 8 + N_U], work[8 + N_U : 12 + N_U], work[12 + N_U : 15 + N_U]
    internals = work[15 + N_U : 15 + N_U + rows.shape[1] - COL_INTERNALS]
    gusty = gust_normals.shape[0] > 0
    for k in range(q_des.shape[0]):
        k_run = k0 + k
        if not check_state(qpos, qvel, gimbal, omega_max_sq, norm_tol, fault):
            return k
        bits, slot = sense(k_run, qpos, noise[k], dropout[k : k + 1], run_params, run_state)
        q_meas = run_state[S_RING + 4 * slot : S_RING + 4 * slot + 4]
        dispatch.control(kind, ctl_params, ctl_state, q_meas, q_des[k], cmd, internals)
        mask = command(output, cmd, bias, vmax, voltage_V, u, scratch, fault)
        if mask < 0:
            return k
        first_torque(k_run, run_params, run_state, torque)
        bits |= apply(ctrl, voltage_V, k_run, run_params, run_state)
        record(rows[k], qpos, qvel, gimbal, q_meas, voltage_V, mask, u, internals, torque, bits)
        physics(model_ptr, data_ptr, qvel, qfrc, k_run, run_params, run_state, gust_normals[k * substeps : (k + 1) * substeps] if gusty else gust_normals, torque)
        if warned(warnings):  # MuJoCo warned inside this period (and may have reset): row k stands
            fault[0] = PHYSICS_WARNING
            return k + 1
    return q_des.shape[0]


@njit(cache=True, parallel=True, nogil=True)
def run_batch_periods(
    kind, output, ctl_params, ctl_states, pointers, sizes, run_params, run_states, q_des, noise, gust_normals, dropout,
    rows, faults, work, active, k0, k1, done,
):  # fmt: skip
    """Periods k0..k1-1 of every active run i (row i of each array); ``done[i]`` = rows complete after the call."""
    substeps = int(run_params[0, R_SUBSTEPS])
    for i in prange(pointers.shape[0]):
        if not active[i]:
            continue
        gusts = gust_normals[i, k0 * substeps : k1 * substeps] if gust_normals.shape[1] > 0 else gust_normals[i]
        drops = dropout[i, k0:k1] if dropout.shape[1] > 0 else dropout[i]
        m = run_periods(
            kind, output, ctl_params[i], ctl_states[i], pointers[i], sizes, run_params[i], run_states[i], k0,
            q_des[i, k0:k1], noise[i, k0:k1], gusts, drops, rows[i, k0:k1], faults[i], work[i],
        )  # fmt: skip
        done[i] = k0 + m

"""Open-loop replay of logged voltages from given states: the compiled rollout of ``hover-twin identify``.

A window is a run of consecutive control periods k0 .. k0 + L - 1 that starts from a state set
from outside (attitude, body rates, rotor speeds, thrust filter states) instead of from the run
before it, and applies logged voltages instead of a controller's. Each period uses the closed
loop's own pieces of :mod:`hover_twin.core.loop`: :func:`~hover_twin.core.loop.check_state`,
:func:`~hover_twin.core.loop.apply` (ctrl = V^2, spin servos = V), :func:`~hover_twin.core.loop.record`
(row k in the layout of :mod:`hover_twin.result`: the state at t_k and the voltages held over the
period) and :func:`~hover_twin.core.loop.physics` (the physics steps), then MuJoCo's warning
counters, exactly as :func:`~hover_twin.core.loop.run_periods` does; so a replayed window of a
twin's log gives that log's rows bit for bit when it starts from the logged state.

Windows run in threads (``prange`` over lanes): each lane has its own MjData and replays windows
lane, lane + lanes, ...; before each window ``mj_resetData`` clears everything a previous window
left (warm starts, warnings, applied forces), so a window's rows depend only on its start state
and voltages, never on the lane or on the windows before it (finite differences need that).

Pointers: :func:`hover_twin.core.binding.pointers` of the lane's MjData, then that MjData's
``act`` (:data:`P_ACT`).
"""

from __future__ import annotations

import mujoco
import numpy as np
from .. import _jit  # noqa: F401  (numba's cache folder, before any cached function)
from numba import carray, njit, prange, types

from ..plant import Plant
from . import binding, loop
from .actuator import eq5
from .mujoco_c import mj_step  # noqa: F401  (loads libmujoco into LLVM's symbol table first)

P_ACT = loop.N_POINTERS  # MjData.act, after the closed loop's pointers
N_REPLAY_POINTERS = loop.N_POINTERS + 1
ROW_WIDTH = loop.COL_INTERNALS  # the run's row layout with the virtual input u and no controller internals

mj_resetData = types.ExternalFunction("mj_resetData", types.void(types.uintp, types.uintp))


def lane_pointers(plant: Plant, data: mujoco.MjData) -> np.ndarray:
    out = np.zeros(N_REPLAY_POINTERS, dtype=np.uintp)
    out[: loop.N_POINTERS] = binding.pointers(plant, data)
    out[P_ACT] = data.act.ctypes.data
    return out


@njit(cache=True)
def replay_window(pointers, sizes, na, run_params, run_state, k0, qpos0, qvel0, act0, history, voltages, rows, fault):
    """Reset the lane's MjData, set the start state, replay len(rows) periods of ``voltages`` from
    period k0 into ``rows``; returns the complete rows (``fault`` says why fewer). ``history``: the
    log's voltages before k0, which set slew-limited motors' state (from rest at the log's start)."""
    model_ptr, data_ptr = pointers[loop.P_MODEL], pointers[loop.P_DATA]
    mj_resetData(model_ptr, data_ptr)
    if run_params[loop.R_SLEW] > 0.0:
        loop.motor_history(history, run_params, run_state, np.zeros((0, 4)))
    qpos = carray(loop._as_pointer(pointers[loop.P_QPOS]), (sizes[loop.Z_NQ],), np.float64)
    qvel = carray(loop._as_pointer(pointers[loop.P_QVEL]), (sizes[loop.Z_NV],), np.float64)
    ctrl = carray(loop._as_pointer(pointers[loop.P_CTRL]), (sizes[loop.Z_NU],), np.float64)
    qfrc = carray(loop._as_pointer(pointers[loop.P_QFRC]), (sizes[loop.Z_NV],), np.float64)
    act = carray(loop._as_pointer(pointers[P_ACT]), (max(na, 1),), np.float64)
    wstride = sizes[loop.Z_WSTRIDE]
    warnings = carray(loop._as_pointer(pointers[loop.P_WARN]), ((sizes[loop.Z_NWARN] - 1) * wstride + 1,), np.int32)[::wstride]
    for i in range(qpos.shape[0]):
        qpos[i] = qpos0[i]
    for i in range(qvel.shape[0]):
        qvel[i] = qvel0[i]
    for i in range(na):
        act[i] = act0[i]
    omega_max_sq, norm_tol = run_params[loop.R_OMEGA_MAX_SQ], run_params[loop.R_NORM_TOL]
    gimbal = run_params[loop.R_GIMBAL] != 0.0
    q_true, omega_B = np.empty(4), np.empty(3)  # the true attitude, which the replay's encoders read
    voltage_V = np.empty(4)
    u = np.empty(loop.N_U)
    internals = np.zeros(0)
    torque = np.zeros(3)
    no_gust = np.zeros((0, 3))
    for k in range(rows.shape[0]):
        k_run = k0 + k
        if not loop.check_state(qpos, qvel, gimbal, omega_max_sq, norm_tol, fault):
            return k
        for i in range(4):
            voltage_V[i] = voltages[k, i]
        eq5(voltage_V, u)
        bits = loop.apply(ctrl, voltage_V, k_run, run_params, run_state)
        loop.pivot_state(qpos, qvel, gimbal, q_true, omega_B)
        loop.record(rows[k], qpos, qvel, gimbal, q_true, voltage_V, 0, u, internals, torque, bits)
        loop.physics(model_ptr, data_ptr, qvel, qfrc, k_run, run_params, run_state, no_gust, torque)
        if loop.warned(warnings):
            fault[0] = loop.PHYSICS_WARNING
            return k + 1
    return rows.shape[0]


@njit(cache=True, parallel=True, nogil=True)
def replay_windows(pointers, sizes, na, run_params, run_state, starts, qpos0, qvel0, act0, voltages, rows, faults, done):
    """Window w (starting at period ``starts[w]``, from qpos0[w], qvel0[w], act0[w]) into rows[w];
    lane j (row j of ``pointers``) replays windows j, j + lanes, ...; ``done[w]`` = its complete rows."""
    lanes = pointers.shape[0]
    n_windows = starts.shape[0]
    length = rows.shape[1]
    for lane in prange(lanes):
        for w in range(lane, n_windows, lanes):
            k0 = starts[w]
            done[w] = replay_window(
                pointers[lane], sizes, na, run_params, run_state[lane], k0, qpos0[w], qvel0[w], act0[w],
                voltages[:k0], voltages[k0 : k0 + length], rows[w], faults[w],
            )  # fmt: skip

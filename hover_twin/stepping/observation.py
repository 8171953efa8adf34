"""What an environment's agent sees and is paid: the observation, ``info``'s values and the reward,
compiled, for :mod:`hover_twin.stepping.period`.

- :func:`observe`: what the controller of the next period will see, before the agent chooses its
  action: the sample that ``run_periods``'s own :func:`~hover_twin.core.loop.sense` takes at the
  start of that period. ``sense`` is called here on the run state and the two places it writes
  (the last encoder sample and its slot of the delay line) are put back, so the next period's
  ``run_periods`` takes the same sample from the same state: the observation is the measured
  quaternion that period's controller gets, bit for bit, quantised, noisy, delayed and dropped
  out as configured. Also the desired quaternion and its rate, the true attitude and omega_B and
  the error angle at that time.
- :func:`reward`: the reward of :class:`~hover_twin.env.settings.EnvParams`, with the weights of
  the ``weights`` row.

Layouts: an environment's ``out`` row (N_OUT): the observation (O_OBS, N_OBS values: q_meas,
q_des, d q_des / dt), then for ``info`` the true quat_wxyz and omega_B, the error angle (deg), the
applied voltages and saturation mask of the period just run, the time of the observation; the
reward of the step. ``weights`` (N_WEIGHTS): W_ERROR (per rad^2), W_EFFORT (per V^2),
W_TERMINATION (per period left).
"""

from __future__ import annotations

import math

import numpy as np
from .. import _jit  # noqa: F401  (numba's cache folder, before any cached function)
from numba import carray, njit

from ..core.loop import P_QPOS, P_QVEL, R_DELAY, R_DT, R_GIMBAL, S_RING, S_SAMPLE, Z_NQ, Z_NV, _as_pointer, pivot_state, sense
from ..quat import error_angle

# out: observation [q_meas (4), q_des (4), dq_des/dt (4)], then info and reward
O_OBS, O_MEAS, O_DES, O_RATE, N_OBS = 0, 0, 4, 8, 12
O_QUAT, O_OMEGA, O_ERROR, O_VOLTAGE, O_SAT, O_TIME, O_REWARD, N_OUT = 12, 16, 19, 20, 24, 25, 26, 27
# weights
W_ERROR, W_EFFORT, W_TERMINATION, N_WEIGHTS = 0, 1, 2, 3

DEG_PER_RAD = 180.0 / math.pi


@njit(cache=True)
def observe(i, k, j, pointers, sizes, run_params, run_states, q_des, q_rate, noise, dropout, out):
    """The observation of period k of environment i (row j of its input buffers) and the true state
    at its start into out[i]; returns the error angle (rad)."""
    ptr = pointers[i]
    qpos = carray(_as_pointer(ptr[P_QPOS]), (sizes[Z_NQ],), np.float64)
    qvel = carray(_as_pointer(ptr[P_QVEL]), (sizes[Z_NV],), np.float64)
    rp, rs, o = run_params[i], run_states[i], out[i]
    own = S_RING + 4 * (k % (int(rp[R_DELAY]) + 1))  # the slot of the delay line sense writes
    s0, s1, s2, s3 = rs[S_SAMPLE], rs[S_SAMPLE + 1], rs[S_SAMPLE + 2], rs[S_SAMPLE + 3]
    r0, r1, r2, r3 = rs[own], rs[own + 1], rs[own + 2], rs[own + 3]
    _, slot = sense(k, qpos, noise[i, j], dropout[i, j : j + 1], rp, rs)
    at = S_RING + 4 * slot
    for c in range(4):
        o[O_MEAS + c] = rs[at + c]
    rs[S_SAMPLE], rs[S_SAMPLE + 1], rs[S_SAMPLE + 2], rs[S_SAMPLE + 3] = s0, s1, s2, s3
    rs[own], rs[own + 1], rs[own + 2], rs[own + 3] = r0, r1, r2, r3
    qd = q_des[i, j]
    for c in range(4):
        o[O_DES + c] = qd[c]
        o[O_RATE + c] = q_rate[i, j, c]
    true_quat = o[O_QUAT : O_QUAT + 4]
    pivot_state(qpos, qvel, rp[R_GIMBAL] != 0.0, true_quat, o[O_OMEGA : O_OMEGA + 3])
    theta = error_angle(true_quat, qd)
    o[O_ERROR] = theta * DEG_PER_RAD
    o[O_TIME] = k * rp[R_DT]
    return theta


@njit(cache=True)
def reward(weights, theta, effort, periods_left):
    """-(error_weight theta^2 + effort_weight effort) - termination_cost periods_left: theta the error
    angle (rad) after the step, effort the sum of the squared voltages of its period (V^2),
    periods_left what the episode had left when it ended by a fault or divergence (else 0)."""
    return -weights[W_ERROR] * theta * theta - weights[W_EFFORT] * effort - weights[W_TERMINATION] * periods_left

"""Actuator shim: a controller's command to the motor voltages, then the limit.

A virtual input u (eq. 5) goes through eq. (6) with the bias V_b; a voltage command is used as it
is, clipped at 0 V below (the amplifiers do not reverse the motors). Both are then limited to
V_max, with a flag per motor that hit it.
"""

from __future__ import annotations

import math

import numpy as np
from .. import _jit  # noqa: F401  (numba's cache folder, before any cached function)
from numba import njit

from ..controllers.base import OUTPUT_VIRTUAL

# MuJoCo treats |ctrl| > 1e10 (ctrl = V^2, i.e. V > 1e5 V) like NaN: it zeroes every actuator force
MAX_SANE_VOLTAGE = 1e5


@njit(cache=True)
def _limit(v, max_voltage, voltage_V):
    """V_i limited to V_max into voltage_V; the mask (bit i: V_{i+1} was limited)."""
    mask = 0
    for i in range(4):
        if v[i] > max_voltage:
            voltage_V[i] = max_voltage
            mask |= 1 << i
        else:
            voltage_V[i] = v[i]
    return mask


@njit(cache=True)
def eq6(u1, u2, u3, bias_voltage, out):
    """Eq. (6) into ``out``: every V_i >= V_b before the limit."""
    u_hat = 0.5 * (u1 - u2 + u3)
    a = -u1 if u1 < 0.0 else 0.0
    b = (-u2 if u2 < 0.0 else 0.0) - u_hat
    v2_sq = (a if a > b else b) + bias_voltage * bias_voltage
    v1_sq = v2_sq + u_hat
    v3_sq = v1_sq + u2
    v4_sq = v2_sq + u1
    # v_i_sq >= V_b^2 >= 0 in exact arithmetic; the guard only catches rounding below 0 and lets NaN through
    out[0] = math.sqrt(0.0 if v1_sq < 0.0 else v1_sq)
    out[1] = math.sqrt(0.0 if v2_sq < 0.0 else v2_sq)
    out[2] = math.sqrt(0.0 if v3_sq < 0.0 else v3_sq)
    out[3] = math.sqrt(0.0 if v4_sq < 0.0 else v4_sq)


@njit(cache=True)
def effective_voltage(voltage_V, deadzone_V, linear_V):
    """The voltage an ideal eq. (2) motor would need for the same thrust: sqrt(s (s + c)), s = max(V - V0, 0).

    Thrust and drag torque are b Kv^2 and d Kv^2 times its square, the rotor turns at Kv times it.
    With V0 = c = 0 it is V itself, to the bit."""
    s = voltage_V - deadzone_V if voltage_V > deadzone_V else 0.0
    if linear_V == 0.0:
        return s
    return math.sqrt(s * (s + linear_V))


@njit(cache=True)
def _bounded_square(v):
    if v > MAX_SANE_VOLTAGE:  # NaN passes
        v = MAX_SANE_VOLTAGE
    elif v < -MAX_SANE_VOLTAGE:
        v = -MAX_SANE_VOLTAGE
    return v * v


@njit(cache=True)
def eq5(v, u):
    """Eq. (5) of four voltages into u: [V4^2 - V2^2, V3^2 - V1^2, V1^2 - V2^2 + V3^2 - V4^2].

    Each voltage counts at most MAX_SANE_VOLTAGE: a client's command of 1e300 V (limited to V_max)
    left u at inf - inf; every voltage a run can apply is below it, so u is eq. (5) there exactly."""
    s1, s2, s3, s4 = _bounded_square(v[0]), _bounded_square(v[1]), _bounded_square(v[2]), _bounded_square(v[3])
    u[0] = s4 - s2
    u[1] = s3 - s1
    u[2] = s1 - s2 + s3 - s4


@njit(cache=True)
def actuate(output, cmd, bias_voltage, max_voltage, voltage_V, u, scratch):
    """The applied voltages of a command into voltage_V, the virtual input into u; returns the mask.

    For a voltage command, u is eq. (5) of the command clipped at 0 V (before V_max)."""
    if output == OUTPUT_VIRTUAL:
        u[0], u[1], u[2] = cmd[0], cmd[1], cmd[2]
        eq6(cmd[0], cmd[1], cmd[2], bias_voltage, scratch)
    else:
        for i in range(4):
            c = cmd[i]
            scratch[i] = 0.0 if c < 0.0 else c  # NaN passes: the fault check sees it
        eq5(scratch, u)
    return _limit(scratch, max_voltage, voltage_V)


@njit(cache=True)
def _virtual_rows(v, u):
    for k in range(v.shape[0]):
        eq5(v[k], u[k])


def virtual_input(voltage_V: np.ndarray) -> np.ndarray:
    """Eq. (5), row-wise: (N, 4) voltages -> (N, 3) u."""
    v = np.ascontiguousarray(np.asarray(voltage_V, dtype=np.float64))
    flat = v.reshape(-1, 4)
    u = np.empty((flat.shape[0], 3))
    _virtual_rows(flat, u)
    return u.reshape(v.shape[:-1] + (3,))

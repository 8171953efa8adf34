"""Actuator shim: virtual input u (eq. 5) to motor voltages by eq. (6), then the V_max limit."""

from __future__ import annotations

import math

import numpy as np

from .params import ActuatorParams


def voltages(u1: float, u2: float, u3: float, bias_voltage: float, max_voltage: float):
    """Eq. (6): (V1, V2, V3, V4, saturated_mask); bit i of the mask set when V_{i+1} hit V_max.

    Every V_i >= V_b before the limit; after it the applied torque differs from B u.
    """
    u_hat = 0.5 * (u1 - u2 + u3)
    a = -u1 if u1 < 0.0 else 0.0
    b = (-u2 if u2 < 0.0 else 0.0) - u_hat
    v2_sq = (a if a > b else b) + bias_voltage * bias_voltage
    v1_sq = v2_sq + u_hat
    v3_sq = v1_sq + u2
    v4_sq = v2_sq + u1
    # v_i_sq >= V_b^2 >= 0 in exact arithmetic; the guard only catches rounding below 0 and lets NaN through
    v1 = math.sqrt(0.0 if v1_sq < 0.0 else v1_sq)
    v2 = math.sqrt(0.0 if v2_sq < 0.0 else v2_sq)
    v3 = math.sqrt(0.0 if v3_sq < 0.0 else v3_sq)
    v4 = math.sqrt(0.0 if v4_sq < 0.0 else v4_sq)
    mask = 0
    if v1 > max_voltage:
        v1, mask = max_voltage, mask | 1
    if v2 > max_voltage:
        v2, mask = max_voltage, mask | 2
    if v3 > max_voltage:
        v3, mask = max_voltage, mask | 4
    if v4 > max_voltage:
        v4, mask = max_voltage, mask | 8
    return v1, v2, v3, v4, mask


def virtual_input(voltage_V: np.ndarray) -> np.ndarray:
    """Eq. (5), row-wise: (N, 4) voltages -> (N, 3) u = [V4^2 - V2^2, V3^2 - V1^2, V1^2 - V2^2 + V3^2 - V4^2]."""
    sq = np.square(np.asarray(voltage_V, dtype=float))
    return np.stack([sq[..., 3] - sq[..., 1], sq[..., 2] - sq[..., 0], sq[..., 0] - sq[..., 1] + sq[..., 2] - sq[..., 3]], axis=-1)


class VoltageMap:
    """Eq. (6) with the limits of one :class:`ActuatorParams`."""

    def __init__(self, params: ActuatorParams):
        self.params = params
        self.bias_voltage = float(params.bias_voltage)
        self.max_voltage = float(params.max_voltage)

    def __call__(self, u1: float, u2: float, u3: float):
        return voltages(u1, u2, u3, self.bias_voltage, self.max_voltage)

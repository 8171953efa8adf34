"""External torques on the frame (``[disturbance]``): a constant torque over a time window, a
sinusoid and an Ornstein-Uhlenbeck gust, all in body axes, evaluated at every physics step.

The gust is advanced exactly over each physics step: g+ = a g + b n with a = exp(-dt / T),
b = sigma sqrt(1 - a^2) and n ~ N(0, 1), so its stationary standard deviation is sigma and its
autocorrelation exp(-|tau| / T) whatever the step. It starts stationary (g(0) ~ N(0, sigma^2)).
Its normals come from their own child stream of the run's seed (:mod:`hover_twin.core.inputs`).
"""

from __future__ import annotations

import math

import numpy as np
from .. import _jit  # noqa: F401  (numba's cache folder, before any cached function)
from numba import njit

from ..params import DisturbanceParams

# layout of the disturbance parameters
D_TORQUE, D_START, D_END, D_SIN_AMP, D_SIN_W, D_SIN_PHASE, D_GUST_A, D_GUST_B, D_ON, N_DIST = 0, 3, 4, 5, 8, 9, 10, 11, 14, 15


def disturbance_params(d: DisturbanceParams, physics_dt: float) -> np.ndarray:
    a = math.exp(-physics_dt / d.gust_time_constant)
    out = np.zeros(N_DIST)
    out[D_TORQUE : D_TORQUE + 3] = d.torque_body
    # the window in whole physics steps, so that its edges fall on the step they name (no rounding of t)
    out[D_START] = math.ceil(d.torque_start / physics_dt - 1e-9)
    out[D_END] = math.ceil(d.torque_end / physics_dt - 1e-9) if math.isfinite(d.torque_end) else math.inf
    out[D_SIN_AMP : D_SIN_AMP + 3] = d.sinusoid_amplitude
    out[D_SIN_W], out[D_SIN_PHASE] = d.sinusoid_frequency, d.sinusoid_phase
    out[D_GUST_A] = a
    out[D_GUST_B : D_GUST_B + 3] = [s * math.sqrt(1.0 - a * a) for s in d.gust_std]
    out[D_ON] = 1.0 if d.active else 0.0
    return out


def initial_gust(d: DisturbanceParams, rng: np.random.Generator) -> np.ndarray:
    """g(0) from the stationary distribution; drawn first from the gust stream."""
    return np.asarray(d.gust_std) * rng.standard_normal(3)


@njit(cache=True)
def torque_B(params, step, t, gust, out):
    """The disturbance torque at physics step ``step`` (time t, s) into out (N m, body axes)."""
    on = params[D_START] <= step < params[D_END]
    s = math.sin(params[D_SIN_W] * t + params[D_SIN_PHASE])
    for i in range(3):
        out[i] = (params[D_TORQUE + i] if on else 0.0) + params[D_SIN_AMP + i] * s + gust[i]


@njit(cache=True)
def advance_gust(params, gust, normals):
    a = params[D_GUST_A]
    for i in range(3):
        gust[i] = a * gust[i] + params[D_GUST_B + i] * normals[i]

"""Desired attitude trajectories: eq. (46) on one axis plus constant steps, zero elsewhere."""

from __future__ import annotations

import numpy as np

from .params import AXES, ScenarioParams
from .quat import from_euler_array


def desired_euler(scenario: ScenarioParams, time_s: np.ndarray) -> np.ndarray:
    """(N, 3) desired Z-Y-X Euler angles [roll, pitch, yaw] in radians at ``time_s``."""
    t = np.asarray(time_s, dtype=float)
    euler_deg = np.tile(np.asarray(scenario.step_deg, dtype=float), (t.size, 1))
    if scenario.track_axis in AXES:
        axis = AXES.index(scenario.track_axis)
        euler_deg[:, axis] += scenario.amplitude_deg * np.sin(scenario.frequency * t)
    return np.radians(euler_deg)


def desired_quat(scenario: ScenarioParams, time_s: np.ndarray) -> np.ndarray:
    """(N, 4) desired quat_wxyz at ``time_s``, with w >= 0 (the references stay far from 180 deg)."""
    return from_euler_array(desired_euler(scenario, time_s))

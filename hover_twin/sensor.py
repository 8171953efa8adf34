"""Sensor shim: the test bed's gimbal encoders and the measured quaternion.

From the true attitude: Z-Y-X gimbal angles, quantised to the nearest encoder count, back to a
quaternion, then relative noise on each component and normalisation. The sign of the measured
quaternion is kept continuous from sample to sample (the first sample has w >= 0), so a yaw wrap at
+/-180 deg, which turns q into -q, does not jump.
"""

from __future__ import annotations

import math

import numpy as np

from .params import SensorParams
from .quat import from_euler, to_euler


def encoder_resolution(counts_per_rev: int) -> float:
    """Angle of one count in radians; 0 for an ideal (unquantised) encoder."""
    return 2.0 * math.pi / counts_per_rev if counts_per_rev else 0.0


def quantize(angle_rad: float, resolution_rad: float) -> float:
    """Nearest encoder count (ties away from zero are not special: floor(x + 1/2))."""
    if resolution_rad == 0.0:
        return angle_rad
    return resolution_rad * math.floor(angle_rad / resolution_rad + 0.5)


def noise_multipliers(rng: np.random.Generator, n_samples: int, sigma: float) -> np.ndarray:
    """(n_samples, 4) factors 1 + sigma n, n ~ N(0, 1), one per quaternion component and sample."""
    if sigma == 0.0:
        return np.ones((n_samples, 4))
    return 1.0 + sigma * rng.standard_normal((n_samples, 4))


class GimbalSensor:
    """Encoders on roll, pitch and yaw plus the noisy quaternion the controller receives."""

    def __init__(self, params: SensorParams):
        self.params = params
        self.resolution_rad = encoder_resolution(params.counts_per_rev)
        self.reset()

    def reset(self) -> None:
        # continuity with the identity on the first sample is the rule w >= 0
        self._prev = (1.0, 0.0, 0.0, 0.0)

    def angles(self, w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
        """Encoder readings (roll, pitch, yaw) in radians of the true attitude."""
        roll, pitch, yaw = to_euler(w, x, y, z)
        res = self.resolution_rad
        if res == 0.0:
            return roll, pitch, yaw
        return (
            res * math.floor(roll / res + 0.5),
            res * math.floor(pitch / res + 0.5),
            res * math.floor(yaw / res + 0.5),
        )

    def measure(self, w: float, x: float, y: float, z: float, noise) -> tuple[float, float, float, float]:
        """Measured quat_wxyz from the true one; ``noise`` is one row of :func:`noise_multipliers`."""
        mw, mx, my, mz = from_euler(*self.angles(w, x, y, z))
        n0, n1, n2, n3 = noise
        mw *= n0
        mx *= n1
        my *= n2
        mz *= n3
        inv = 1.0 / math.sqrt(mw * mw + mx * mx + my * my + mz * mz)
        pw, px, py, pz = self._prev
        if mw * pw + mx * px + my * py + mz * pz < 0.0:
            inv = -inv
        q = (mw * inv, mx * inv, my * inv, mz * inv)
        self._prev = q
        return q

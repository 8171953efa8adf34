"""Python-side wrappers of the compiled sensor and actuator, for tests that take one sample or one
command at a time (the drivers call the compiled functions themselves)."""

import numpy as np

from hover_twin.controllers.base import OUTPUT_VIRTUAL
from hover_twin.core.actuator import actuate
from hover_twin.core.sensor import encoder_angles, encoder_resolution, initial_measurement, measure
from hover_twin.params import ActuatorParams, SensorParams


def voltages(u1, u2, u3, bias_voltage, max_voltage):
    """Eq. (6) and the limit, through the drivers' own compiled ``actuate``: (V1, V2, V3, V4, saturated_mask)."""
    cmd, v, u, scratch = np.array([u1, u2, u3, 0.0]), np.empty(4), np.empty(3), np.empty(4)
    mask = actuate(OUTPUT_VIRTUAL, cmd, bias_voltage, max_voltage, v, u, scratch)
    return float(v[0]), float(v[1]), float(v[2]), float(v[3]), int(mask)


class GimbalSensor:
    """The compiled sensor with its own state (one sample at a time)."""

    def __init__(self, params: SensorParams):
        self.params = params
        self.resolution_rad = encoder_resolution(params.counts_per_rev)
        self.reset()

    def reset(self) -> None:
        self.q_meas = initial_measurement()

    def angles(self, w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
        return encoder_angles(w, x, y, z, self.resolution_rad)

    def measure(self, w: float, x: float, y: float, z: float, noise) -> tuple[float, float, float, float]:
        measure(w, x, y, z, np.asarray(noise, dtype=np.float64), self.resolution_rad, self.q_meas)
        return tuple(self.q_meas.tolist())


class VoltageMap:
    """Eq. (6) with the limits of one ActuatorParams."""

    def __init__(self, params: ActuatorParams):
        self.params = params
        self.bias_voltage = float(params.bias_voltage)
        self.max_voltage = float(params.max_voltage)

    def __call__(self, u1: float, u2: float, u3: float):
        return voltages(u1, u2, u3, self.bias_voltage, self.max_voltage)

"""A command set from outside the loop each period (a Gymnasium agent's action, a replayed log).

Its state holds the command: the caller writes V1..V4 (``output = OUTPUT_VOLTAGE``) or u1..u3
(``OUTPUT_VIRTUAL``) into ``state[0:4]`` before the period runs; the control hands it on unchanged,
so the command goes through the same actuator shim, limit and checks as any controller's.
"""

from __future__ import annotations

import numpy as np
from .. import _jit  # noqa: F401  (numba's cache folder, before any cached function)
from numba import njit

from .base import OUTPUT_VOLTAGE, CompiledController

KIND = 2
N_STATE = 4


@njit(cache=True)
def control(params, state, q_meas, q_des, cmd, internals):
    for i in range(4):
        cmd[i] = state[i]


class ExternalCommand(CompiledController):
    name = "external"
    kind = KIND
    internal_names = ()

    def __init__(self, output: int = OUTPUT_VOLTAGE):
        self.output = output
        self.params = np.zeros(1)
        self.reset()

    def initial_state(self) -> np.ndarray:
        return np.zeros(N_STATE)

"""The compiled controllers, selected by ``kind`` inside compiled code.

A branch per controller keeps the core's loops one cached machine-code function each (numba
cannot cache a function that takes another compiled function as an argument). A new compiled
controller adds its step here and a ``kind``.
"""

from __future__ import annotations

from .. import _jit  # noqa: F401  (numba's cache folder, before any cached function)
from numba import njit

from . import external, lqr, paper


@njit(cache=True)
def step(kind, params, state, q_meas, q_des, cmd, internals):
    if kind == paper.KIND:
        paper.step(params, state, q_meas, q_des, cmd, internals)
    elif kind == lqr.KIND:
        lqr.step(params, state, q_meas, q_des, cmd, internals)
    elif kind == external.KIND:
        external.step(params, state, q_meas, q_des, cmd, internals)
    else:
        cmd[:] = 0.0  # unknown kind: refused before any run (make_controller); never reached

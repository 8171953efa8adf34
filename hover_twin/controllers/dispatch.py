"""The compiled controllers, selected by ``kind`` inside compiled code.

The branches come from the registry (:data:`hover_twin.controllers.REGISTRY`), plus the external
command that the env and the real-time server write into: :data:`CONTROLS` is the (kind, control) of
every compiled controller, and :func:`control` unrolls over it at compile time. One dispatch keeps
the core's loops one cached machine-code function each (numba cannot cache a function that takes
another compiled function as an argument); a new controller needs no line here.
"""

from __future__ import annotations

import warnings

from .. import _jit  # noqa: F401  (numba's cache folder, before any cached function)
from numba import literal_unroll, njit
from numba.core.errors import NumbaExperimentalFeatureWarning

from . import external, modules

# the unrolled tuple of compiled controls is typed with numba's first-class function types
warnings.filterwarnings("ignore", message=".*First-class function type feature is experimental", category=NumbaExperimentalFeatureWarning)

_COMPILED = (*modules(), external)
CONTROLS = tuple((m.KIND, m.control) for m in _COMPILED)
if len({kind for kind, _ in CONTROLS}) != len(CONTROLS):
    _kinds = ", ".join(f"{m.__name__.rsplit('.', 1)[-1]} {m.KIND}" for m in _COMPILED)
    raise ImportError(f"hover_twin.controllers: two compiled controllers share a KIND ({_kinds})")


@njit(cache=True)
def control(kind, params, state, q_meas, q_des, cmd, internals):
    cmd[:] = 0.0  # an unknown kind is refused before any run (make_controller); never reached
    for entry in literal_unroll(CONTROLS):
        if kind == entry[0]:
            entry[1](params, state, q_meas, q_des, cmd, internals)

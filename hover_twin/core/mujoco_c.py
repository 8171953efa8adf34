"""MuJoCo's C library as seen from compiled code.

The ``mujoco`` package's own ``libmujoco`` is loaded into LLVM's symbol table, so compiled code
calls ``mj_step`` on the very MjModel/MjData the bindings created (``_address``), with no Python
in between. A warning inside such a call must not call back into Python (a batch runs in threads
without the GIL): :func:`quiet_engine` installs a C handler that does nothing for the duration
(MuJoCo still counts every warning in ``MjData.warning``, and the run reads the counters) and
switches MuJoCo's stage timers off.
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import os
import threading

import llvmlite.binding as llvm
import mujoco
from .. import _jit  # noqa: F401  (numba's cache folder, before any cached function)
from numba import cfunc, types

_candidates = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*")))
if not _candidates:  # pragma: no cover - a mujoco wheel without its shared library
    raise ImportError(f"libmujoco not found beside {mujoco.__file__}")
LIBRARY_PATH = _candidates[-1]
llvm.load_library_permanently(LIBRARY_PATH)
_lib = ctypes.CDLL(LIBRARY_PATH)  # the same loaded library as the bindings': dlopen shares it

# pointers as uintp: the C ABI passes them like size_t
mj_step = types.ExternalFunction("mj_step", types.void(types.uintp, types.uintp))


@cfunc(types.void(types.voidptr), cache=True)
def _ignore_warning(message):  # the counters in MjData.warning carry the information
    pass


_SLOTS = (ctypes.c_void_p.in_dll(_lib, "mju_user_warning"), ctypes.c_void_p.in_dll(_lib, "mjcb_time"))


def engine_slots() -> tuple[ctypes.c_void_p, ctypes.c_void_p]:
    """libmujoco's global warning handler slot and its stage timer slot."""
    return _SLOTS


_scope_lock = threading.Lock()
_scope_depth = 0
_scope_saved: tuple = (None, None)


@contextlib.contextmanager
def quiet_engine():
    """While the block runs, MuJoCo's warnings are only counted and its stage timers are off.

    Warnings: a compiled run has no GIL to call a Python handler with; the counters in
    MjData.warning carry the information. Timers: the bindings install ``mjcb_time``, so every
    mj_step reads the clock around each stage for MjData.timer; on this model that costs about a
    quarter of a step (measured, ``scripts/bench.py``), and no run reads those timers. Nested and
    concurrent blocks (threads) share one scope: the first saves the two slots, the last puts
    them back.
    """
    global _scope_depth, _scope_saved
    warn, timer = _SLOTS
    with _scope_lock:
        if _scope_depth == 0:
            _scope_saved = (warn.value, timer.value)
            warn.value, timer.value = _ignore_warning.address, None
        _scope_depth += 1
    try:
        yield
    finally:
        with _scope_lock:
            _scope_depth -= 1
            if _scope_depth == 0:
                warn.value, timer.value = _scope_saved


def warning_counts(data: mujoco.MjData) -> dict[mujoco.mjtWarning, int]:
    numbers = data.warning.number
    return {mujoco.mjtWarning(i): int(n) for i, n in enumerate(numbers) if n}


def warning_message(data: mujoco.MjData) -> str:
    """MuJoCo's text of the first warning counted (as its own handler would print it) and the counts."""
    counts = warning_counts(data)
    if not counts:
        return "no warning counted"
    first = next(iter(counts))
    text = mujoco.mju_warningText(first, int(data.warning.lastinfo[int(first)]))
    return f"{text} ({', '.join(f'{w.name} x{n}' for w, n in counts.items())})"

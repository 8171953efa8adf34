"""Environments stepped one control period at a time, alone or many in threads: the compiled side of
:mod:`hover_twin.env` (also the real-time server's, :mod:`hover_twin.realtime`), importable without
gymnasium.

An environment is a run whose controller is :class:`~hover_twin.controllers.external.ExternalCommand`:
:func:`env_period` writes the agent's action into that controller's state and calls
:func:`hover_twin.core.loop.run_periods` for exactly one period, so the action goes through the
run's own sensor, actuator shim, V_max limit and saturation flags, fault checks, row layout and
physics substeps; there is no second copy of the loop. Around that one call:

- the check of the state after the period (:func:`~hover_twin.core.loop.check_state`, which the
  run makes at the start of the next period it runs): divergence ends the episode at the step
  that caused it, with the fault code (so the status and message) the run gives.
- the observation of the next period and the reward (:mod:`hover_twin.stepping.observation`).

:func:`env_periods` advances every active environment by one period in ``prange`` threads, each on
its own MjData with its own period counter (after autoresets the environments of a vector are at
different periods). Inside these calls a MuJoCo warning is only counted and MuJoCo's stage timers
are off: :func:`env_periods` (without the GIL) runs inside :func:`~hover_twin.core.mujoco_c.quiet_engine`,
whose scopes are shared by every thread; :func:`one_env_period` (a single env's period, with the GIL held
throughout) switches the two slots in compiled code (columns P_WARN_SLOT, P_QUIET, P_TIME_SLOT
of the pointers), which saves a context manager per step.

Arrays, one row (or block) per environment i, all float64 ones packed into one buffer ``fw`` and
the counters with the layout into one int64 array ``iw`` (:class:`Workspace`, :func:`unpack`), so
that a call from Python passes four arrays, not twenty (the dispatcher costs about 0.1 us per
array argument, a step's whole Python budget a few us):

- ``counters``: K the next period to run, BASE the period of row 0 of the input buffers, N the
  episode's periods, DONE set once the episode has ended (a step then returns ENDED).
- input buffers of the C + 1 periods BASE .. BASE + C (the period an action is applied in and the
  next one, whose observation the step returns): ``q_des``, ``q_rate`` (d q_des / dt), ``noise``
  (C + 1, 4), ``gusts`` ((C + 1) substeps or 0, 3), ``dropout`` (C + 1 or 0). A step whose next
  period is BASE + C returns REFILL: the caller moves row C to row 0 and draws the next C periods.
- ``rows`` (R, columns): the run's row of period k goes to row (k - BASE) mod R (R = C keeps the
  rows of a chunk for a recording, R = 1 only the last).
- ``out`` (N_OUT) and ``weights`` (N_WEIGHTS): in the layouts of :mod:`hover_twin.stepping.observation`.
- ``work``: each environment's scratch for :func:`~hover_twin.core.loop.run_periods` (a step allocates nothing).
"""

from __future__ import annotations

import ctypes

import numpy as np
from .. import _jit  # noqa: F401  (numba's cache folder, before any cached function)
from numba import carray, njit, prange

from ..controllers.base import OUTPUT_VIRTUAL
from ..core import mujoco_c
from ..core.loop import (
    N_FAULT,
    N_POINTERS,
    N_SIZES,
    OK,
    P_QPOS,
    P_QVEL,
    R_GIMBAL,
    R_NORM_TOL,
    R_OMEGA_MAX_SQ,
    R_SUBSTEPS,
    Z_NQ,
    Z_NV,
    _as_pointer,
    check_state,
    run_periods,
    scratch_size,
)
from ..result import COL_SAT_MASK, COL_VOLTAGE
from .observation import DEG_PER_RAD, N_OUT, N_WEIGHTS, O_ERROR, O_REWARD, O_SAT, O_VOLTAGE, observe, reward
from ..core.binding import pointers

# counters
K, BASE, N, DONE, N_COUNTERS = 0, 1, 2, 3, 4
# outcomes of env_period
ENDED, BAD_ACTION, RUNNING, TERMINATED, TRUNCATED, REFILL = -2, -1, 0, 1, 2, 3
# pointers: binding.pointers' columns, then MuJoCo's warning handler slot, the quiet handler and the timer slot
P_WARN_SLOT, P_QUIET, P_TIME_SLOT, N_ENV_POINTERS = N_POINTERS, N_POINTERS + 1, N_POINTERS + 2, N_POINTERS + 3

V0 = COL_VOLTAGE.start

# -- the packed workspace ------------------------------------------------------------------------

REGIONS = (
    "ctl_params",
    "cmds",
    "run_params",
    "run_states",
    "faults",
    "q_des",
    "q_rate",
    "noise",
    "gusts",
    "dropout",
    "rows",
    "out",
    "weights",
    "work",
)
R_CTL, R_CMDS, R_RP, R_RS, R_FAULTS, R_QDES, R_QRATE, R_NOISE, R_GUSTS, R_DROPOUT, R_ROWS, R_OUT, R_WEIGHTS, R_WORK = range(len(REGIONS))
# iw: the header (kind, output, sizes, binding.sizes, the offset of each region in fw), then the counters
H_KIND, H_OUTPUT, H_NUM, H_CHUNK, H_ROWS, H_COLS, H_GUSTS, H_DROPOUT, H_STATE, H_PARAMS, H_CTL, H_WORK = range(12)
H_SIZES = 12
H_OFFSETS = H_SIZES + N_SIZES
HEADER = H_OFFSETS + len(REGIONS)


def env_pointers(plant, data) -> np.ndarray:
    """:func:`hover_twin.core.binding.pointers` of one environment's MjData, then the warning slot, the quiet handler
    and the timer slot."""
    warn_slot, time_slot = mujoco_c.engine_slots()
    extra = np.array([ctypes.addressof(warn_slot), mujoco_c._ignore_warning.address, ctypes.addressof(time_slot)], dtype=np.uintp)
    return np.concatenate([pointers(plant, data), extra])


def region_shapes(num, chunk, substeps, gusty, dropouts, state_width, columns, rows_kept, n_params, n_ctl) -> dict[str, tuple]:
    c1 = chunk + 1
    return {
        "ctl_params": (n_ctl,),
        "cmds": (num, 4),
        "run_params": (num, n_params),
        "run_states": (num, state_width),
        "faults": (num, N_FAULT),
        "q_des": (num, c1, 4),
        "q_rate": (num, c1, 4),
        "noise": (num, c1, 4),
        "gusts": (num, c1 * substeps if gusty else 0, 3),
        "dropout": (num, c1 if dropouts else 0),
        "rows": (num, rows_kept, columns),
        "out": (num, N_OUT),
        "weights": (N_WEIGHTS,),
        "work": (num, scratch_size(columns)),
    }


class Workspace:
    """``fw`` and ``iw`` for the region shapes of :func:`region_shapes`; ``views[name]``: numpy views of the regions."""

    def __init__(self, kind: int, output: int, shapes: dict[str, tuple], sizes: np.ndarray):
        counts = [int(np.prod(shapes[name])) for name in REGIONS]
        offsets = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        num = shapes["cmds"][0]
        self.fw = np.zeros(int(sum(counts)))
        self.iw = iw = np.zeros(HEADER + num * N_COUNTERS, dtype=np.int64)
        iw[H_KIND], iw[H_OUTPUT], iw[H_NUM], iw[H_CHUNK] = kind, output, num, shapes["q_des"][1] - 1
        iw[H_ROWS], iw[H_COLS] = shapes["rows"][1:]
        iw[H_GUSTS], iw[H_DROPOUT] = shapes["gusts"][1], shapes["dropout"][1]
        iw[H_STATE], iw[H_PARAMS], iw[H_CTL] = shapes["run_states"][1], shapes["run_params"][1], shapes["ctl_params"][0]
        iw[H_WORK] = shapes["work"][1]
        iw[H_SIZES:H_OFFSETS] = sizes
        iw[H_OFFSETS:HEADER] = offsets
        self.views = {name: self.fw[o : o + c].reshape(shapes[name]) for name, o, c in zip(REGIONS, offsets, counts)}
        self.counters = iw[HEADER:].reshape(num, N_COUNTERS)


@njit(cache=True)
def _region(base, offset, shape):
    """A float64 view of fw's region at ``offset`` (carray over its memory: cheaper than reshape)."""
    return carray(_as_pointer(base + 8 * offset), shape, np.float64)


@njit(cache=True)
def unpack(fw, iw):
    """The regions of ``fw``, binding.sizes and the counters as arrays (views over their memory, no copies;
    valid while fw and iw live)."""
    num, c1 = iw[H_NUM], iw[H_CHUNK] + 1
    o = iw[H_OFFSETS:HEADER]
    base = fw.ctypes.data
    ctl = _region(base, o[R_CTL], (iw[H_CTL],))
    cmds = _region(base, o[R_CMDS], (num, 4))
    rp = _region(base, o[R_RP], (num, iw[H_PARAMS]))
    rs = _region(base, o[R_RS], (num, iw[H_STATE]))
    faults = _region(base, o[R_FAULTS], (num, N_FAULT))
    q_des = _region(base, o[R_QDES], (num, c1, 4))
    q_rate = _region(base, o[R_QRATE], (num, c1, 4))
    noise = _region(base, o[R_NOISE], (num, c1, 4))
    gusts = _region(base, o[R_GUSTS], (num, iw[H_GUSTS], 3))
    dropout = _region(base, o[R_DROPOUT], (num, iw[H_DROPOUT]))
    rows = _region(base, o[R_ROWS], (num, iw[H_ROWS], iw[H_COLS]))
    out = _region(base, o[R_OUT], (num, N_OUT))
    weights = _region(base, o[R_WEIGHTS], (N_WEIGHTS,))
    work = _region(base, o[R_WORK], (num, iw[H_WORK]))
    sizes = iw[H_SIZES:H_OFFSETS]
    counters = carray(_as_pointer(iw.ctypes.data + 8 * HEADER), (num, N_COUNTERS), np.int64)
    return ctl, cmds, rp, rs, faults, q_des, q_rate, noise, gusts, dropout, rows, out, weights, work, sizes, counters


@njit(cache=True)
def _quiet_engine(pointers):
    """MuJoCo's warnings only counted and its stage timers off, as under :func:`~hover_twin.core.mujoco_c.quiet_engine`;
    returns what the two slots held. Only for calls that hold the GIL from here to :func:`_restore_engine`
    (:func:`one_env_period`): no Python scope can begin or end meanwhile, and a scope already open (a run
    in another thread) has the slots quiet, so saving and restoring them changes nothing."""
    warn = carray(_as_pointer(pointers[0, P_WARN_SLOT]), (1,), np.uintp)
    timer = carray(_as_pointer(pointers[0, P_TIME_SLOT]), (1,), np.uintp)
    previous = (warn[0], timer[0])
    warn[0] = pointers[0, P_QUIET]
    timer[0] = 0
    return previous


@njit(cache=True)
def _restore_engine(pointers, previous):
    carray(_as_pointer(pointers[0, P_WARN_SLOT]), (1,), np.uintp)[0] = previous[0]
    carray(_as_pointer(pointers[0, P_TIME_SLOT]), (1,), np.uintp)[0] = previous[1]


# -- one environment, one period -----------------------------------------------------------------


@njit(cache=True)
def env_period(
    i, kind, output, ctl_params, cmds, pointers, sizes, run_params, run_states, faults, q_des, q_rate, noise, gusts, dropout,
    rows, counters, out, weights, work, action,
):  # fmt: skip
    """One period of environment i with ``action`` as the command; returns RUNNING, REFILL, TERMINATED,
    TRUNCATED, or, without running anything, BAD_ACTION (not ``width`` values) or ENDED (no episode)."""
    width = 3 if output == OUTPUT_VIRTUAL else 4
    if action.ndim != 1 or action.shape[0] != width:
        return BAD_ACTION
    if counters[i, DONE] != 0 or counters[i, K] >= counters[i, N]:
        return ENDED
    cmd = cmds[i]
    for c in range(width):
        cmd[c] = action[c]
    rp, rs, fault, o = run_params[i], run_states[i], faults[i], out[i]
    k, base, n = counters[i, K], counters[i, BASE], counters[i, N]
    j = k - base
    r = j % rows.shape[1]
    substeps = int(rp[R_SUBSTEPS])
    g = gusts[i]
    gust = g[j * substeps : (j + 1) * substeps] if g.shape[0] > 0 else g
    m = run_periods(
        kind, output, ctl_params, cmd, pointers[i], sizes, rp, rs, k, q_des[i, j : j + 1], noise[i, j : j + 1], gust,
        dropout[i, j : j + 1], rows[i, r : r + 1], fault, work[i],
    )  # fmt: skip
    if m == 0:  # the command was refused (non-finite or absurd): the period did not run, the state is that of period k
        for c in range(4):
            o[O_VOLTAGE + c] = 0.0
        o[O_SAT] = 0.0
        theta = o[O_ERROR] / DEG_PER_RAD
        o[O_REWARD] = reward(weights, theta, 0.0, n - k)
        counters[i, DONE] = 1
        return TERMINATED
    k1 = k + 1
    counters[i, K] = k1
    row = rows[i, r]
    effort = 0.0
    for c in range(4):
        v = row[V0 + c]
        o[O_VOLTAGE + c] = v
        effort += v * v
    o[O_SAT] = row[COL_SAT_MASK]
    code = RUNNING
    if fault[0] != OK:  # a MuJoCo warning inside the period
        code = TERMINATED
    elif k1 >= n:  # the run checks the state only at the start of a period it runs
        code = TRUNCATED
    else:
        ptr = pointers[i]
        qpos = carray(_as_pointer(ptr[P_QPOS]), (sizes[Z_NQ],), np.float64)
        qvel = carray(_as_pointer(ptr[P_QVEL]), (sizes[Z_NV],), np.float64)
        if not check_state(qpos, qvel, rp[R_GIMBAL] != 0.0, rp[R_OMEGA_MAX_SQ], rp[R_NORM_TOL], fault):
            code = TERMINATED
    theta = observe(i, k1, k1 - base, pointers, sizes, run_params, run_states, q_des, q_rate, noise, dropout, out)
    o[O_REWARD] = reward(weights, theta, effort, n - k1 if code == TERMINATED else 0)
    if code != RUNNING:
        counters[i, DONE] = 1
    elif k1 - base == q_des.shape[1] - 1:
        code = REFILL
    return code


# -- calls from Python ---------------------------------------------------------------------------


@njit(cache=True)
def one_env_period(i, fw, iw, pointers, action):
    """:func:`env_period` of environment i under :func:`_quiet_engine` (a :class:`~hover_twin.env.HoverEnv` step)."""
    ctl, cmds, rp, rs, faults, q_des, q_rate, noise, gusts, dropout, rows, out, weights, work, sizes, counters = unpack(fw, iw)
    previous = _quiet_engine(pointers)
    code = env_period(
        i, iw[H_KIND], iw[H_OUTPUT], ctl, cmds, pointers, sizes, rp, rs, faults, q_des, q_rate, noise, gusts, dropout, rows,
        counters, out, weights, work, action,
    )  # fmt: skip
    _restore_engine(pointers, previous)
    return code


@njit(cache=True, parallel=True, nogil=True)
def env_periods(active, fw, iw, pointers, actions, codes):
    """:func:`env_period` of every active environment i with actions[i], in threads; codes[i] its outcome.
    Call it inside :func:`~hover_twin.core.mujoco_c.quiet_engine`: it runs without the GIL, beside
    other runs whose scopes the slots are shared with."""
    ctl, cmds, rp, rs, faults, q_des, q_rate, noise, gusts, dropout, rows, out, weights, work, sizes, counters = unpack(fw, iw)
    kind, output = iw[H_KIND], iw[H_OUTPUT]
    for i in prange(active.shape[0]):
        if active[i]:
            codes[i] = env_period(
                i, kind, output, ctl, cmds, pointers, sizes, rp, rs, faults, q_des, q_rate, noise, gusts, dropout, rows,
                counters, out, weights, work, actions[i],
            )  # fmt: skip


@njit(cache=True)
def observe_one(i, fw, iw, pointers):
    """:func:`observe` of environment i (after its reset)."""
    ctl, cmds, rp, rs, faults, q_des, q_rate, noise, gusts, dropout, rows, out, weights, work, sizes, counters = unpack(fw, iw)
    k = counters[i, K]
    observe(i, k, k - counters[i, BASE], pointers, sizes, rp, rs, q_des, q_rate, noise, dropout, out)

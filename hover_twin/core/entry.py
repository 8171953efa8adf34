"""The compiled entry points behind keyword-only, shape-checked calls (as ``mujoco.rollout`` is over its C++ loop).

The compiled functions of :mod:`.loop` and :mod:`.replay` take a dozen and more positional
arrays in the layouts those modules describe, and trust them: numba does not check bounds, so a
wrong shape reads or writes past an array, and a wrong dtype, layout or a read-only array makes
numba compile another version (seconds) or refuse. Each class here binds the arrays of one run
(one batch, one plant's replay) once, by keyword, checks them against each other, and is then
called once per chunk with the arrays that change, by keyword; every check runs per call, not
per period, and the compiled function gets the very arrays it was given, so a call through here
gives the same numbers as the direct call, bit for bit.

A wrong argument is one ``ValueError`` naming it, what was expected and what it got, e.g.
``run_periods: rows: expected float64 (500, 34), C-contiguous, writable; got float64 (500, 33)``.

- :class:`RunPeriods`: :func:`~hover_twin.core.loop.run_periods`, one run over a chunk of periods;
- :class:`BatchPeriods`: :func:`~hover_twin.core.loop.run_batch_periods`, periods k0..k1-1 of many runs;
- :class:`ReplayWindows`: :func:`~hover_twin.core.open_loop.replay_windows`, logged voltages replayed in windows.

(The per-period path of the env and the real-time server, :mod:`hover_twin.stepping.period`, calls
``run_periods`` from compiled code.)
"""

from __future__ import annotations

import numpy as np

from . import loop, open_loop
from .disturbance import N_DIST

__all__ = ["RunPeriods", "BatchPeriods", "ReplayWindows"]

N_RUN_PARAMS = loop.R_DIST + N_DIST
MIN_COLUMNS = loop.COL_INTERNALS  # the state columns and u1..u3
_F64, _I64, _BOOL, _PTR = np.dtype(np.float64), np.dtype(np.int64), np.dtype(np.bool_), np.dtype(np.uintp)


def _shape_text(shape) -> str:
    return "(" + ", ".join(str(d) for d in shape) + ("," if len(shape) == 1 else "") + ")"


class _Check:
    """Arguments of one entry point checked against each other: a named dimension (a str in a
    shape) takes its size from the first array that has it, and every later one must agree."""

    __slots__ = ("where", "dims")

    def __init__(self, where: str, **dims: int):
        self.where = where
        self.dims = dict(dims)

    def fail(self, name: str, expected: str, got: str):
        raise ValueError(f"{self.where}: {name}: expected {expected}; got {got}")

    def array(self, name: str, value, dtype: np.dtype, *shapes: tuple, writable: bool = False) -> np.ndarray:
        """``value`` as it is, if it has ``dtype``, one of ``shapes``, C order (and is writable)."""
        if isinstance(value, np.ndarray) and value.dtype == dtype:
            flags = value.flags
            if flags.c_contiguous and (flags.writeable or not writable):
                dims, got = self.dims, value.shape
                for shape in shapes:
                    if len(shape) != len(got):
                        continue
                    for e, g in zip(shape, got):
                        if (dims.get(e, g) if isinstance(e, str) else e) != g:
                            break
                    else:
                        for e, g in zip(shape, got):
                            if isinstance(e, str):
                                dims[e] = g
                        return value
        self.refuse(name, value, dtype, shapes, writable)

    def refuse(self, name: str, value, dtype: np.dtype, shapes: tuple, writable: bool):
        options = [tuple(self.dims.get(d, d) if isinstance(d, str) else d for d in shape) for shape in shapes]
        expected = f"{dtype} " + " or ".join(_shape_text(s) for s in options) + ", C-contiguous" + (", writable" if writable else "")
        if not isinstance(value, np.ndarray):
            self.fail(name, expected, f"{type(value).__name__}")
        flags = "" if value.flags.c_contiguous else ", not C-contiguous"
        flags += ", read-only" if writable and not value.flags.writeable else ""
        self.fail(name, expected, f"{value.dtype} {_shape_text(value.shape)}{flags}")

    def integer(self, name: str, value, low: int = 0, high: int | None = None) -> int:
        """``value`` if it is an integer in [low, high]."""
        span = f"an integer >= {low}" if high is None else f"an integer in [{low}, {high}]"
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            self.fail(name, span, f"{type(value).__name__} {value!r}")
        if value < low or (high is not None and value > high):
            self.fail(name, span, repr(value))
        return value


def _fits(value, shape: tuple) -> bool:
    """The quick test of a float64 array (the full one, :meth:`_Check.array`, says what is wrong)."""
    return value.__class__ is np.ndarray and value.shape == shape and value.dtype == _F64 and value.flags.c_contiguous


def _check_sizes(check: _Check, sizes) -> np.ndarray:
    check.array("sizes", sizes, _I64, (loop.N_SIZES,))
    nq, nv, nu, nwarn, wstride = (int(x) for x in sizes)
    if nq < 4 or nv < 3 or nu < 4 or nwarn < 1 or wstride < 1:
        check.fail("sizes", "nq >= 4, nv >= 3, nu >= 4, warnings >= 1, stride >= 1 (core.binding.sizes)", f"{sizes.tolist()}")
    return sizes


def _check_run_state(check: _Check, name: str, run_state: np.ndarray, delays) -> None:
    need = loop.run_state_size(int(np.max(delays)) if np.size(delays) else 0)
    if run_state.shape[-1] < need:
        check.fail(name, f"at least {need} values per run (core.loop.run_state_size of the sensor delay)", f"{run_state.shape[-1]}")


class RunPeriods:
    """One run's compiled periods: bind its arrays once, then ``periods(k0=..., q_des=..., noise=...,
    gust_normals=..., dropout=..., rows=...)`` per chunk (returns the complete rows, as
    :func:`~hover_twin.core.loop.run_periods`). ``work`` (:func:`~hover_twin.core.loop.scratch_size`
    of the table's columns) fixes the columns of ``rows``."""

    __slots__ = ("kind", "output", "ctl_params", "ctl_state", "pointers", "sizes", "run_params", "run_state", "fault", "work", "columns", "substeps")

    def __init__(self, *, kind, output, ctl_params, ctl_state, pointers, sizes, run_params, run_state, fault, work):
        check = _Check("run_periods")
        self.kind = check.integer("kind", kind)
        self.output = check.integer("output", output, 0, 1)
        self.ctl_params = check.array("ctl_params", ctl_params, _F64, ("p",))
        self.ctl_state = check.array("ctl_state", ctl_state, _F64, ("s",), writable=True)
        self.pointers = check.array("pointers", pointers, _PTR, (loop.N_POINTERS,))
        self.sizes = _check_sizes(check, sizes)
        self.run_params = check.array("run_params", run_params, _F64, (N_RUN_PARAMS,))
        self.run_state = check.array("run_state", run_state, _F64, ("w",), writable=True)
        _check_run_state(check, "run_state", run_state, run_params[loop.R_DELAY])
        self.fault = check.array("fault", fault, _F64, (loop.N_FAULT,), writable=True)
        self.work = check.array("work", work, _F64, ("scratch",), writable=True)
        self.columns = work.shape[0] - loop.scratch_size(0)
        if self.columns < MIN_COLUMNS:
            check.fail("work", f"at least core.loop.scratch_size({MIN_COLUMNS}) = {loop.scratch_size(MIN_COLUMNS)} values", f"{work.shape[0]}")
        self.substeps = int(run_params[loop.R_SUBSTEPS])

    def __call__(self, *, k0: int, q_des, noise, gust_normals, dropout, rows) -> int:
        # a single run calls this once per chunk: the usual arguments pass a quick test, the rest the full check
        n = q_des.shape[0] if q_des.__class__ is np.ndarray and q_des.ndim == 2 else -1
        quick = (
            k0.__class__ is int and k0 >= 0 and _fits(q_des, (n, 4)) and _fits(noise, (n, 4))
            and (_fits(gust_normals, (n * self.substeps, 3)) or _fits(gust_normals, (0, 3)))
            and (_fits(dropout, (n,)) or _fits(dropout, (0,))) and _fits(rows, (n, self.columns)) and rows.flags.writeable
        )  # fmt: skip
        if not quick:
            self._check(k0, q_des, noise, gust_normals, dropout, rows)
        return loop.run_periods(
            self.kind, self.output, self.ctl_params, self.ctl_state, self.pointers, self.sizes, self.run_params, self.run_state,
            k0, q_des, noise, gust_normals, dropout, rows, self.fault, self.work,
        )  # fmt: skip

    def _check(self, k0, q_des, noise, gust_normals, dropout, rows) -> None:
        check = _Check("run_periods")
        check.integer("k0", k0)
        check.array("q_des", q_des, _F64, ("n", 4))
        n = check.dims["n"]
        check.array("noise", noise, _F64, (n, 4))
        check.array("gust_normals", gust_normals, _F64, (n * self.substeps, 3), (0, 3))
        check.array("dropout", dropout, _F64, (n,), (0,))
        check.array("rows", rows, _F64, (n, self.columns), writable=True)


class BatchPeriods:
    """A batch's compiled periods: every array of the runs bound once (row i of each is run i; the
    inputs and the table cover the whole run, ``n`` periods), then ``periods(active=..., k0=...,
    k1=..., done=...)`` per chunk (as :func:`~hover_twin.core.loop.run_batch_periods`)."""

    __slots__ = ("args", "nsim", "n")

    def __init__(
        self, *, kind, output, ctl_params, ctl_states, pointers, sizes, run_params, run_states, q_des, noise, gust_normals,
        dropout, rows, faults, work,
    ):  # fmt: skip
        check = _Check("run_batch_periods")
        check.integer("kind", kind)
        check.integer("output", output, 0, 1)
        check.array("ctl_params", ctl_params, _F64, ("runs", "p"))
        check.array("ctl_states", ctl_states, _F64, ("runs", "s"), writable=True)
        check.array("pointers", pointers, _PTR, ("runs", loop.N_POINTERS))
        _check_sizes(check, sizes)
        check.array("run_params", run_params, _F64, ("runs", N_RUN_PARAMS))
        substeps = run_params[:, loop.R_SUBSTEPS]
        if substeps.size and not np.all(substeps == substeps[0]):
            check.fail("run_params", "one number of physics steps per period for every run", f"{sorted(set(substeps.tolist()))}")
        check.array("run_states", run_states, _F64, ("runs", "w"), writable=True)
        _check_run_state(check, "run_states", run_states, run_params[:, loop.R_DELAY])
        check.array("q_des", q_des, _F64, ("runs", "n", 4))
        runs, n = check.dims["runs"], check.dims["n"]
        check.array("noise", noise, _F64, (runs, n, 4))
        steps = n * int(substeps[0]) if substeps.size else 0
        check.array("gust_normals", gust_normals, _F64, (runs, steps, 3), (runs, 0, 3))
        check.array("dropout", dropout, _F64, (runs, n), (runs, 0))
        check.array("rows", rows, _F64, (runs, n, "columns"), writable=True)
        columns = check.dims["columns"]
        if columns < MIN_COLUMNS:
            check.fail("rows", f"at least {MIN_COLUMNS} columns", f"{columns}")
        check.array("faults", faults, _F64, (runs, loop.N_FAULT), writable=True)
        check.array("work", work, _F64, (runs, loop.scratch_size(columns)), writable=True)
        self.args = (kind, output, ctl_params, ctl_states, pointers, sizes, run_params, run_states, q_des, noise, gust_normals, dropout, rows, faults, work)
        self.nsim, self.n = runs, n

    def __call__(self, *, active, k0: int, k1: int, done) -> None:
        check = _Check("run_batch_periods")
        check.array("active", active, _BOOL, (self.nsim,))
        check.integer("k0", k0, 0, self.n)
        check.integer("k1", k1, k0, self.n)
        check.array("done", done, _I64, (self.nsim,), writable=True)
        loop.run_batch_periods(*self.args, active, k0, k1, done)


class ReplayWindows:
    """One plant's replay of logged voltages in windows (:func:`~hover_twin.core.open_loop.replay_windows`):
    the lanes' MjData and the windows bound once, then ``replay(qpos0=..., qvel0=..., act0=...)``
    with the windows' start states per call; the rows, faults and complete rows land in the bound
    ``rows``, ``faults``, ``done``."""

    __slots__ = ("args", "out", "windows", "nq", "nv", "nact")

    def __init__(self, *, pointers, sizes, na, run_params, run_state, starts, voltages, rows, faults, done):
        check = _Check("replay_windows")
        check.array("pointers", pointers, _PTR, ("lanes", open_loop.N_REPLAY_POINTERS))
        _check_sizes(check, sizes)
        check.integer("na", na)
        check.array("run_params", run_params, _F64, (N_RUN_PARAMS,))
        check.array("run_state", run_state, _F64, ("lanes", "w"), writable=True)
        _check_run_state(check, "run_state", run_state, 0)
        check.array("starts", starts, _I64, ("windows",))
        check.array("rows", rows, _F64, ("windows", "length", open_loop.ROW_WIDTH), writable=True)
        check.array("voltages", voltages, _F64, ("periods", 4))
        windows, length, periods = check.dims["windows"], check.dims["length"], check.dims["periods"]
        if windows and (starts.min() < 0 or starts.max() + length > periods):
            check.fail("starts", f"windows of {length} periods inside the {periods} rows of voltages", f"starts {starts.min()} .. {starts.max()}")
        check.array("faults", faults, _F64, (windows, loop.N_FAULT), writable=True)
        check.array("done", done, _I64, (windows,), writable=True)
        self.args = (pointers, sizes, na, run_params, run_state, starts)
        self.out = (voltages, rows, faults, done)
        self.windows, self.nq, self.nv, self.nact = windows, int(sizes[loop.Z_NQ]), int(sizes[loop.Z_NV]), max(int(na), 1)

    def __call__(self, *, qpos0, qvel0, act0) -> None:
        check = _Check("replay_windows")
        check.array("qpos0", qpos0, _F64, (self.windows, self.nq))
        check.array("qvel0", qvel0, _F64, (self.windows, self.nv))
        check.array("act0", act0, _F64, (self.windows, self.nact))
        open_loop.replay_windows(*self.args, qpos0, qvel0, act0, *self.out)

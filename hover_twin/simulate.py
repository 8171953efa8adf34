"""The closed loop of one run: physics at ``physics_hz``, sensor and controller at ``control_hz``.

Per control period k: read the true state, measure, run the controller, map to voltages, write
ctrl (held over the period: zero-order hold) and step the physics ``substeps`` times. One row per
period goes into a small list buffer that is moved into the result table every ``chunk_periods``
(one second by default); there faults are checked and observers (CSV writer, Rerun stream) get the
chunk. The reference and the noise are drawn chunk by chunk from one seeded generator, which gives
the same numbers as one draw for the whole run.

Memory: with ``keep_history`` (the default up to KEEP_HISTORY_MAX_PERIODS periods) the result holds
every row; without, only the last chunk, and the metrics are accumulated as the run goes, so a run
of any length needs the same memory.
"""

from __future__ import annotations

import contextlib
import gc
import itertools
import math
import signal
import struct
import threading
import time
from functools import lru_cache
from pathlib import Path
from typing import Callable

import mujoco
import numpy as np

from . import quat
from .actuator import VoltageMap
from .controller import Controller, QuaternionFilterController, make_controller
from .params import PlantParams, RateParams, RunConfig
from .plant import DEFAULT_MODEL, Plant, build_plant
from .reference import desired_quat
from .result import (
    COL_OMEGA,
    COL_QUAT,
    COL_QUAT_MEAS,
    COL_ROTOR_ANGLE,
    COL_ROTOR_SPEED,
    COL_SAT_MASK,
    N_STATE_COLS,
    ExitStatus,
    SimResult,
)
from .sensor import GimbalSensor, noise_multipliers
from .kernel import NonFiniteCommand, fused_period, modular_period
from .metrics import MetricsAccumulator

OMEGA_MAX_RAD_S = 50.0  # |omega_B| beyond this is no test bed any more: the run diverged
QUAT_NORM_TOLERANCE = 1e-9  # | |q|^2 - 1 | of MuJoCo's ball joint; it stays at ~1e-15
PHYSICS_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADCTRL,
)

KEEP_HISTORY_MAX_PERIODS = 300_000  # 10 min at 500 Hz, ~100 MB of rows; longer runs stream

ChunkObserver = Callable[[SimResult, int, int], None]
"""Called after each chunk with a result holding just rows k0..k1-1 (``first_period`` = k0)."""


@lru_cache(maxsize=16)
def cached_plant(plant: PlantParams, rates: RateParams, model_path: Path = DEFAULT_MODEL) -> Plant:
    """Compiled plants are immutable in use (each run gets its own MjData): share them."""
    return build_plant(plant, rates, model_path)


def initial_quat(config: RunConfig) -> tuple[float, float, float, float]:
    roll, pitch, yaw = (math.radians(a) for a in config.scenario.initial_euler_deg)
    return quat.from_euler(roll, pitch, yaw)


class RunInputs:
    """The reference and the noise multipliers of one run, chunk by chunk, from one seeded generator."""

    def __init__(self, config: RunConfig):
        self.config = config
        self.rng = np.random.default_rng(config.sensor.seed)

    def chunk(self, k0: int, k1: int) -> tuple[np.ndarray, np.ndarray]:
        """(k1-k0, 4) quat_des_wxyz and noise rows; call with consecutive ranges from 0."""
        t = np.arange(k0, k1) * self.config.rates.control_dt
        return desired_quat(self.config.scenario, t), noise_multipliers(self.rng, k1 - k0, self.config.sensor.noise)


def run_inputs(config: RunConfig) -> tuple[np.ndarray, np.ndarray]:
    """Reference (n, 4) and noise multipliers (n, 4) of a whole run: the rows a run sees."""
    return RunInputs(config).chunk(0, config.n_periods)


@contextlib.contextmanager
def interrupts_deferred():
    """Hold SIGINT and SIGTERM until the block is done, then deliver them to the previous handlers."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    previous = {sig: signal.signal(sig, lambda signum, frame: pending.append(signum)) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for sig in pending[:1]:
            handler = previous[sig]
            if callable(handler):
                handler(sig, None)
            elif handler == signal.SIG_DFL and sig == signal.SIGTERM:
                signal.raise_signal(sig)


def physics_warnings(data: mujoco.MjData) -> list[str]:
    return [f"{w.name} x{data.warning[w].number}" for w in PHYSICS_WARNINGS if data.warning[w].number]


def simulate(
    config: RunConfig,
    *,
    plant: Plant | None = None,
    controller: Controller | None = None,
    on_chunk: ChunkObserver | None = None,
    chunk_periods: int | None = None,
    fused: bool = True,
    keep_history: bool | None = None,
) -> SimResult:
    """Run one closed loop and return its result; a fault of the run ends it with a status, not an exception.

    ``fused=False`` runs the paper's controller through the modular sensor/controller/actuator
    objects instead of the fused kernel (same numbers, slower; for tests). ``on_chunk`` is an
    observer or a sequence of them. ``keep_history=None`` keeps every row for runs up to
    KEEP_HISTORY_MAX_PERIODS periods.
    """
    plant = plant if plant is not None else cached_plant(config.plant, config.rates)
    ctl = controller if controller is not None else make_controller(config.gains, config.estimates, config.rates.control_dt)
    return ClosedLoop(
        config, plant, ctl, on_chunk=on_chunk, chunk_periods=chunk_periods, fused=fused, keep_history=keep_history
    ).run()


class ClosedLoop:
    """One run's state: MjData, shim, controller, result table. Use once."""

    def __init__(
        self, config: RunConfig, plant: Plant, controller: Controller, *, on_chunk=None, chunk_periods=None, fused=True, keep_history=None
    ):
        self.config = config
        self.fused = fused
        self.plant = plant
        self.controller = controller
        if on_chunk is None:
            self.observers: tuple = ()
        elif callable(on_chunk):
            self.observers = (on_chunk,)
        else:
            self.observers = tuple(on_chunk)
        self.chunk = chunk_periods if chunk_periods else max(1, int(round(config.rates.control_hz)))
        self.names = tuple(controller.signal_names)
        self.n = config.n_periods
        self.keep = keep_history if keep_history is not None else self.n <= KEEP_HISTORY_MAX_PERIODS
        rows = self.n if self.keep else min(self.chunk, self.n)
        self.raw = np.empty((rows, N_STATE_COLS + len(self.names)))
        self.q_des = np.empty((rows, 4))
        self.inputs = RunInputs(config)
        self.metrics = None if self.keep else MetricsAccumulator(config)
        self.in_flight: _RowBuffers | None = None
        self.inputs_chunk: tuple = (np.empty((0, 4)), np.empty((0, 4)))
        self.sat_seen = False
        self.rows_flushed = 0  # rows of the run done and handed on
        self.table_start = 0  # run index of raw[0]
        self.events: list[tuple[float, str]] = []
        self.mujoco_messages: list[str] = []
        self.data = plant.new_data()
        self.data.qpos[plant.pivot_qpos : plant.pivot_qpos + 4] = initial_quat(config)
        mujoco.mj_forward(plant.model, self.data)

    def view(self, k0: int, k1: int, status: ExitStatus, message: str, wall_time_s: float = 0.0, summary=None) -> SimResult:
        """Rows k0..k1-1 of the run as a result (they must be in the table)."""
        i0, i1 = k0 - self.table_start, k1 - self.table_start
        return SimResult(
            config=self.config,
            raw=self.raw[i0:i1],
            controller_signals=self.names,
            quat_des_wxyz=self.q_des[i0:i1],
            status=status,
            message=message,
            wall_time_s=wall_time_s,
            events=self.events,
            first_period=k0,
            summary=summary,  # in a streamed run: the metrics over every row so far, not only these
        )

    def period_fn(self):
        """The fused kernel for the paper's controller, the modular composition for any other; both
        write MjData.ctrl through a packed struct over its buffer (half the cost of numpy's setitem)."""
        config, ctl = self.config, self.controller
        with_spin = bool(self.plant.spin_actuators)
        write = struct.Struct(f"{self.plant.model.nu}d").pack_into
        ctrl_buffer = memoryview(self.data.ctrl).cast("B")
        if type(ctl) is QuaternionFilterController and self.fused:
            return fused_period(config.sensor, ctl, config.actuator, with_spin, write, ctrl_buffer)
        ctl.reset()
        return modular_period(GimbalSensor(config.sensor), ctl, VoltageMap(config.actuator), with_spin, write, ctrl_buffer)

    def run(self) -> SimResult:
        start = time.perf_counter()
        # The loop allocates only acyclic floats, tuples and lists; the cyclic collector would
        # still scan the buffered rows over and over (about 18 % of the run time). Restored after.
        gc_was_enabled = gc.isenabled()
        gc.disable()
        # MuJoCo's own warning handler prints and appends to MUJOCO_LOG.TXT in the working folder;
        # during a run its messages become the run's events instead (the handler is restored after)
        previous_handler = mujoco.get_mju_user_warning()
        mujoco.set_mju_user_warning(self._mujoco_warning)
        try:
            rows, status, message = self._run()
        except KeyboardInterrupt:
            # keep the rows of the chunk in flight that were complete before the interrupt
            rows, status, message = self.rows_flushed, ExitStatus.INTERRUPTED, "interrupted"
            if self.in_flight:  # complete rows of the chunk that was running: keep and hand them on
                rows, status, message = self._flush(rows, self.in_flight, status, message)
            if status is ExitStatus.INTERRUPTED:
                message = f"interrupted at t = {rows * self.config.rates.control_dt:.3f} s"
        finally:
            mujoco.set_mju_user_warning(previous_handler)
            if gc_was_enabled:
                gc.enable()
        if message:
            self.events.append((rows * self.config.rates.control_dt, f"{status.value}: {message}"))
        summary = self.metrics.result() if self.metrics is not None else None
        return self.view(0 if self.keep else self.table_start, rows, status, message, time.perf_counter() - start, summary)

    def _warning_text(self) -> str:
        counts = ", ".join(physics_warnings(self.data)) or "no warning counted"
        return f"{self.mujoco_messages[0]} ({counts})" if self.mujoco_messages else counts

    def _mujoco_warning(self, text: str) -> None:
        self.mujoco_messages.append(text)
        self.events.append((self.data.time, f"MuJoCo: {text}"))

    def _flush(self, k0: int, buffers: "_RowBuffers", status: ExitStatus, message: str) -> tuple[int, ExitStatus, str]:
        """Move the complete rows of ``buffers`` (periods k0..) into the table, check them, hand them
        on; return the new end, status and message. Interrupts wait until all of that is done, so
        the result and every observer hold the same rows."""
        with interrupts_deferred():
            return self._flush_now(k0, buffers, status, message)

    def _flush_now(self, k0: int, buffers: "_RowBuffers", status: ExitStatus, message: str) -> tuple[int, ExitStatus, str]:
        config, dt = self.config, self.config.rates.control_dt
        if not self.keep:
            self.table_start = k0
        i0 = k0 - self.table_start
        m = buffers.write(self.raw[i0:], self.plant)
        k = k0 + m
        if m:
            q_des, _ = self.inputs_chunk
            self.q_des[i0 : i0 + m] = q_des[:m]
        self.in_flight = None
        # |omega_B| is checked here, on the chunk, rather than per period: the run then ends at the
        # first row beyond the limit exactly as if it had been stopped there
        omega = self.raw[i0 : i0 + m, COL_OMEGA]
        beyond = np.nonzero(np.einsum("ij,ij->i", omega, omega) > OMEGA_MAX_RAD_S**2)[0]
        if beyond.size:
            k = k0 + int(beyond[0])
            status = ExitStatus.DIVERGED
            speed = np.linalg.norm(omega[beyond[0]])
            message = f"|omega_B| = {speed:.1f} rad/s exceeds {OMEGA_MAX_RAD_S:g} rad/s at t = {k * dt:.3f} s"
            self.events[:] = [(t, text) for t, text in self.events if t <= k * dt]  # nothing after the stop
        norm_error = np.abs(np.einsum("ij,ij->i", self.raw[i0 : k - self.table_start, COL_QUAT], self.raw[i0 : k - self.table_start, COL_QUAT]) - 1.0)
        bad_norm = np.nonzero(norm_error > QUAT_NORM_TOLERANCE)[0]
        if bad_norm.size:  # MuJoCo normalises the ball joint every step: this is a broken state
            k = k0 + int(bad_norm[0])
            status = ExitStatus.PHYSICS_FAULT
            message = f"attitude quaternion off unit norm by {norm_error[bad_norm[0]]:.2e} at t = {k * dt:.3f} s"
        self.rows_flushed = k
        sat = self.raw[i0 : k - self.table_start, COL_SAT_MASK]
        if not self.sat_seen and sat.any():
            self.sat_seen = True
            first = k0 + int(np.argmax(sat != 0))
            self.events.append((first * dt, f"a motor reached V_max = {config.actuator.max_voltage:g} V"))
        if k > k0:
            chunk = self.view(k0, k, status, message)
            if self.metrics is not None:
                self.metrics.update(chunk)
                chunk.summary = self.metrics.result()
            for observer in self.observers:
                observer(chunk, k0, k)
        return k, status, message

    def _run(self) -> tuple[int, ExitStatus, str]:
        config, plant, data, n = self.config, self.plant, self.data, self.n
        model = plant.model
        # MjData's own buffers as bytes copies (joined into the table per chunk): a fraction of the
        # cost of numpy's per-element conversions
        qpos_bytes, qvel_bytes = memoryview(data.qpos).tobytes, memoryview(data.qvel).tobytes
        unpack_quat = struct.Struct("4d").unpack_from
        quat_offset = 8 * plant.pivot_qpos  # bytes: where quat_wxyz starts in qpos
        period = self.period_fn()  # writes ctrl itself
        mj_step = mujoco.mj_step
        substeps = config.rates.substeps
        status, message = ExitStatus.COMPLETED, ""
        mujoco_messages = self.mujoco_messages  # filled by the warning handler during mj_step
        # a run that keeps its rows draws its inputs in one go (the same numbers, fewer numpy calls)
        whole_run = self.inputs.chunk(0, n) if self.keep else None

        k0 = 0
        while k0 < n and status is ExitStatus.COMPLETED:
            k1 = min(k0 + self.chunk, n)
            if whole_run is not None:
                self.inputs_chunk = q_des_chunk, noise_chunk = whole_run[0][k0:k1], whole_run[1][k0:k1]
            else:
                self.inputs_chunk = q_des_chunk, noise_chunk = self.inputs.chunk(k0, k1)
            buffers = self.in_flight = _RowBuffers()  # complete rows not yet in the table: kept on an interrupt
            add_pos, add_vel, add_tail = buffers.pos.append, buffers.vel.append, buffers.tail.append
            for noise, q_des in zip(noise_chunk.tolist(), q_des_chunk.tolist()):
                qp = qpos_bytes()
                w, x, y, z = unpack_quat(qp, quat_offset)
                try:
                    tail = period(w, x, y, z, noise, q_des)
                except NonFiniteCommand as exc:
                    status, message = ExitStatus.CONTROLLER_FAULT, str(exc)
                    break
                add_pos(qp)
                add_vel(qvel_bytes())
                add_tail(tail)
                mj_step(model, data, substeps)
                if mujoco_messages:  # MuJoCo warned inside this step (and may have reset the state)
                    status, message = ExitStatus.PHYSICS_FAULT, f"MuJoCo warning: {self._warning_text()}"
                    break
            if status is ExitStatus.COMPLETED:
                expected_time = (k0 + len(buffers.tail)) * config.rates.control_dt
                if physics_warnings(data):
                    status, message = ExitStatus.PHYSICS_FAULT, f"MuJoCo warning: {self._warning_text()}"
                elif abs(data.time - expected_time) > 0.5 * config.rates.physics_dt:
                    status = ExitStatus.PHYSICS_FAULT
                    message = f"MuJoCo time {data.time:.4f} s, expected {expected_time:.4f} s (a reset?)"
            k0, status, message = self._flush(k0, buffers, status, message)
        return k0, status, message


class _RowBuffers:
    """One chunk's rows as the loop produced them: qpos and qvel as raw bytes, the tail as tuples."""

    def __init__(self):
        self.pos: list[bytes] = []
        self.vel: list[bytes] = []
        self.tail: list[tuple] = []

    def write(self, table: np.ndarray, plant: Plant) -> int:
        """Write the complete rows into ``table`` (from its row 0); return how many."""
        m = min(len(self.pos), len(self.vel), len(self.tail))  # an interrupt may fall between appends
        if m == 0:
            return 0
        nq, nv = plant.model.nq, plant.model.nv
        pos = np.frombuffer(b"".join(self.pos[:m]), dtype=np.float64).reshape(m, nq)
        vel = np.frombuffer(b"".join(self.vel[:m]), dtype=np.float64).reshape(m, nv)
        width = len(self.tail[0])
        tail = np.frombuffer(struct.pack(f"{m * width}d", *itertools.chain.from_iterable(self.tail[:m])), dtype=np.float64)
        rows = table[:m]
        rows[:, COL_QUAT] = pos[:, plant.pivot_qpos : plant.pivot_qpos + 4]
        rows[:, COL_ROTOR_ANGLE] = pos[:, list(plant.spin_qpos)] if plant.spin_qpos else 0.0
        rows[:, COL_OMEGA] = vel[:, plant.pivot_dof : plant.pivot_dof + 3]
        rows[:, COL_ROTOR_SPEED] = vel[:, list(plant.spin_dof)] if plant.spin_dof else 0.0
        rows[:, COL_QUAT_MEAS.start :] = tail.reshape(m, width)
        return m

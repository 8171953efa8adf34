"""One closed-loop run, the single-run driver beside the batch (:mod:`.batch`): physics at ``physics_hz``, sensor and controller at ``control_hz``.

The periods run in the compiled core (:mod:`hover_twin.core.loop`), a chunk of ``chunk_periods``
(one second by default) per call; between chunks the rows are checked and handed to observers
(CSV writer, Rerun stream). The reference and the noise are drawn chunk by chunk from one seeded
generator, which gives the same numbers as one draw for the whole run. A controller written in
plain Python (the :class:`~hover_twin.controllers.base.Controller` protocol) runs through the same
compiled sensor, actuator and checks, one period at a time.

Memory: with ``keep_history`` (the default up to KEEP_HISTORY_MAX_PERIODS periods) the result holds
every row; without, only the last chunk, and the metrics are accumulated as the run goes, so a run
of any length needs the same memory.
"""

from __future__ import annotations

import time
from typing import Callable

import mujoco
import numpy as np

from ..controllers import make_controller
from ..controllers.base import OUTPUT_VIRTUAL, CompiledController, Controller
from . import binding, entry, loop
from .inputs import RunInputs
from .mujoco_c import quiet_engine
from .status import RunLog, interrupted, new_fault
from ..metrics import MetricsAccumulator
from ..params import RunConfig
from ..plant import Plant, cached_plant
from ..result import COL_SAT_MASK, N_STATE_COLS, ExitStatus, SimResult
from ..files import WriteFailed
from ..signals import interrupts_deferred

__all__ = ["simulate", "ClosedLoop", "KEEP_HISTORY_MAX_PERIODS"]

KEEP_HISTORY_MAX_PERIODS = 300_000  # 10 min at 500 Hz, ~100 MB of rows; longer runs stream

ChunkObserver = Callable[[SimResult, int, int], None]
"""Called after each chunk with a result holding just rows k0..k1-1 (``first_period`` = k0)."""


def is_compiled(controller) -> bool:
    """A compiled controller whose step nobody replaced in Python."""
    return isinstance(controller, CompiledController) and type(controller).control is CompiledController.control


def simulate(
    config: RunConfig,
    *,
    plant: Plant | None = None,
    controller: Controller | CompiledController | None = None,
    on_chunk: ChunkObserver | None = None,
    chunk_periods: int | None = None,
    keep_history: bool | None = None,
) -> SimResult:
    """Run one closed loop and return its result; a fault of the run ends it with a status, not an exception.

    The run lasts ``config.n_periods`` control periods (``scenario.duration`` at ``rates.control_hz``);
    physics steps at ``rates.physics_hz`` in between. The same config gives the same rows, bit for
    bit, alone or in :func:`~hover_twin.core.batch.run_batch`.

    Args:
        config: The run: plant, actuator, sensor, rates, scenario, controller, disturbance, faults.
        plant: The compiled MuJoCo model to run on (default: the one the config's ``plant`` and
            ``rates`` build, shared by every run that has them).
        controller: A controller object to use instead of the config's ``[controller]``: a compiled
            one, or any object with the :class:`~hover_twin.controllers.base.Controller` protocol
            (``control(q_meas_wxyz, q_des_wxyz)`` returning the command), run once per period.
        on_chunk: An observer, or a sequence of them, called after each chunk as
            ``observer(chunk, k0, k1)``: ``chunk`` a :class:`~hover_twin.result.SimResult` of just
            rows ``k0..k1-1`` (its ``first_period`` is ``k0``). A
            :class:`~hover_twin.files.WriteFailed` it raises ends the run as ``OUTPUT_ERROR``.
        chunk_periods: Periods per chunk (default: one second of periods).
        keep_history: Keep every row in the result (``True``) or only the last chunk's, with the
            metrics accumulated over all of them in ``summary`` (``False``); ``None``: keep them
            for runs of up to ``KEEP_HISTORY_MAX_PERIODS`` (300,000) periods.

    Returns:
        The run's rows (``raw``: (n, ``N_STATE_COLS`` + number of controller signals), one per
        control period run; n is ``config.n_periods`` for a completed run with history kept, fewer
        for a run that stopped) and its :class:`~hover_twin.result.ExitStatus`: ``COMPLETED``, or
        the fault (``DIVERGED``, ``CONTROLLER_FAULT``, ``PHYSICS_FAULT``, ``OUTPUT_ERROR``) or
        ``INTERRUPTED`` (a KeyboardInterrupt) that ended it, with its ``message``.
    """
    plant = plant if plant is not None else cached_plant(config.plant, config.rates)
    ctl = controller if controller is not None else make_controller(config)
    return ClosedLoop(config, plant, ctl, on_chunk=on_chunk, chunk_periods=chunk_periods, keep_history=keep_history).run()


class ClosedLoop:
    """One run's state: MjData, sensor and controller state, result table. Use once."""

    def __init__(self, config: RunConfig, plant: Plant, controller, *, on_chunk=None, chunk_periods=None, keep_history=None):
        self.config = config
        self.plant = plant
        self.controller = controller
        if on_chunk is None:
            self.observers: tuple = ()
        elif callable(on_chunk):
            self.observers = (on_chunk,)
        else:
            self.observers = tuple(on_chunk)
        self.chunk = chunk_periods if chunk_periods else config.rates.periods_per_second
        self.names = tuple(controller.signal_names)
        self.n = config.n_periods
        self.keep = keep_history if keep_history is not None else self.n <= KEEP_HISTORY_MAX_PERIODS
        rows = self.n if self.keep else min(self.chunk, self.n)
        self.raw = np.zeros((rows, N_STATE_COLS + len(self.names)))
        self.q_des = np.empty((rows, 4))
        self.inputs = RunInputs(config)
        self.metrics = None if self.keep else MetricsAccumulator(config)
        self.work = np.zeros(loop.scratch_size(self.raw.shape[1]))
        self.table_start = 0  # run index of raw[0]
        self.log = RunLog(config, self._output())
        self.events = self.log.events
        self.fault = new_fault()
        self.data = plant.new_data()
        binding.set_initial_state(plant, self.data, config)
        mujoco.mj_forward(plant.model, self.data)
        self.pointers, self.sizes = binding.pointers(plant, self.data), binding.sizes(self.data)
        self.run_params = binding.run_params(config)
        self.run_state = binding.initial_run_state(config, self.inputs.gust0)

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

    def run(self) -> SimResult:
        start = time.perf_counter()
        status, message = ExitStatus.COMPLETED, ""
        self.rows = 0  # complete rows of the run, set before observers see them
        if is_compiled(self.controller):
            periods = self._compiled_periods
            self.ctl_state = self.controller.initial_state()
            ctl = self.controller
            self.compiled = entry.RunPeriods(
                kind=ctl.kind, output=ctl.output, ctl_params=ctl.params, ctl_state=self.ctl_state, pointers=self.pointers,
                sizes=self.sizes, run_params=self.run_params, run_state=self.run_state, fault=self.fault, work=self.work,
            )  # fmt: skip
        else:
            periods = self._python_periods
            self.controller.reset()
        dt = self.config.rates.control_dt
        try:
            while self.rows < self.n and status is ExitStatus.COMPLETED:
                # a chunk is computed and handed on whole: an interrupt waits for its end
                with interrupts_deferred():
                    status, message = self._chunk(self.rows, periods)
        except KeyboardInterrupt:
            status, message = interrupted(self.rows, dt)
        except WriteFailed as exc:  # an observer could not write: the run stops, the other outputs get the news
            status, message = ExitStatus.OUTPUT_ERROR, str(exc)
        rows = self.rows
        self.log.close(status, message, rows)
        summary = self.metrics.result() if self.metrics is not None else None
        return self.view(0 if self.keep else self.table_start, rows, status, message, time.perf_counter() - start, summary)

    def _chunk(self, k0: int, periods) -> tuple[ExitStatus, str]:
        k1 = min(k0 + self.chunk, self.n)
        if not self.keep:
            self.table_start = k0
        i0 = k0 - self.table_start
        q_des, noise = self.inputs.chunk(k0, k1)
        gust, dropout = self.inputs.plant_chunk(k0, k1)
        self.q_des[i0 : i0 + (k1 - k0)] = q_des
        table = self.raw[i0 : i0 + (k1 - k0)]
        with quiet_engine():
            m = periods(k0, self.q_des[i0 : i0 + (k1 - k0)], noise, gust, dropout, table)
        k = k0 + m
        status, message = self.log.chunk(self.fault, k0, k, table[:m, COL_SAT_MASK], self.data)
        self.rows = k
        if m:
            chunk = self.view(k0, k, status, message)
            if self.metrics is not None:
                self.metrics.update(chunk)
                chunk.summary = self.metrics.result()
            for observer in self.observers:
                observer(chunk, k0, k)
        return status, message

    def _output(self) -> int:
        return getattr(self.controller, "output", OUTPUT_VIRTUAL)

    def _compiled_periods(self, k0, q_des, noise, gust, dropout, table) -> int:
        return self.compiled(k0=k0, q_des=q_des, noise=noise, gust_normals=gust, dropout=dropout, rows=table)

    def _python_periods(self, k0, q_des, noise, gust, dropout, table) -> int:
        """The per-period functions of the compiled loop, around a Python controller's step."""
        ctl, data, fault = self.controller, self.data, self.fault
        qpos, qvel, ctrl, warnings = data.qpos, data.qvel, data.ctrl, data.warning.number
        rp, rs = self.run_params, self.run_state
        bias, vmax, substeps = rp[loop.R_BIAS], rp[loop.R_VMAX], int(rp[loop.R_SUBSTEPS])
        gimbal = rp[loop.R_GIMBAL] != 0.0
        output = self._output()
        width = 3 if output == OUTPUT_VIRTUAL else 4
        cmd, voltage_V, u, scratch, torque = np.zeros(4), np.empty(4), np.empty(3), np.empty(4), np.zeros(3)
        ptr_model, ptr_data = self.pointers[loop.P_MODEL], self.pointers[loop.P_DATA]
        for k in range(q_des.shape[0]):
            k_run = k0 + k
            if not loop.check_state(qpos, qvel, gimbal, rp[loop.R_OMEGA_MAX_SQ], rp[loop.R_NORM_TOL], fault):
                return k
            bits, slot = loop.sense(k_run, qpos, noise[k], dropout[k : k + 1], rp, rs)
            q_meas = rs[loop.S_RING + 4 * slot : loop.S_RING + 4 * slot + 4]
            out = ctl.control(tuple(q_meas.tolist()), tuple(q_des[k].tolist()))
            cmd[:width] = out[:width]
            mask = loop.command(output, cmd, bias, vmax, voltage_V, u, scratch, fault)
            if mask < 0:
                return k
            loop.first_torque(k_run, rp, rs, torque)
            bits |= loop.apply(ctrl, voltage_V, k_run, rp, rs)
            loop.record(table[k], qpos, qvel, gimbal, q_meas, voltage_V, mask, u, np.asarray(out[width:], dtype=np.float64), torque, bits)
            gusts = gust[k * substeps : (k + 1) * substeps] if gust.shape[0] else gust
            loop.physics(ptr_model, ptr_data, qvel, data.qfrc_applied, k_run, rp, rs, gusts, torque)
            if loop.warned(warnings):
                fault[0] = loop.PHYSICS_WARNING
                return k + 1
        return q_des.shape[0]

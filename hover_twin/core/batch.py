"""Many closed-loop runs advanced together, each on its own MjData, in threads of compiled code.

Every run gives the same rows as :func:`hover_twin.core.simulation.simulate` alone, bit for bit: both
call :func:`hover_twin.core.loop.run_periods` on the run's own MjData with the run's own inputs
(:class:`hover_twin.core.inputs.RunInputs`), so neither the batch size nor the thread count enters
the arithmetic. Runs whose plants differ in structure (rotors or not, motor lag or not, rotor
reaction, tilt limit), in rates, duration, encoder resolution or controller go to separate batches
(:func:`group_key`); inside a batch every run has its own compiled model, controller parameters
and limits. A run that faults stops there with the status and message the single run would give
(:mod:`hover_twin.core.status`); the others go on.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Callable, Sequence

import mujoco
from .. import _jit  # noqa: F401  (numba's cache folder, before any cached function)
import numba
import numpy as np

from ..controllers import make_controller
from ..params import RunConfig
from ..plant import Plant, cached_plant
from ..result import COL_SAT_MASK, N_STATE_COLS, ExitStatus, SimResult
from . import binding, entry, loop
from .inputs import RunInputs
from .mujoco_c import quiet_engine
from .status import RunLog, interrupted

DEFAULT_MAX_BATCH = 256  # runs per batch; memory: n_periods x (N_STATE_COLS + signals + 8) x 8 bytes per run

ProgressFn = Callable[[int], None]  # called with the number of periods just advanced (per run)


def group_key(config: RunConfig) -> tuple:
    """Runs with equal keys can share one batch (same MjData layout, same loop shape)."""
    p = config.plant
    return (
        p.has_rotors,
        p.motor_time_constant > 0,
        p.rotor_reaction,
        p.tilt_limited,
        p.joint,
        config.rates,
        config.n_periods,
        config.sensor.counts_per_rev,
        config.controller.name,
        config.disturbance.has_gust,  # the same input arrays for every run of a batch
        config.faults.encoder_dropout_probability > 0,
    )


@dataclass
class _RunState:
    rows: int = 0
    status: ExitStatus = ExitStatus.COMPLETED
    message: str = ""


class BatchRun:
    """A group of runs with equal :func:`group_key`, advanced together. Use once."""

    def __init__(self, configs: Sequence[RunConfig], plants: Sequence[Plant] | None = None, *, nthread: int = 0):
        if not configs:
            raise ValueError("no runs")
        if len({group_key(c) for c in configs}) != 1:
            raise ValueError("runs of different structure in one batch; group them with group_key")
        self.configs = list(configs)
        self.plants = list(plants) if plants is not None else [cached_plant(c.plant, c.rates) for c in configs]
        self.nsim = len(configs)
        c0 = self.configs[0]
        self.n = c0.n_periods
        self.rates = c0.rates
        self.nthread = nthread
        ctls = [make_controller(c) for c in configs]
        self.kind, self.output = ctls[0].kind, ctls[0].output
        self.names = tuple(ctls[0].signal_names)
        self.ncols = N_STATE_COLS + len(self.names)
        self.params = np.ascontiguousarray(np.stack([c.params for c in ctls]))
        self.states = np.ascontiguousarray(np.stack([c.initial_state() for c in ctls]))
        # inputs depend on the reference, the rates, the sensor, the disturbance and the faults only
        # (not on the initial attitude): runs that share them (a grid with one seed) share one draw
        inputs: dict[tuple, tuple] = {}
        keys = [(replace(c.scenario, initial_euler_deg=(0.0, 0.0, 0.0)), c.rates, c.sensor, c.disturbance, c.faults) for c in configs]
        for c, key in zip(configs, keys):
            if key not in inputs:
                source = RunInputs(c)
                inputs[key] = (*source.chunk(0, self.n), *source.plant_chunk(0, self.n), source.gust0)
        q_des, noise, gust, dropout, gust0 = zip(*(inputs[key] for key in keys))
        self.q_des_runs = list(q_des)
        self.q_des = np.ascontiguousarray(np.stack(q_des))  # (nsim, n, 4)
        self.noise = np.ascontiguousarray(np.stack(noise))
        self.gust_normals = np.ascontiguousarray(np.stack(gust))  # (nsim, n substeps or 0, 3)
        self.dropout = np.ascontiguousarray(np.stack(dropout))  # (nsim, n or 0)
        self.data = [p.new_data() for p in self.plants]
        for d, p, c in zip(self.data, self.plants, configs):
            binding.set_initial_state(p, d, c)
            mujoco.mj_forward(p.model, d)
        self.pointers = np.stack([binding.pointers(p, d) for p, d in zip(self.plants, self.data)])
        self.sizes = binding.sizes(self.data[0])
        self.run_params = np.stack([binding.run_params(c) for c in configs])
        width = max(loop.run_state_size(c.faults.sensor_delay_periods) for c in configs)
        self.run_states = np.stack([binding.initial_run_state(c, g, width) for c, g in zip(configs, gust0)])
        self.faults = np.zeros((self.nsim, loop.N_FAULT))
        self.work = np.zeros((self.nsim, loop.scratch_size(self.ncols)))
        self.status = [_RunState() for _ in configs]
        self.logs = [RunLog(c, self.output) for c in configs]
        self.raw = np.zeros((self.nsim, self.n, self.ncols))  # (run, period, column): each run's table contiguous
        self.periods = entry.BatchPeriods(
            kind=self.kind, output=self.output, ctl_params=self.params, ctl_states=self.states, pointers=self.pointers,
            sizes=self.sizes, run_params=self.run_params, run_states=self.run_states, q_des=self.q_des, noise=self.noise,
            gust_normals=self.gust_normals, dropout=self.dropout, rows=self.raw, faults=self.faults, work=self.work,
        )  # fmt: skip

    def run(self, progress: ProgressFn | None = None, *, copy: bool = True, stop=None) -> list[SimResult]:
        """One SimResult per run, in order. ``copy=False`` gives raw tables that are views into the
        batch's buffer (no copy; the buffer lives as long as any of them). ``stop`` (a
        threading.Event) ends the runs after the current chunk, as interrupted."""
        start = time.perf_counter()
        previous_threads = numba.get_num_threads()
        if self.nthread:
            numba.set_num_threads(min(self.nthread, numba.config.NUMBA_NUM_THREADS))
        try:
            with quiet_engine():
                self._run(progress, stop)
        finally:
            numba.set_num_threads(previous_threads)
        wall = (time.perf_counter() - start) / self.nsim
        return [self.result(i, wall, copy=copy) for i in range(self.nsim)]

    def _run(self, progress: ProgressFn | None, stop=None) -> None:
        dt = self.rates.control_dt
        chunk = self.rates.periods_per_second
        active = np.ones(self.nsim, dtype=np.bool_)
        done = np.zeros(self.nsim, dtype=np.int64)
        k0 = 0
        while k0 < self.n and active.any():
            if stop is not None and stop.is_set():
                for i in np.nonzero(active)[0].tolist():
                    st = self.status[i]
                    st.status, st.message = interrupted(st.rows, dt)
                return
            k1 = min(k0 + chunk, self.n)
            self.periods(active=active, k0=k0, k1=k1, done=done)
            for i in np.nonzero(active)[0].tolist():
                st = self.status[i]
                k = int(done[i])
                status, message = self.logs[i].chunk(self.faults[i], k0, k, self.raw[i, k0:k, COL_SAT_MASK], self.data[i])
                st.rows, st.status, st.message = k, status, message
                if status is not ExitStatus.COMPLETED:
                    active[i] = False
            if progress is not None:
                progress(k1 - k0)
            k0 = k1

    def result(self, i: int, wall_time_s: float = 0.0, *, copy: bool = True) -> SimResult:
        st = self.status[i]
        events = self.logs[i].close(st.status, st.message, st.rows)
        q_des = self.q_des_runs[i]
        return SimResult(
            config=self.configs[i],
            raw=self.raw[i, : st.rows].copy() if copy else self.raw[i, : st.rows],
            controller_signals=self.names,
            quat_des_wxyz=q_des if st.rows == len(q_des) else q_des[: st.rows],
            status=st.status,
            message=st.message,
            wall_time_s=wall_time_s,
            events=events,
        )


def run_batch(
    configs: Sequence[RunConfig],
    *,
    nthread: int = 0,
    max_batch: int = DEFAULT_MAX_BATCH,
    plants: Sequence[Plant] | None = None,
    progress: ProgressFn | None = None,
) -> list[SimResult]:
    """Many closed-loop runs, each bit for bit what :func:`~hover_twin.core.simulation.simulate` gives it alone.

    Runs of one structure (:func:`group_key`: plant structure, rates, duration, encoder, controller)
    advance together, in batches of at most ``max_batch``, in threads of the compiled core; a run
    that faults stops there with its status while the others go on.

    Args:
        configs: The runs (a sequence of nsim :class:`~hover_twin.params.RunConfig`).
        nthread: Threads of the compiled core (0: one per core).
        max_batch: Runs advanced together at most; memory per run is about
            n_periods x (``N_STATE_COLS`` + signals + 8) x 8 bytes.
        plants: One compiled model per config (default: each config's own, shared where equal).
        progress: Called as ``progress(periods)`` after each chunk with the number of periods just
            advanced (per run).

    Returns:
        The runs' results (:class:`~hover_twin.result.SimResult`), one per config in the order of
        ``configs``; each holds every row its run made ((n, columns), n up to its ``n_periods``).
    """
    configs = list(configs)
    plants = list(plants) if plants is not None else None
    groups: dict[tuple, list[int]] = {}
    for i, c in enumerate(configs):
        groups.setdefault(group_key(c), []).append(i)
    out: list[SimResult | None] = [None] * len(configs)
    for idx in groups.values():
        for j in range(0, len(idx), max_batch):
            part = idx[j : j + max_batch]
            sub_plants = [plants[i] for i in part] if plants is not None else None
            results = BatchRun([configs[i] for i in part], sub_plants, nthread=nthread).run(progress)
            for i, r in zip(part, results):
                out[i] = r
    return out  # type: ignore[return-value]

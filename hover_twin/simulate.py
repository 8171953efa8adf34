"""The closed loop of one run: physics at ``physics_hz``, sensor and controller at ``control_hz``.

Per control period k: read the true state, measure, run the controller, map to voltages, write
ctrl (held over the period: zero-order hold) and step the physics ``substeps`` times. One row per
period goes into a small list buffer that is moved into the preallocated result table every
``chunk_periods`` (one second by default), where faults are also checked and an observer (live
Rerun streaming) may look at the rows so far.
"""

from __future__ import annotations

import gc
import math
import struct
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
from .result import COL_OMEGA, COL_SAT_MASK, N_STATE_COLS, ExitStatus, SimResult
from .sensor import GimbalSensor, noise_multipliers
from .kernel import NonFiniteCommand, fused_period, modular_period

OMEGA_MAX_RAD_S = 50.0  # |omega_B| beyond this is no test bed any more: the run diverged
PHYSICS_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADCTRL,
)

ChunkObserver = Callable[[SimResult, int, int], None]


@lru_cache(maxsize=16)
def cached_plant(plant: PlantParams, rates: RateParams, model_path: Path = DEFAULT_MODEL) -> Plant:
    """Compiled plants are immutable in use (each run gets its own MjData): share them."""
    return build_plant(plant, rates, model_path)


def initial_quat(config: RunConfig) -> tuple[float, float, float, float]:
    roll, pitch, yaw = (math.radians(a) for a in config.scenario.initial_euler_deg)
    return quat.from_euler(roll, pitch, yaw)


def run_inputs(config: RunConfig) -> tuple[np.ndarray, np.ndarray]:
    """Reference (n, 4) and noise multipliers (n, 4) of a run; drawn up front from one seeded RNG."""
    n = config.n_periods
    t = np.arange(n) * config.rates.control_dt
    rng = np.random.default_rng(config.sensor.seed)
    return desired_quat(config.scenario, t), noise_multipliers(rng, n, config.sensor.noise)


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
) -> SimResult:
    """Run one closed loop and return its result; a fault of the run ends it with a status, not an exception.

    ``fused=False`` runs the paper's controller through the modular sensor/controller/actuator
    objects instead of the fused kernel (same numbers, slower; for tests).
    """
    plant = plant if plant is not None else cached_plant(config.plant, config.rates)
    ctl = controller if controller is not None else make_controller(config.gains, config.estimates, config.rates.control_dt)
    return ClosedLoop(config, plant, ctl, on_chunk=on_chunk, chunk_periods=chunk_periods, fused=fused).run()


class ClosedLoop:
    """One run's state: MjData, shim, controller, result table. Use once."""

    def __init__(self, config: RunConfig, plant: Plant, controller: Controller, *, on_chunk=None, chunk_periods=None, fused=True):
        self.config = config
        self.fused = fused
        self.plant = plant
        self.controller = controller
        self.on_chunk = on_chunk
        self.chunk = chunk_periods if chunk_periods else max(1, int(round(config.rates.control_hz)))
        self.names = tuple(controller.signal_names)
        self.n = config.n_periods
        self.raw = np.empty((self.n, N_STATE_COLS + len(self.names)))
        self.q_des, self.noise = run_inputs(config)
        self.in_flight: list = []
        self.rows_flushed = 0
        self.events: list[tuple[float, str]] = []
        self.data = plant.new_data()
        self.data.qpos[plant.pivot_qpos : plant.pivot_qpos + 4] = initial_quat(config)
        mujoco.mj_forward(plant.model, self.data)

    def result(self, rows: int, status: ExitStatus, message: str, wall_time_s: float = 0.0) -> SimResult:
        return SimResult(
            config=self.config,
            raw=self.raw[:rows],
            controller_signals=self.names,
            quat_des_wxyz=self.q_des[:rows],
            status=status,
            message=message,
            wall_time_s=wall_time_s,
            events=self.events,
        )

    def period_fn(self):
        """The fused kernel for the paper's controller, the modular composition for any other."""
        config, ctl = self.config, self.controller
        with_spin = bool(self.plant.spin_actuators)
        if type(ctl) is QuaternionFilterController and self.fused:
            return fused_period(config.sensor, ctl, config.actuator, with_spin)
        ctl.reset()
        return modular_period(GimbalSensor(config.sensor), ctl, VoltageMap(config.actuator), with_spin)

    def run(self) -> SimResult:
        start = time.perf_counter()
        # The loop allocates only acyclic floats, tuples and lists; the cyclic collector would
        # still scan the buffered rows over and over (about 18 % of the run time). Restored after.
        gc_was_enabled = gc.isenabled()
        gc.disable()
        try:
            rows, status, message = self._run()
        except KeyboardInterrupt:
            # keep the rows of the chunk in flight that were complete before the interrupt
            base, partial = self.rows_flushed, self.in_flight
            if partial:
                self.raw[base : base + len(partial)] = partial
            rows = base + len(partial)
            status, message = ExitStatus.INTERRUPTED, f"interrupted at t = {rows * self.config.rates.control_dt:.3f} s"
        finally:
            if gc_was_enabled:
                gc.enable()
        if message:
            self.events.append((rows * self.config.rates.control_dt, f"{status.value}: {message}"))
        return self.result(rows, status, message, time.perf_counter() - start)

    def _run(self) -> tuple[int, ExitStatus, str]:
        config, plant, data, raw, n = self.config, self.plant, self.data, self.raw, self.n
        model = plant.model
        # memoryviews on MjData's own buffers: a list out and a packed write in cost half of numpy's
        qpos_list, qvel_list = memoryview(data.qpos).tolist, memoryview(data.qvel).tolist
        ctrl_bytes = memoryview(data.ctrl).cast("B")
        pack_ctrl = struct.Struct(f"{model.nu}d").pack_into
        has_rotors = bool(plant.spin_actuators)
        pad = (0.0, 0.0, 0.0, 0.0)
        period = self.period_fn()
        q_des_rows, noise_rows = self.q_des.tolist(), self.noise.tolist()
        mj_step = mujoco.mj_step
        substeps = config.rates.substeps
        dt = config.rates.control_dt
        omega_max_sq = OMEGA_MAX_RAD_S**2
        status, message = ExitStatus.COMPLETED, ""
        sat_seen = False

        k0 = 0
        while k0 < n and status is ExitStatus.COMPLETED:
            k1 = min(k0 + self.chunk, n)
            rows: list = []
            self.in_flight = rows  # complete rows not yet in ``raw``: kept on an interrupt
            append = rows.append
            t_prev = data.time
            for noise, q_des in zip(noise_rows[k0:k1], q_des_rows[k0:k1]):
                qp = qpos_list()
                qv = qvel_list()
                try:
                    ctrl, tail = period(qp[0], qp[1], qp[2], qp[3], noise, q_des)
                except NonFiniteCommand as exc:
                    status, message = ExitStatus.CONTROLLER_FAULT, str(exc)
                    break
                pack_ctrl(ctrl_bytes, 0, *ctrl)
                if has_rotors:
                    row = qp + qv
                else:
                    row = qp
                    row += pad
                    row += qv
                    row += pad
                row += tail
                append(row)
                mj_step(model, data, substeps)
                t_now = data.time
                if t_now <= t_prev:
                    status = ExitStatus.PHYSICS_FAULT
                    message = f"MuJoCo reset the state (time went from {t_prev:.4f} s to {t_now:.4f} s): {', '.join(physics_warnings(data)) or 'no warning'}"
                    break
                t_prev = t_now
            k = k0 + len(rows)
            if rows:
                raw[k0:k] = rows
            self.in_flight = []
            # |omega_B| is checked here, on the chunk, rather than per period: the run then ends at
            # the first row beyond the limit exactly as if it had been stopped there
            omega = raw[k0:k, COL_OMEGA]
            beyond = np.nonzero(np.einsum("ij,ij->i", omega, omega) > omega_max_sq)[0]
            if beyond.size:
                k = k0 + int(beyond[0])
                status = ExitStatus.DIVERGED
                message = f"|omega_B| = {np.linalg.norm(raw[k, COL_OMEGA]):.1f} rad/s exceeds {OMEGA_MAX_RAD_S:g} rad/s at t = {k * dt:.3f} s"
            self.rows_flushed = k
            if status is ExitStatus.COMPLETED:
                warns = physics_warnings(data)
                if warns:
                    status, message = ExitStatus.PHYSICS_FAULT, f"MuJoCo warnings: {', '.join(warns)}"
            if not sat_seen and k > k0 and raw[k0:k, COL_SAT_MASK].any():
                sat_seen = True
                first = k0 + int(np.argmax(raw[k0:k, COL_SAT_MASK] != 0))
                self.events.append((first * dt, f"a motor reached V_max = {config.actuator.max_voltage:g} V"))
            if self.on_chunk is not None and k > k0:
                self.on_chunk(self.result(k, status, message), k0, k)
            k0 = k
        return k0, status, message

"""The environments' lanes: the arrays of N runs stepped one control period at a time with an
external command (:mod:`hover_twin.stepping.period`), their resets, and how an episode becomes a run. The
Gymnasium environments and the real-time server (:mod:`hover_twin.realtime`) step the twin
through these (importable without gymnasium).

Lane i is one run: its own MjData, its own run state, fault record, period counter and input
buffers, filled from its run's :class:`~hover_twin.core.inputs.RunInputs` (the seeded streams of a
run) C periods at a time, in order; so a lane sees the reference, noise, gusts and dropouts of
``hover-twin run --seed`` with its seed, period for period.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from ..controllers.external import ExternalCommand
from ..core import binding, loop
from ..core.inputs import RunInputs
from ..core.sensor import noise_multipliers
from ..core.status import outcome, time_fault
from ..params import AXES, RunConfig, ScenarioParams
from ..plant import Plant
from ..quat import from_euler_array
from ..reference import desired_euler, desired_quat
from ..result import N_STATE_COLS, ExitStatus
from . import period

REFERENCE_TABLE_MAX_PERIODS = 250_000  # 16 MB of q_des and its rate; longer episodes compute them chunk by chunk
SEED_BOUND = 2**32  # episode seeds drawn by an environment's generator are below this


def desired_quat_rate(scenario: ScenarioParams, time_s: np.ndarray) -> np.ndarray:
    """(N, 4) d q_des / dt (1/s) of :func:`hover_twin.reference.desired_quat` at ``time_s``.

    q_des is multilinear in cos and sin of each half angle, so dq/d(angle) = q(angle + pi) / 2;
    only the tracked axis moves (eq. 46: amplitude sin(frequency t))."""
    t = np.asarray(time_s, dtype=float)
    if scenario.track_axis not in AXES or scenario.amplitude_deg == 0.0 or scenario.frequency == 0.0:
        return np.zeros((t.size, 4))
    axis = AXES.index(scenario.track_axis)
    rate = math.radians(scenario.amplitude_deg) * scenario.frequency * np.cos(scenario.frequency * t)
    shifted = desired_euler(scenario, t)
    shifted[:, axis] += math.pi
    return 0.5 * rate[:, None] * from_euler_array(shifted)


def reference_table(config: RunConfig, periods: int) -> tuple[np.ndarray, np.ndarray]:
    """q_des and d q_des / dt of periods 0 .. periods-1 (as RunInputs.chunk computes q_des)."""
    t = np.arange(0, periods) * config.rates.control_dt
    return desired_quat(config.scenario, t), desired_quat_rate(config.scenario, t)


class Lanes:
    """``num`` runs of one configuration, in the layouts of :mod:`hover_twin.stepping.period`. ``weights``:
    the reward's (an object with ``error_weight``, ``effort_weight``, ``termination_cost``, as
    :class:`~hover_twin.env.EnvParams`; None: no reward)."""

    def __init__(self, config: RunConfig, num: int, output: int, plant: Plant, weights=None, *, keep_rows: bool = False):
        if num < 1:
            raise ValueError(f"num_envs: expected a whole number >= 1, got {num!r}")
        self.config = config
        self.num = num
        self.plant = plant
        self.controller = ExternalCommand(output)
        self.output = output
        self.n = config.n_periods
        self.chunk = config.rates.periods_per_second  # C periods per draw of inputs (one second)
        self.substeps = config.rates.substeps
        self.data = [plant.new_data() for _ in range(num)]
        self.pointers = np.ascontiguousarray(np.stack([period.env_pointers(plant, d) for d in self.data]))
        self.signal_names = tuple(self.controller.signal_names)
        run_params = binding.run_params(config)
        shapes = period.region_shapes(
            num, self.chunk, self.substeps, config.disturbance.has_gust, config.faults.encoder_dropout_probability > 0,
            loop.run_state_size(config.faults.sensor_delay_periods), N_STATE_COLS + len(self.signal_names),
            self.chunk if keep_rows else 1, run_params.size, self.controller.params.size,
        )  # fmt: skip
        self.workspace = ws = period.Workspace(self.controller.kind, output, shapes, binding.sizes(self.data[0]))
        v = ws.views
        v["ctl_params"][:] = self.controller.params
        v["run_params"][:] = run_params
        if weights is not None:
            v["weights"][:] = (weights.error_weight, weights.effort_weight, weights.termination_cost)
        for name in ("run_states", "faults", "cmds", "out", "rows", "q_des", "q_rate", "noise", "gusts", "dropout"):
            setattr(self, name, v[name])  # numpy views of the workspace's regions
        self.counters = ws.counters
        self.inputs: list[RunInputs | None] = [None] * num
        self.configs: list[RunConfig | None] = [None] * num
        # the reference depends on the period only (every episode has this scenario): one table for
        # all lanes and episodes, the same numbers as RunInputs.chunk's, element for element
        periods = self.n + self.chunk + 1
        self.reference = reference_table(config, periods) if periods <= REFERENCE_TABLE_MAX_PERIODS else None
        self.args = (ws.fw, ws.iw, self.pointers)  # of period.one_env_period / env_periods after the lane index, before the action

    def reset(self, i: int, config: RunConfig) -> None:
        """Lane i at the start of the run ``config`` (this lane's configuration with an episode's seed)."""
        p, data = self.plant, self.data[i]
        mujoco.mj_resetData(p.model, data)  # as a new MjData: time, state, warm start, warnings, applied forces
        binding.set_initial_state(p, data, config)
        mujoco.mj_forward(p.model, data)
        inputs = RunInputs(config)
        self.inputs[i] = inputs
        self.configs[i] = config
        self.run_states[i] = binding.initial_run_state(config, inputs.gust0, self.run_states.shape[1])
        self.faults[i] = 0.0
        self.cmds[i] = 0.0
        self.out[i] = 0.0
        self.counters[i] = 0
        self.counters[i, period.N] = self.n
        self._draw(i, 0, 0, self.chunk + 1)
        period.observe_one(i, *self.args)

    def _draw(self, i: int, row: int, k0: int, k1: int) -> None:
        """Periods k0..k1-1 of lane i's inputs into its buffers from ``row`` on (consecutive draws from its streams)."""
        inputs, m, s = self.inputs[i], k1 - k0, self.substeps
        if self.reference is not None:
            q_des, q_rate = self.reference[0][k0:k1], self.reference[1][k0:k1]
            noise = noise_multipliers(inputs.rng, m, self.config.sensor.noise)  # what RunInputs.chunk draws
        else:
            q_des, noise = inputs.chunk(k0, k1)
            q_rate = desired_quat_rate(self.config.scenario, np.arange(k0, k1) * self.config.rates.control_dt)
        gust, dropout = inputs.plant_chunk(k0, k1)
        self.q_des[i, row : row + m] = q_des
        self.noise[i, row : row + m] = noise
        self.q_rate[i, row : row + m] = q_rate
        if self.gusts.shape[1]:
            self.gusts[i, row * s : (row + m) * s] = gust
        if self.dropout.shape[1]:
            self.dropout[i, row : row + m] = dropout

    def refill(self, i: int) -> None:
        """After a step returned REFILL: the last period buffered becomes row 0, the next C are drawn."""
        c, s = self.chunk, self.substeps
        base = int(self.counters[i, period.BASE]) + c
        for buf in (self.q_des, self.q_rate, self.noise):
            buf[i, 0] = buf[i, c]
        if self.gusts.shape[1]:
            self.gusts[i, :s] = self.gusts[i, c * s :]
        if self.dropout.shape[1]:
            self.dropout[i, 0] = self.dropout[i, c]
        self._draw(i, 1, base + 1, base + c + 1)
        self.counters[i, period.BASE] = base

    def period(self, i: int) -> int:
        """Lane i's next period (= the rows its episode has completed)."""
        return int(self.counters[i, period.K])

    def status(self, i: int) -> tuple[ExitStatus, str]:
        """The run's status and message after lane i's last step (its fault record, then MuJoCo's clock)."""
        rows = self.period(i)
        rates = self.config.rates
        return outcome(self.faults[i], rows, rates.control_dt, rates.physics_dt, self.output, self.data[i])

    def clock_fault(self, i: int) -> tuple[ExitStatus, str] | None:
        """:func:`~hover_twin.core.status.time_fault` of lane i (checked where the run checks it: every C periods)."""
        rates = self.config.rates
        return time_fault(self.data[i], self.period(i), rates.control_dt, rates.physics_dt)


def episode_config(config: RunConfig, seed: int, options: dict | None) -> RunConfig:
    """The run of one episode: ``config`` with ``sensor.seed = seed``; ``options`` may set the
    initial attitude (``{"initial_euler_deg": (roll, pitch, yaw)}``, deg)."""
    options = dict(options or {})
    unknown = sorted(set(options) - {"initial_euler_deg"})
    if unknown:
        raise ValueError(f"reset options: unknown key {unknown[0]!r}; expected initial_euler_deg")
    parts: dict = {"sensor": dataclasses.replace(config.sensor, seed=int(seed))}
    if options.get("initial_euler_deg") is not None:
        parts["scenario"] = dataclasses.replace(config.scenario, initial_euler_deg=tuple(options["initial_euler_deg"]))
    return dataclasses.replace(config, **parts)

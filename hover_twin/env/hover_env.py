"""``HoverEnv``: the twin as a Gymnasium environment, one control period per step."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..controllers.base import OUTPUT_VIRTUAL, OUTPUT_VOLTAGE
from ..params import AXES, RunConfig
from ..result import ExitStatus
from ..stepping import observation, period
from ..stepping.lanes import SEED_BOUND, episode_config
from .settings import EnvOptions, options_of
from .setup import EnvSetup

O_OBS, N_OBS = observation.O_OBS, observation.N_OBS
O_QUAT, O_OMEGA, O_ERROR, O_VOLTAGE, O_SAT, O_TIME, O_REWARD = (
    observation.O_QUAT, observation.O_OMEGA, observation.O_ERROR, observation.O_VOLTAGE, observation.O_SAT, observation.O_TIME,
    observation.O_REWARD,
)  # fmt: skip
RUNNING, TERMINATED, TRUNCATED, REFILL, BAD_ACTION, ENDED = (
    period.RUNNING, period.TERMINATED, period.TRUNCATED, period.REFILL, period.BAD_ACTION, period.ENDED,
)  # fmt: skip
COMPLETED = ExitStatus.COMPLETED
F32, F64 = np.dtype(np.float32), np.dtype(np.float64)  # the action types the compiled period is kept compiled for


def spaces_of(config: RunConfig, output: int) -> tuple[spaces.Box, spaces.Box]:
    """(action space, observation space) of one environment."""
    vmax = config.actuator.max_voltage
    if output == OUTPUT_VOLTAGE:
        action = spaces.Box(0.0, np.float32(vmax), shape=(4,), dtype=np.float32)
    else:  # u1 = V4^2 - V2^2, u2 = V3^2 - V1^2, u3 = V1^2 - V2^2 + V3^2 - V4^2 with 0 <= V_i <= V_max
        high = np.array([vmax**2, vmax**2, 2 * vmax**2], dtype=np.float32)
        action = spaces.Box(-high, high, dtype=np.float32)
    high = np.array([1.0] * 8 + [max_quat_rate(config.scenario)] * 4)
    return action, spaces.Box(-high, high, dtype=np.float64)


def max_quat_rate(scenario) -> float:
    """A bound of |d q_des / dt| per component: |omega_des| / 2 (plus rounding); 0 without tracking."""
    if scenario.track_axis not in AXES:
        return 0.0
    return 0.5 * math.radians(scenario.amplitude_deg) * scenario.frequency * (1.0 + 1e-9)


def info_of(o: np.ndarray, status: ExitStatus = COMPLETED) -> dict[str, Any]:
    """The ``info`` of a step from a fresh copy of the out row (its arrays are views into that copy)."""
    return {
        "quat_wxyz": o[O_QUAT : O_QUAT + 4],
        "omega_B": o[O_OMEGA : O_OMEGA + 3],
        "error_angle_deg": o.item(O_ERROR),
        "voltage_V": o[O_VOLTAGE : O_VOLTAGE + 4],
        "saturation_mask": int(o.item(O_SAT)),
        "time_s": o.item(O_TIME),
        "status": status,
    }


class HoverEnv(gym.Env):
    """The 3 DOF Hover twin as a Gymnasium environment: one step = one control period.

    The config's ``[controller]`` is not used: the agent is the controller. An episode is the run
    ``hover-twin run`` makes of the config, with the agent's action as the command of each period.

    Observation (float64, shape (12,)): the measured quat_wxyz the period's controller gets
    (quantised, noisy, delayed and dropped out as configured), the desired quat_wxyz and d q_des/dt
    (1/s), all at the start of the period the next action is applied in. ``info``: the true
    ``quat_wxyz`` (4,) and ``omega_B`` ((3,), rad/s) at that time, ``error_angle_deg``, ``time_s``, the
    applied ``voltage_V`` (4,) and ``saturation_mask`` (bit i: motor i + 1 at V_max) of the period
    just run, and the run's ``status`` (:class:`~hover_twin.result.ExitStatus`; ``message`` too when
    the episode ends; ``seed`` at a reset). Actions are used at the precision given: a float64
    action is not rounded to float32.

    Args:
        config: A TOML file (every key optional, as for ``hover-twin run``; its ``[env]`` table
            holds the reward weights), a :class:`~hover_twin.params.RunConfig`, or None (the defaults).
        env_options: The options as one :class:`~hover_twin.env.settings.EnvOptions`; the
            keywords given as well replace its fields.
        **keywords: The other fields of :class:`~hover_twin.env.settings.EnvOptions` (``scenario``,
            ``duration``, ``initial_euler_deg``, ``overrides``, ``action``, ``env``, ``rrd``,
            ``model``, ``render_mode``: what each means is said there); another name is a TypeError.

    Raises:
        ValueError: An unknown ``action``, a ``render_mode``.
        hover_twin.config.ConfigError: The config file or a value of it is refused.
        hover_twin.plant.ModelError: ``model`` does not load as the hover test bed.
    """

    metadata = {"render_modes": []}

    def __init__(self, config: RunConfig | str | Path | None = None, *, env_options: EnvOptions | None = None, **keywords):
        """``config`` and ``keywords``: the fields of :class:`~hover_twin.env.settings.EnvOptions`;
        or all of them as one ``env_options`` (the keywords given as well replace its fields)."""
        options = options_of("HoverEnv", env_options, config, keywords)
        setup = self.env_setup = EnvSetup.build(options, render_hint=" (record to Rerun with rrd=PATH)")
        self.render_mode = None
        self.config, self.env_params, self.action_kind, self.output = setup.config, setup.env_params, setup.action, setup.output
        self.plant, self.rrd, self.lanes, self.recorder = setup.plant, setup.rrd, setup.lanes, setup.recorder
        self.action_space, self.observation_space = spaces_of(self.config, self.output)
        self.episode_config: RunConfig | None = None  # the run of the current episode (its seed in sensor.seed)
        self.episodes = 0
        self._out = self.lanes.out[0]
        self._run_period = period.one_env_period
        self._args = (0, *self.lanes.args)

    # -- the episode ---------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start a new episode.

        Args:
            seed: The episode's ``sensor.seed`` (the streams of ``hover-twin run`` with that
                seed); None: the first episode uses the config's seed, later ones seeds drawn from
                the generator it seeded.
            options: ``{"initial_euler_deg": (roll, pitch, yaw)}``, deg, for this episode.

        Returns:
            ``(observation, info)``: the (12,) observation at t = 0 and the info (with ``seed``).

        Raises:
            ValueError: An unknown key in ``options``.
        """
        if seed is None and self._np_random is None:
            seed = self.config.sensor.seed
        super().reset(seed=seed)
        episode_seed = int(seed) if seed is not None else int(self.np_random.integers(SEED_BOUND))
        config = episode_config(self.config, episode_seed, options)
        self._end_recording(ExitStatus.INTERRUPTED, "the episode was left unfinished (reset)")
        self.lanes.reset(0, config)
        self.episode_config = config
        if self.recorder is not None:
            self.recorder.start(config)
        self.episodes += 1
        o = self._out.copy()
        info = info_of(o)
        info["seed"] = episode_seed
        self._raise_recording_error()
        return o[O_OBS : O_OBS + N_OBS], info

    def step(self, action):
        """Run one control period with ``action`` as its command.

        Args:
            action: (4,) voltages V1..V4, V, or (3,) u, V^2 (see ``action`` of the constructor);
                any array-like, used at its precision.

        Returns:
            ``(observation, reward, terminated, truncated, info)``: the (12,) observation at the
            start of the next period; the reward of the period (weights ``env``); ``terminated``
            when the run faulted (the status in ``info``), ``truncated`` when it reached its
            duration.

        Raises:
            ValueError: An action of the wrong shape.
            RuntimeError: A step after the episode ended, before ``reset()``.
        """
        if type(action) is not np.ndarray or action.ndim != 1 or (action.dtype is not F32 and action.dtype is not F64):
            action = self._as_action(action)
        code = self._run_period(*self._args, action)
        o = self._out.copy()
        if code == RUNNING:
            return (
                o[:N_OBS],
                o.item(O_REWARD),
                False,
                False,
                info_of(o),
            )
        return self._not_running(code, o, action)

    def _as_action(self, action) -> np.ndarray:
        """Any other action as the float64 vector the compiled period takes (which is compiled per array type)."""
        a = np.asarray(action, dtype=np.float64)
        if a.ndim != 1:
            raise ValueError(f"action: expected {self.action_space.shape[0]} numbers ({self.action_kind}), got shape {a.shape}")
        return a

    def _not_running(self, code: int, o: np.ndarray, action):
        """A period that did not end RUNNING: a refill of the inputs, the end of the episode, a refused call."""
        if code == BAD_ACTION:
            width = 3 if self.output == OUTPUT_VIRTUAL else 4
            raise ValueError(f"action: expected {width} numbers ({self.action_kind}), got shape {np.shape(action)}")
        if code == ENDED:
            raise RuntimeError("step() without an episode: call reset() first (the last episode has ended)")
        lanes = self.lanes
        if code == REFILL:
            if self.recorder is not None:
                self.recorder.rows()  # before the refill moves this chunk's rows out
            lanes.refill(0)
            late = lanes.clock_fault(0)
            if late is None:
                self._raise_recording_error()
                return o[:N_OBS], o.item(O_REWARD), False, False, info_of(o)
            lanes.counters[0, period.DONE] = 1
            status, message = late
            code = TERMINATED
        else:
            status, message = lanes.status(0)
            if status is not COMPLETED:
                code = TERMINATED
        terminated, truncated = code == TERMINATED, code == TRUNCATED
        info = info_of(o, status)
        info["message"] = message
        self._end_recording(status, message)
        self._raise_recording_error()
        return o[:N_OBS], o.item(O_REWARD), terminated, truncated, info

    def close(self):
        """End the environment: an unfinished episode's recording is completed as interrupted."""
        self._end_recording(ExitStatus.INTERRUPTED, "the episode was left unfinished (close)")
        super().close()
        self._raise_recording_error()

    def _end_recording(self, status: ExitStatus, message: str) -> None:
        if self.recorder is not None:
            self.recorder.end(status, message)

    def _raise_recording_error(self) -> None:
        """A recording that failed during the call, raised once the env's own state is complete."""
        if self.recorder is not None:
            self.recorder.raise_error()

"""``HoverVectorEnv``: N twins stepped together in threads of the compiled core, Gymnasium 1.x autoreset (NEXT_STEP)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

import numba
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..core.mujoco_c import quiet_engine
from ..params import RunConfig
from ..result import ExitStatus
from ..stepping import observation, period
from ..stepping.lanes import SEED_BOUND, episode_config
from .recorder import EpisodeRecorder
from .settings import EnvOptions, options_of
from .setup import EnvSetup
from .hover_env import F32, F64, spaces_of

COMPLETED = ExitStatus.COMPLETED

# A vector step is one short parallel region (~0.25 ms for 64 environments on 2 cores) ending at a
# barrier, with ~20 us of Python between two. libgomp's default is to spin 300,000 times before a
# waiting thread sleeps: on a machine whose cores other processes also want, a spinning thread loses
# its core's turn and a step waits whole time slices for it. Measured on the shared 2-core machine
# (64 environments, env steps x substeps over the bare rate of both cores measured meanwhile):
# default spin 0.81 idle but 0.07 busy; OMP_WAIT_POLICY=PASSIVE (sleep at once) 0.60 idle, 0.81 busy;
# GOMP_SPINCOUNT=2000 0.76 idle, 0.72-0.76 busy. Read when numba first starts its threads, so set
# here, before that, unless the user chose (no effect if threads already ran in this process).
SPIN_COUNT = "2000"
if "OMP_WAIT_POLICY" not in os.environ and "GOMP_SPINCOUNT" not in os.environ:
    os.environ["GOMP_SPINCOUNT"] = SPIN_COUNT


class HoverVectorEnv(VectorEnv):
    """``num_envs`` environments of :class:`~hover_twin.env.HoverEnv` (same arguments), each on its
    own MjData, stepped by one call of the compiled core that runs them in ``prange`` threads.
    Observations are (num_envs, 12), actions (num_envs, 4) voltages or (num_envs, 3) u, rewards,
    ``terminated`` and ``truncated`` (num_envs,).

    Autoreset (``metadata["autoreset_mode"]`` = NEXT_STEP, Gymnasium 1.x's default): the step that
    ends an episode returns its last observation with terminated or truncated; the next step
    resets that environment (its action is ignored) and returns the reset observation with reward
    0 and neither flag. Each environment keeps its own period counter, so after autoresets they
    are at different times. Seeds: ``reset(seed=s)`` gives environment i the episode seed s + i
    (a list gives each its own); without a seed the first reset uses the config's seed + i; every
    later episode of environment i (autoreset, or reset() without a seed) draws its seed from a
    generator seeded with environment i's first seed, as :class:`HoverEnv` does, so environment
    i's episodes are those of a HoverEnv reset with seed s + i, bit for bit.

    ``infos``: the keys of HoverEnv's info as arrays over the environments, each with its
    ``_key`` mask (``message`` where an episode ended, ``seed`` where one began).

    Args:
        num_envs: How many environments (>= 1).
        config: As :class:`~hover_twin.env.HoverEnv`'s, for all of them.
        record_env: The environment whose episodes ``rrd`` records (0..num_envs - 1), as HoverEnv
            records its own (one file per episode).
        nthread: Threads of the compiled core (0: one per core).
        env_options: The options as one :class:`~hover_twin.env.settings.EnvOptions`, as HoverEnv's.
        **keywords: The fields of :class:`~hover_twin.env.settings.EnvOptions` but ``config``, as
            HoverEnv's.

    Raises:
        ValueError: An unknown ``action``, a ``render_mode``, ``num_envs`` or ``record_env`` out
            of range.
        hover_twin.config.ConfigError: The config file or a value of it is refused.
        hover_twin.plant.ModelError: ``model`` does not load as the hover test bed.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        config: RunConfig | str | Path | None = None,
        *,
        record_env: int = 0,
        nthread: int = 0,
        env_options: EnvOptions | None = None,
        **keywords,
    ):
        """``config`` and ``keywords``: the fields of :class:`~hover_twin.env.settings.EnvOptions`, as
        HoverEnv's; or all of them as one ``env_options`` (the keywords given as well replace its fields)."""
        options = options_of("HoverVectorEnv", env_options, config, keywords)
        setup = self.env_setup = EnvSetup.build(options, num_envs=num_envs, record_env=record_env)
        self.render_mode = None
        self.config, self.env_params, self.action_kind, self.output = setup.config, setup.env_params, setup.action, setup.output
        self.plant, self.rrd, self.lanes, self.recorder = setup.plant, setup.rrd, setup.lanes, setup.recorder
        self.num_envs, self.width, self.nthread = num_envs, setup.width, nthread
        self.single_action_space, self.single_observation_space = spaces_of(self.config, self.output)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._rngs: list[np.random.Generator | None] = [None] * num_envs
        self._started = False
        self._prev_done = np.zeros(num_envs, dtype=np.bool_)
        self._status = np.full(num_envs, COMPLETED, dtype=object)
        self._codes = np.zeros(num_envs, dtype=np.int64)
        self._any_done = False
        self._all = np.ones(num_envs, dtype=np.bool_)
        self._all.flags.writeable = False
        self._every = self._all  # the mask of the info keys every environment has
        self._action_shape = (num_envs, self.width)
        self.episode_seeds = np.zeros(num_envs, dtype=np.int64)  # the current episode's seed of each environment

    # -- resets --------------------------------------------------------------------------------

    def _reset_lane(self, i: int, seed: int | None, options) -> int:
        if seed is not None:
            self._rngs[i] = seeding.np_random(int(seed))[0]
            episode_seed = int(seed)
        else:
            episode_seed = int(self._rngs[i].integers(SEED_BOUND))
        recorder = self._recorder_of(i)
        if recorder is not None:
            recorder.end(ExitStatus.INTERRUPTED, "the episode was left unfinished (reset)")
        config = episode_config(self.config, episode_seed, options)
        self.lanes.reset(i, config)
        if recorder is not None:
            recorder.start(config)
        self._status[i] = COMPLETED
        self.episode_seeds[i] = episode_seed
        return episode_seed

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None):
        """Every environment anew.

        Args:
            seed: One seed s (environment i gets s + i), one per environment, or None (see the
                class for the seeds).
            options: As :meth:`HoverEnv.reset <hover_twin.env.hover_env.HoverEnv.reset>`'s, for all.

        Returns:
            ``(observations, infos)``: (num_envs, 12) and the infos (with ``seed``).

        Raises:
            ValueError: A list of seeds not one per environment, an unknown key in ``options``.
        """
        n = self.num_envs
        if seed is None:
            seeds = [None] * n if self._started else [self.config.sensor.seed + i for i in range(n)]
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = [int(s) for s in seed]
            if len(seeds) != n:
                raise ValueError(f"seed: expected {n} seeds, got {len(seeds)}")
        super().reset(seed=seeds[0] if seeds[0] is not None else None)
        for i in range(n):
            self._reset_lane(i, seeds[i], options)
        self._started = True
        self._prev_done = np.zeros(n, dtype=np.bool_)
        self._any_done = False
        out = self.lanes.out.copy()
        infos = self._infos(out, np.ones(n, dtype=np.bool_), None)
        if self.recorder is not None:
            self.recorder.raise_error()
        return np.ascontiguousarray(out[:, : observation.N_OBS]), infos

    # -- steps ---------------------------------------------------------------------------------

    def step(self, actions):
        """One control period of every environment (an environment whose episode ended at the
        last step begins anew instead: its action is ignored).

        Args:
            actions: (num_envs, 4) voltages or (num_envs, 3) u, as the ``action`` kind says.

        Returns:
            ``(observations, rewards, terminated, truncated, infos)``: (num_envs, 12), (num_envs,)
            each, and the infos.

        Raises:
            ValueError: Actions of the wrong shape.
            RuntimeError: A step before ``reset()``.
        """
        if type(actions) is not np.ndarray or (actions.dtype is not F32 and actions.dtype is not F64):
            actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != self._action_shape:
            raise ValueError(f"actions: expected shape ({self.num_envs}, {self.width}) ({self.action_kind}), got {actions.shape}")
        if not self._started:
            raise RuntimeError("step() before reset()")
        lanes, codes = self.lanes, self._codes
        done = self._prev_done
        if self._any_done:  # NEXT_STEP: environments whose episode ended last step begin anew, their action ignored
            for i in np.flatnonzero(done).tolist():
                self._reset_lane(i, None, None)
            active = ~done
        else:
            active = self._all
        codes.fill(period.RUNNING)
        with quiet_engine():  # shared with runs in other threads (env_periods runs without the GIL)
            if self.nthread:
                self._threaded(active, actions)
            else:
                period.env_periods(active, *lanes.args, actions, codes)
        terminated = np.zeros(self.num_envs, dtype=np.bool_)
        truncated = np.zeros(self.num_envs, dtype=np.bool_)
        messages = None
        if codes.any():  # something other than a plain step: refills, ends of episodes
            messages = self._outcomes(codes, terminated, truncated)
        out = lanes.out.copy()
        rewards = out[:, observation.O_REWARD]
        if self._any_done:
            rewards[done] = 0.0  # the reset step's (its out row holds no reward anyway)
        infos = self._infos(out, done if self._any_done else None, messages)
        self._prev_done = terminated | truncated
        self._any_done = messages is not None
        if self.recorder is not None:
            self.recorder.raise_error()  # a recording that failed in this step, now that the lanes are complete
        return np.ascontiguousarray(out[:, : observation.N_OBS]), np.ascontiguousarray(rewards), terminated, truncated, infos

    def _threaded(self, active, actions) -> None:
        previous = numba.get_num_threads()
        numba.set_num_threads(min(self.nthread, numba.config.NUMBA_NUM_THREADS))
        try:
            period.env_periods(active, *self.lanes.args, actions, self._codes)
        finally:
            numba.set_num_threads(previous)

    def _outcomes(self, codes, terminated, truncated) -> dict[int, str] | None:
        """Refill the lanes that need it; mark the ended ones with the run's status. The messages of the ended ones."""
        lanes = self.lanes
        if codes.min() < period.RUNNING:  # cannot happen: every active lane has an episode and the shape is checked
            raise RuntimeError(f"compiled step refused environments {np.flatnonzero(codes < 0).tolist()}")
        for i in np.flatnonzero(codes == period.REFILL).tolist():
            if self._recorder_of(i) is not None:
                self.recorder.rows()  # before the refill moves this chunk's rows out
            lanes.refill(i)
            if lanes.clock_fault(i) is not None:
                lanes.counters[i, period.DONE] = 1
                codes[i] = period.TERMINATED
        ended = np.flatnonzero((codes == period.TERMINATED) | (codes == period.TRUNCATED)).tolist()
        if not ended:
            return None
        messages = {}
        for i in ended:
            status, message = lanes.status(i)
            self._status[i] = status
            messages[i] = message
            if status is not COMPLETED or codes[i] == period.TERMINATED:
                terminated[i] = True
            else:
                truncated[i] = True
            if self._recorder_of(i) is not None:
                self.recorder.end(status, message)
        return messages

    def _recorder_of(self, i: int) -> EpisodeRecorder | None:
        """The recorder, if environment i is the one recorded."""
        return self.recorder if self.recorder is not None and i == self.recorder.lane else None

    def _infos(self, out: np.ndarray, began: np.ndarray | None, messages: dict[int, str] | None) -> dict[str, Any]:
        """Views into this step's copy of the out rows; the masks of the keys every environment has are one
        read-only array."""
        o = observation
        every = self._every
        infos: dict[str, Any] = {
            "quat_wxyz": out[:, o.O_QUAT : o.O_QUAT + 4],
            "_quat_wxyz": every,
            "omega_B": out[:, o.O_OMEGA : o.O_OMEGA + 3],
            "_omega_B": every,
            "error_angle_deg": out[:, o.O_ERROR],
            "_error_angle_deg": every,
            "voltage_V": out[:, o.O_VOLTAGE : o.O_VOLTAGE + 4],
            "_voltage_V": every,
            "saturation_mask": out[:, o.O_SAT].astype(np.int64),
            "_saturation_mask": every,
            "time_s": out[:, o.O_TIME],
            "_time_s": every,
            "status": self._status.copy(),
            "_status": every,
        }
        if messages:
            text = np.full(self.num_envs, None, dtype=object)
            mask = np.zeros(self.num_envs, dtype=np.bool_)
            for i, message in messages.items():
                text[i] = message
                mask[i] = True
            infos["message"], infos["_message"] = text, mask
        if began is not None:
            infos["seed"] = np.where(began, self.episode_seeds, 0)
            infos["_seed"] = began.copy()
        return infos

    def close_extras(self, **kwargs):
        """End the environments (Gymnasium's ``close`` calls it): an unfinished recorded episode is
        completed as interrupted.

        Args:
            **kwargs: Gymnasium's, unused.
        """
        recorder = self.recorder
        if recorder is not None and self.lanes is not None:
            recorder.end(ExitStatus.INTERRUPTED, "the episode was left unfinished (close)")
        self.lanes = None
        if recorder is not None:
            recorder.raise_error()

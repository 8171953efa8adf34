"""The twin as a Gymnasium environment (optional extra ``env``: ``pip install hover-twin[env]``).

``import hover_twin.env`` registers ``HoverTwin-v0`` (or name the module in the id:
``gymnasium.make("hover_twin.env:HoverTwin-v0")``)::

    env = gymnasium.make("HoverTwin-v0", config="run.toml", scenario="roll")
    obs, info = env.reset(seed=3)               # the noise of `hover-twin run --seed 3`
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

    envs = gymnasium.make_vec("HoverTwin-v0", num_envs=64, vectorization_mode="vector_entry_point")

:class:`HoverEnv` (:mod:`.single`) steps one control period of the run's compiled core per call,
with the agent's action as the command of the external controller;
:class:`HoverVectorEnv` (:mod:`.vector`) steps many in threads. The reward and its weights
(``[env]`` table): :class:`EnvParams` (:mod:`.settings`).
"""

from __future__ import annotations

try:
    import gymnasium
except ImportError as exc:  # an optional extra
    raise ImportError("hover_twin.env needs gymnasium >= 1.0: pip install 'hover-twin[env]'") from exc

from .settings import EnvParams, env_params
from .single import HoverEnv
from .vector import HoverVectorEnv

ENV_ID = "HoverTwin-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID,
        entry_point="hover_twin.env.single:HoverEnv",
        vector_entry_point="hover_twin.env.vector:HoverVectorEnv",
        nondeterministic=False,
    )

__all__ = ["ENV_ID", "EnvParams", "HoverEnv", "HoverVectorEnv", "env_params"]

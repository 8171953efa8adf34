"""The twin as a Gymnasium environment (optional extra ``env``: ``pip install hover-twin[env]``).

``import hover_twin.env`` registers ``HoverTwin-v0`` (or name the module in the id:
``gymnasium.make("hover_twin.env:HoverTwin-v0")``)::

    env = gymnasium.make("HoverTwin-v0", config="run.toml", scenario="roll")
    obs, info = env.reset(seed=3)               # the noise of `hover-twin run --seed 3`
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

    envs = gymnasium.make_vec("HoverTwin-v0", num_envs=64, vectorization_mode="vector_entry_point")

:class:`HoverEnv` (:mod:`.hover_env`) steps one control period of the run's compiled core per call,
with the agent's action as the command of the external controller;
:class:`HoverVectorEnv` (:mod:`.vector_env`) steps many in threads. The reward and its weights
(``[env]`` table): :class:`EnvParams`; what an environment is built from (the constructors' keywords):
:class:`EnvOptions` (both in :mod:`.settings`). The compiled side, which the real-time
server shares and which needs no gymnasium, is :mod:`hover_twin.stepping`; without gymnasium, naming :class:`HoverEnv` or :class:`HoverVectorEnv` raises the
ImportError that says how to install it.
"""

from __future__ import annotations

from .._lazy import attach
from .settings import EnvOptions, EnvParams, env_params

ENV_ID = "HoverTwin-v0"
GYM_CLASSES = {"HoverEnv": (f"{__name__}.hover_env", "HoverEnv"), "HoverVectorEnv": (f"{__name__}.vector_env", "HoverVectorEnv")}

try:
    import gymnasium
except ImportError:  # an optional extra: the compiled side (hover_twin.stepping) works without it
    gymnasium = None
else:
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point="hover_twin.env.hover_env:HoverEnv",
            vector_entry_point="hover_twin.env.vector_env:HoverVectorEnv",
            nondeterministic=False,
        )


_resolve, __dir__ = attach(__name__, GYM_CLASSES)  # imported when first named (they need gymnasium)


def __getattr__(name: str):
    if name in GYM_CLASSES and gymnasium is None:
        raise ImportError("hover_twin.env needs gymnasium >= 1.0: pip install 'hover-twin[env]'")
    return _resolve(name)


__all__ = ["ENV_ID", "EnvOptions", "EnvParams", "HoverEnv", "HoverVectorEnv", "env_params"]

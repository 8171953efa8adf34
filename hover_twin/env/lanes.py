"""The environments' lanes: :class:`~hover_twin.core.lanes.Lanes` (the arrays of N runs stepped one
period at a time, shared with the real-time server), and how an episode becomes a run."""

from __future__ import annotations

import dataclasses

from ..core.lanes import REFERENCE_TABLE_MAX_PERIODS, Lanes, desired_quat_rate, reference_table  # noqa: F401  (the env's names)
from ..params import RunConfig

SEED_BOUND = 2**32  # episode seeds drawn by an environment's generator are below this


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

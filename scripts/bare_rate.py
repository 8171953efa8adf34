"""The bare ``mj_step`` rate of the default compiled model, in one process or several at once: the
denominator of every speed ratio of ``scripts/bench.py`` and ``scripts/bench_env.py``."""

from __future__ import annotations

import functools
import multiprocessing
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hover_twin.core.binding import initial_quat  # noqa: E402
from hover_twin.params import RunConfig  # noqa: E402
from hover_twin.plant import cached_plant  # noqa: E402


def bare_rate(steps: int = 100_000, timers: bool = True) -> float:
    """Python loop of single mj_step calls on the default compiled model; ``timers=False``: with
    MuJoCo's stage timers off, as the twin's runs have them (mujoco_c.quiet_engine)."""
    import contextlib

    import mujoco

    from hover_twin.core.mujoco_c import quiet_engine

    config = RunConfig()
    model = cached_plant(config.plant, config.rates).model
    data = mujoco.MjData(model)
    data.qpos[:4] = initial_quat(config)
    data.ctrl[:4] = 100.0
    if model.nu > 4:
        data.ctrl[4:] = 10.0
    step = mujoco.mj_step
    with contextlib.nullcontext() if timers else quiet_engine():
        t0 = time.perf_counter()
        for _ in range(steps):
            step(model, data)
        return steps / (time.perf_counter() - t0)


def parallel_bare_rate(cores: int, steps: int = 200_000, timers: bool = True) -> float:
    """Sum of the bare rates of ``cores`` processes stepping at the same time (the machine's ceiling
    as it is now, with whatever else runs on it)."""
    ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
    with ctx.Pool(cores) as pool:
        return float(sum(pool.map(functools.partial(bare_rate, timers=timers), [steps] * cores)))

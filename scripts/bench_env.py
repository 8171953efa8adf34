#!/usr/bin/env python3
"""Speed of the Gymnasium environments against bare MuJoCo, as ratios (not timed tests).

    python scripts/bench_env.py [--repeats N] [--envs N] [--steps N]

Measured interleaved and repeated (the fastest of the repeats is the least disturbed one on a
shared machine), on the default configuration with a constant action (2 V on every motor), the
agent's own cost left out:
  single   HoverEnv.step in a Python loop: physics steps / s (env steps x substeps) over the bare
           rate of the same model (a Python loop of mj_step, scripts/bare_rate.py);
           target >= 0.5. Also through gymnasium.make's wrappers (order enforcing, env checker).
  vector   a HoverVectorEnv of --envs (64) environments: env steps / s x substeps over the bare
           rate of all cores (one bare loop per core, in as many processes, at once); target >= 0.7.
The last line printed is one JSON object; ``scripts/bench.py`` puts it under "env" (measure_env: this
script in a new process, so that the threads start with hover_twin.env's OpenMP wait policy).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

from bare_rate import bare_rate, parallel_bare_rate  # noqa: E402

ACTION_V = 2.0


def single_rate(env, steps: int) -> float:
    """Env steps / s of a Python loop of env.step (resets included when an episode ends)."""
    action = np.full(4, ACTION_V, dtype=np.float32)
    env.reset(seed=0)
    step = env.step
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = step(action)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - t0)


def vector_rate(envs, steps: int) -> float:
    """Env steps / s (steps x num_envs) of a loop of envs.step (autoresets included)."""
    actions = np.full((envs.num_envs, 4), ACTION_V, dtype=np.float32)
    envs.reset(seed=0)
    step = envs.step
    t0 = time.perf_counter()
    for _ in range(steps):
        step(actions)
    return steps * envs.num_envs / (time.perf_counter() - t0)


def measure_env(repeats: int = 5, num_envs: int = 64, single_steps: int = 20_000) -> dict:
    """The figures, measured in a new process: the environments' threads start there with the
    settings hover_twin.env gives them (its OpenMP wait policy), not as an earlier sweep left them."""
    command = [sys.executable, __file__, "--repeats", str(repeats), "--envs", str(num_envs), "--steps", str(single_steps)]
    done = subprocess.run(command, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def measure_here(repeats: int = 5, num_envs: int = 64, single_steps: int = 20_000) -> dict:
    import gymnasium

    import hover_twin.env  # noqa: F401  (registers HoverTwin-v0)
    from hover_twin.env import HoverEnv, HoverVectorEnv

    vector_steps = max(1, single_steps // 20)
    env = HoverEnv()
    wrapped = gymnasium.make("HoverTwin-v0")
    envs = HoverVectorEnv(num_envs)
    substeps = env.config.rates.substeps
    cores = os.cpu_count() or 1
    single_rate(env, 100), single_rate(wrapped, 100), vector_rate(envs, 10)  # compile or load the cache
    bare, bare_off, single, single_make, parallel, parallel_off, vector = [], [], [], [], [], [], []
    for _ in range(repeats):
        bare.append(bare_rate(2 * single_steps))
        bare_off.append(bare_rate(2 * single_steps, timers=False))
        single.append(single_rate(env, single_steps))
        single_make.append(single_rate(wrapped, single_steps))
        parallel.append(parallel_bare_rate(cores, 2 * vector_steps * num_envs // cores))
        parallel_off.append(parallel_bare_rate(cores, 2 * vector_steps * num_envs // cores, timers=False))
        vector.append(vector_rate(envs, vector_steps))
    b, s, sm, p, v = max(bare), max(single), max(single_make), max(parallel), max(vector)
    b_off, p_off = max(bare_off), max(parallel_off)
    return {
        # against bare loops with MuJoCo's stage timers off too (the env steps run with them off): the env's own overhead
        "single_ratio_timers_off": round(s * substeps / b_off, 3),
        "vector_ratio_timers_off": round(v * substeps / p_off, 3),
        "bare_steps_per_s": round(b),
        "single_steps_per_s": round(s),
        "single_physics_steps_per_s": round(s * substeps),
        "single_ratio": round(s * substeps / b, 3),
        "single_ratio_make": round(sm * substeps / b, 3),
        "single_step_us": round(1e6 / s, 2),
        "cores": cores,
        "num_envs": num_envs,
        "parallel_bare_steps_per_s": round(p),
        "vector_env_steps_per_s": round(v),
        "vector_ratio": round(v * substeps / p, 3),
        # the cores' bare loops together short of cores x one bare loop: something else ran meanwhile; the
        # threads of the vector env suffer more from that than processes do (each step ends at a barrier)
        "busy_machine": bool(p < 0.8 * cores * b),
        "repeats": repeats,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument(
        "--steps", type=int, default=20_000, help="single-env steps per repeat (the vector env runs 1/20 of them)"
    )
    args = parser.parse_args(argv)
    figures = measure_here(args.repeats, args.envs, args.steps)
    print(f"bare mj_step:    {figures['bare_steps_per_s']:>9,} steps/s")
    print(
        f"single env:      {figures['single_steps_per_s']:>9,} env steps/s ({figures['single_step_us']} us a step), "
        f"physics / bare {figures['single_ratio']:.3f} (target >= 0.5), through gymnasium.make {figures['single_ratio_make']:.3f}"
    )
    print(f"bare, {figures['cores']} cores: {figures['parallel_bare_steps_per_s']:>9,} steps/s")
    print(
        f"vector env x{figures['num_envs']}: {figures['vector_env_steps_per_s']:>9,} env steps/s, "
        f"physics / bare of all cores {figures['vector_ratio']:.3f} (target >= 0.7)"
    )
    if figures["busy_machine"]:
        print("note: the cores were not all free (bare loops on all cores < 0.8 x cores x one); the vector figure is low")
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""The paper's controller and Quanser's LQR as Gymnasium agents of HoverTwin-v0, and their returns.

    python scripts/env_example.py [--config FILE.toml] [--scenario NAME] [--duration S] [--seed N]

Each controller sees only the observation (the measured quaternion, the desired one and its
rate) and acts through the env: the paper's law commands the virtual input u (``action="virtual"``,
eq. 6 in the env), the LQR the four voltages (``action="voltage"``). A constant-bias agent (every
motor at V_b, no feedback) gives a baseline. Prints each one's return, status and final error;
the episodes are the runs of ``hover-twin run --controller paper|lqr --seed N``, period for period.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import gymnasium  # noqa: E402
import numpy as np  # noqa: E402

import hover_twin.env  # noqa: E402,F401  (registers HoverTwin-v0)
from hover_twin.controllers import make_controller  # noqa: E402
from hover_twin.controllers.base import OUTPUT_VIRTUAL  # noqa: E402
from hover_twin.params import ControllerParams  # noqa: E402


def compiled_agent(config, name: str):
    """observation -> action of the compiled controller ``name`` (its own state, reset per episode)."""
    ctl = make_controller(dataclasses.replace(config, controller=ControllerParams(name)))
    ctl.reset()
    width = 3 if ctl.output == OUTPUT_VIRTUAL else 4
    return lambda obs: np.array(ctl.control(obs[0:4], obs[4:8])[:width])


def episode(env, agent, seed: int) -> dict:
    obs, info = env.reset(seed=seed)
    total, steps, errors = 0.0, 0, []
    while True:
        obs, reward, terminated, truncated, info = env.step(agent(obs))
        total += reward
        steps += 1
        errors.append(info["error_angle_deg"])
        if terminated or truncated:
            break
    tail = np.array(errors[len(errors) // 2 :])
    return {
        "return": total,
        "steps": steps,
        "status": info["status"].value + (f" ({info['message']})" if info.get("message") else ""),
        "rms_error_deg_second_half": float(np.sqrt(np.mean(tail**2))),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", help="configuration file (every key optional; [env] holds the reward weights)")
    parser.add_argument("--scenario", help="pitch (default), roll, pitch-experiment, roll-experiment, custom")
    parser.add_argument("--duration", type=float, help="episode length, s")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    kwargs = dict(config=args.config, scenario=args.scenario, duration=args.duration)
    paper_env = gymnasium.make("HoverTwin-v0", action="virtual", **kwargs)
    voltage_env = gymnasium.make("HoverTwin-v0", action="voltage", **kwargs)
    config = paper_env.unwrapped.config
    bias = np.full(4, config.actuator.bias_voltage)
    agents = [
        ("paper (virtual input u)", paper_env, compiled_agent(config, "paper")),
        ("LQR (voltages)", voltage_env, compiled_agent(config, "lqr")),
        ("constant V_b (no feedback)", voltage_env, lambda obs: bias),
    ]
    w = paper_env.unwrapped.env_params
    print(
        f"HoverTwin-v0: {config.scenario.name}, {config.scenario.duration:g} s ({config.n_periods} steps), seed {args.seed}; "
        f"reward -({w.error_weight:g} theta^2 + {w.effort_weight:g} sum V^2), {w.termination_cost:g} per period left on a fault"
    )
    for name, env, agent in agents:
        r = episode(env, agent, args.seed)
        print(
            f"  {name:<28} return {r['return']:>12.3f}  over {r['steps']} steps, {r['status']}, "
            f"RMS error (second half) {r['rms_error_deg_second_half']:.3f} deg"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())

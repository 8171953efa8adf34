#!/usr/bin/env python3
"""Train a policy for the ``policy`` controller with Stable-Baselines3 PPO on the twin's vector env.

    pip install -e '.[learn]'     # stable-baselines3, torch (a CPU build), tqdm and rich; tensorboard optional
    python scripts/train_policy.py --out scripts/policy/paper-scenarios.npz --curve docs/policy-training.png --minutes 18

The agent sees the features the ``policy`` controller computes (hover_twin.controllers.policy.features:
e_v and its filtered rate, from the env's measured and desired quaternion, with the paper's 10 % sensor
noise and the encoders), scaled by fixed constants (OBS_SCALE); its action in [-1, 1] is scaled to the
env's action (u of eq. 5 by default, ACTION_SCALE) and held for ``--hold`` control periods (the policy
file's hold_periods: the controller runs the network as often). The env is HoverTwin-v0's vector env
(compiled core), one per reference family: the paper's pitch and roll scenarios, square waves like the
rig log's (Quanser's lab: +/-4 deg pitch and roll, +/-5 deg yaw, two phasings), and levelling with no
reference; every episode starts from a random initial attitude. The reward is the env's own (EnvParams:
-(error_weight theta^2 + effort_weight sum V^2) per period, summed over a decision's periods), with the
weights given here; SB3's VecNormalize scales it by its running return spread for the optimiser only.

By default the network is first fitted (``--warm-start KP,KD``, behaviour cloning on random features) to
a PD law in the same scaled features, and PPO then refines it: from scratch, PPO did not learn within
the 20-minute budget on this machine (docs/policy.md says how far it got and why).

Seeded and reproducible: the same arguments give the same policy on the same machine and libraries
(torch on one thread; SB3's seed; the episodes' seeds and initial attitudes from one generator), as long
as the run stops at --timesteps rather than at the --minutes budget (which depends on the machine's load).
Logs: SB3's CSV and stdout always, TensorBoard event files when the tensorboard package is installed
(SB3 writes them then), a progress bar (tqdm and rich, SB3's own). At the end: the policy as a small
.npz (hover_twin.controllers.mlp), the training curve PNG (--curve), and the control periods per second
inside SB3 against the bare vector env's own rate (their ratio).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hover_twin.controllers import policy as policy_module  # noqa: E402
from hover_twin.controllers.mlp import N_FEATURES, write_policy  # noqa: E402
from hover_twin.stepping import observation  # noqa: E402

OBS_SCALE = (0.03, 0.03, 0.03, 0.5, 0.5, 0.5)  # e_v (3.4 deg of error) and its rate, 1/s: a PD near the frame level has gains ~1
ACTION_SCALE = {"virtual": (150.0, 150.0, 1000.0), "voltage": (11.0, 11.0, 11.0, 11.0)}  # V^2 (u1, u2, u3) or V
ACTION_OFFSET = {"virtual": (0.0, 0.0, 0.0), "voltage": (13.0, 13.0, 13.0, 13.0)}


def families(square_phases: bool = True) -> list[tuple[str, dict]]:
    """(name, overrides) of every reference family trained on."""
    out = [
        ("pitch", {"scenario": {"name": "pitch"}}),
        ("roll", {"scenario": {"name": "roll"}}),
        ("level", {"scenario": {"name": "custom", "track_axis": "none"}}),
        # the rig log's square waves, switched early enough to be seen in an episode
        ("square-a", {"scenario": {"name": "square", "square_phase_s": [1.0, 2.0, 3.0]}}),
    ]
    if square_phases:
        out.append(("square-b", {"scenario": {"name": "square", "square_phase_s": [2.5, 1.5, 0.5], "square_period_s": [5.0, 4.0, 8.0]}}))
    return out


class TwinVecEnv:
    """SB3's VecEnv over one HoverVectorEnv per reference family: features in, scaled actions out,
    immediate autoreset (SB3's convention: the reset observation is returned, the last one is in
    ``terminal_observation``), random initial attitudes from a seeded generator."""

    def __init__(self, args, seed: int):
        import gymnasium
        from gymnasium import spaces

        import hover_twin.env  # noqa: F401  (registers HoverTwin-v0)

        self.args = args
        self.rng = np.random.default_rng(seed)
        self.parts = []
        env_weights = {"error_weight": args.error_weight, "effort_weight": args.effort_weight}
        for _, overrides in families():
            venv = gymnasium.make_vec(
                "HoverTwin-v0", num_envs=args.envs_per_family, vectorization_mode="vector_entry_point",
                duration=args.episode_s, overrides=overrides, action=args.action, env=env_weights, nthread=args.env_threads,
            )  # fmt: skip
            self.parts.append(venv.unwrapped if hasattr(venv, "unwrapped") else venv)
        self.num_envs = sum(p.num_envs for p in self.parts)
        self.width = self.parts[0].width
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(N_FEATURES,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.width,), dtype=np.float32)
        control_dt = self.parts[0].config.rates.control_dt
        self.feature_params = policy_module.feature_params(args.rate_cutoff_hz, args.rate_damping, control_dt)
        self.states = np.zeros((self.num_envs, policy_module.S_BUF))
        self.x = np.zeros((self.num_envs, N_FEATURES))
        self.obs_scale = np.array(OBS_SCALE)
        self.action_scale = np.array(ACTION_SCALE[args.action]) * args.action_gain
        self.action_offset = np.array(ACTION_OFFSET[args.action])
        self.raw = np.zeros((self.num_envs, observation.N_OBS))
        self.render_mode = None
        self.hold = args.hold
        self.env_steps = 0  # control periods of all lanes
        self.returns = np.zeros(self.num_envs)  # the env's reward summed over the current episode of each lane
        self.lengths = np.zeros(self.num_envs, dtype=np.int64)
        self.t0 = time.perf_counter()
        self.env_seconds = 0.0  # wall time inside the vector envs' steps
        self._actions = None

    def _initial_euler(self):
        return tuple(float(v) for v in self.rng.uniform(-self.args.initial_deg, self.args.initial_deg, 3))

    def _reset_lane(self, part, i: int) -> np.ndarray:
        """A new episode of lane i of ``part`` (a seed and initial attitude from our generator); its raw observation."""
        part._reset_lane(i, int(self.rng.integers(2**31)), {"initial_euler_deg": self._initial_euler()})
        part._prev_done[i] = False
        return part.lanes.out[i, : observation.N_OBS]

    def reset(self):
        at = 0
        for part in self.parts:
            part.reset(seed=int(self.rng.integers(2**31)), options={"initial_euler_deg": self._initial_euler()})
            for i in range(part.num_envs):  # each lane its own initial attitude
                self.raw[at + i] = self._reset_lane(part, i)
            part._any_done = False
            at += part.num_envs
        self.states[:] = 0.0
        self.returns[:], self.lengths[:] = 0.0, 0
        return self._observe()

    def _observe(self) -> np.ndarray:
        """Every lane's features of its raw observation (updating its filter), scaled."""
        raw = self.raw
        policy_module.features_batch(self.feature_params, self.states, raw[:, 0:4], raw[:, 4:8], self.x)
        return (self.x / self.obs_scale).astype(np.float32)

    def step_async(self, actions):
        self._actions = actions

    def step_wait(self):
        """One decision: the action held for ``hold`` control periods (the controller's hold_periods), the
        features updated every period, the env's rewards of those periods summed."""
        a = np.clip(np.asarray(self._actions, dtype=np.float64), -1.0, 1.0)
        cmd = self.action_offset + self.action_scale * a
        rewards = np.zeros(self.num_envs)
        dones = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        infos = [{} for _ in range(self.num_envs)]
        t0 = time.perf_counter()
        for _ in range(self.hold):
            at = 0
            ended = []
            for part in self.parts:
                n = part.num_envs
                obs, rew, term, trunc, _ = part.step(cmd[at : at + n])
                self.raw[at : at + n] = obs
                rewards[at : at + n] += rew
                for i in np.flatnonzero(term | trunc).tolist():
                    ended.append((part, i, at + i, bool(trunc[i] and not term[i])))
                at += n
            self.env_steps += self.num_envs
            x = self._observe()
            for part, i, j, trunc_j in ended:
                # an episode ends at a decision (its periods a multiple of hold) unless it failed: then the new
                # one starts inside this decision's periods, with this action until the next decision
                dones[j], truncated[j] = True, trunc_j
                infos[j]["terminal_observation"] = x[j].copy()
                infos[j]["TimeLimit.truncated"] = trunc_j
                # what SB3's Monitor reports (rollout/ep_rew_mean): the env's own reward, before VecNormalize
                infos[j]["episode"] = {"r": float(self.returns[j] + rewards[j]), "l": int(self.lengths[j] + 1),
                                       "t": round(time.perf_counter() - self.t0, 6)}  # fmt: skip
                self.returns[j], self.lengths[j] = -rewards[j], -1
                self.raw[j] = self._reset_lane(part, i)
                self.states[j] = 0.0
                policy_module.features(self.feature_params, self.states[j], self.raw[j, 0:4], self.raw[j, 4:8], self.x[j])
            for part in self.parts:
                part._any_done = False
        self.env_seconds += time.perf_counter() - t0
        self.returns += rewards
        self.lengths += 1
        return (self.x / self.obs_scale).astype(np.float32), rewards.astype(np.float32), dones, infos

    def close(self):
        for part in self.parts:
            part.close()

    def get_attr(self, name, indices=None):
        return [getattr(self, name, None)] * self._n(indices)

    def set_attr(self, name, value, indices=None):
        pass

    def env_method(self, name, *args, indices=None, **kwargs):
        return [None] * self._n(indices)

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * self._n(indices)

    def seed(self, seed=None):
        return [None] * self.num_envs

    def _n(self, indices) -> int:
        if indices is None:
            return self.num_envs
        return 1 if isinstance(indices, int) else len(list(indices))


def vector_rate(args, seconds: float = 3.0) -> tuple[float, float]:
    """(the bare vector envs' own rate, the rate through TwinVecEnv) in env steps / s: the same
    families stepped with the zero action, no agent (after a warm-up, which compiles)."""
    env = TwinVecEnv(args, seed=12345)
    env.reset()
    zero = np.zeros((env.num_envs, env.width))
    rates = []
    for bare, timing in ((True, False), (False, False), (True, True), (False, True)):  # both warmed up first
        steps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < (seconds if timing else 1.0):
            if bare:
                for part in env.parts:
                    part.step(zero[: part.num_envs])
            else:
                env.step_async(zero)
                env.step_wait()
            steps += env.num_envs * (1 if bare else env.hold)
        if timing:
            rates.append(steps / (time.perf_counter() - t0))
    env.close()
    return rates[0], rates[1]


def export(model, args, out: Path, info: dict) -> None:
    """The deterministic policy (mean action) of an SB3 MlpPolicy as the twin's .npz."""
    import torch

    layers = [m for m in model.policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)] + [model.policy.action_net]
    weights = [m.weight.detach().cpu().double().numpy() for m in layers]
    biases = [m.bias.detach().cpu().double().numpy() for m in layers]
    out.parent.mkdir(parents=True, exist_ok=True)
    write_policy(
        out, weights=weights, biases=biases, activation=args.activation, obs_offset=np.zeros(N_FEATURES), obs_scale=OBS_SCALE,
        action=args.action, action_offset=ACTION_OFFSET[args.action], action_scale=np.array(ACTION_SCALE[args.action]) * args.action_gain,
        rate_cutoff_hz=args.rate_cutoff_hz, rate_damping=args.rate_damping, hold_periods=args.hold, info=info,
    )  # fmt: skip


def warm_start(model, args, torch) -> float:
    """Fit the policy network's mean action to the PD law a = clip(-kp x_e - kd x_r, -1, 1) in the scaled
    features (behaviour cloning of a teacher on random features; seeded), before PPO refines it. Returns the
    fit's RMS error (in [-1, 1] action units)."""
    kp, kd = (float(v) for v in args.warm_start.split(","))
    gen = torch.Generator().manual_seed(args.seed)
    net = torch.nn.Sequential(model.policy.mlp_extractor.policy_net, model.policy.action_net)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    for _ in range(args.warm_start_steps):
        x = torch.randn(512, N_FEATURES, generator=gen) * 1.5
        target = torch.clamp(-kp * x[:, :3] - kd * x[:, 3:], -1.0, 1.0)
        loss = torch.mean((net(x) - target) ** 2)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return float(loss.detach()) ** 0.5


def plot_curve(progress_csv: Path, png: Path, title: str, hold: int) -> None:
    """The mean episode return against control periods (SB3's timesteps are decisions of ``hold`` periods)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = np.atleast_1d(np.genfromtxt(progress_csv, delimiter=",", names=True))
    names = rows.dtype.names
    steps = rows["timetotal_timesteps"] * hold
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=110)
    key = "rolloutep_rew_mean" if "rolloutep_rew_mean" in names else None
    if key is not None:
        ax.plot(steps, rows[key], label="mean episode return")
    ax.set_xlabel("env steps (control periods)")
    ax.set_ylabel("episode return")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png)
    plt.close(fig)


def parse(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=ROOT / "scripts" / "policy" / "paper-scenarios.npz")
    p.add_argument("--logdir", type=Path, default=Path("runs") / "policy", help="SB3 logs: CSV, stdout, TensorBoard if installed")
    p.add_argument("--curve", type=Path, default=None, help="training curve PNG")
    p.add_argument("--timesteps", type=int, default=3_000_000)
    p.add_argument("--minutes", type=float, default=18.0, help="stop training after this wall time (the budget)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--envs-per-family", type=int, default=8)
    p.add_argument("--env-threads", type=int, default=1)
    p.add_argument("--episode-s", type=float, default=4.0)
    p.add_argument("--initial-deg", type=float, default=15.0, help="initial roll, pitch, yaw uniform in +/- this")
    p.add_argument("--action", choices=("virtual", "voltage"), default="virtual")
    p.add_argument("--hidden", default="16")
    p.add_argument("--activation", choices=("tanh", "relu"), default="tanh")
    p.add_argument("--error-weight", type=float, default=1.0)
    p.add_argument("--effort-weight", type=float, default=1e-6)
    p.add_argument("--rate-cutoff-hz", type=float, default=10.0)
    p.add_argument("--rate-damping", type=float, default=0.7)
    p.add_argument("--gamma", type=float, default=0.98, help="per decision (hold periods)")
    p.add_argument("--n-steps", type=int, default=8, help="decisions per environment per rollout")
    p.add_argument("--batch-size", type=int, default=160)
    p.add_argument("--epochs", type=int, default=4)
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--clip", type=float, default=0.2, help="PPO's clip range")
    p.add_argument("--log-std", type=float, default=-2.5, help="initial log standard deviation of the actions (in [-1, 1] units)")
    p.add_argument("--action-gain", type=float, default=1.0, help="the action scale of ACTION_SCALE times this")
    p.add_argument("--sde-every", type=int, default=0,
                   help="generalised state-dependent exploration, its noise drawn anew every this many steps (-1: once per rollout; 0: "
                   "plain Gaussian noise per step)")
    p.add_argument("--gae-lambda", type=float, default=0.95)
    p.add_argument("--hold", type=int, default=10, help="control periods per decision: the policy's hold_periods")
    p.add_argument("--rate-seconds", type=float, default=3.0, help="measure the bare vector env's rate this long (0: not)")
    p.add_argument("--no-odd", dest="odd", action="store_false", help="biases in the policy network (default: none, an odd policy)")
    p.add_argument("--warm-start", default="1,1", metavar="KP,KD",
                   help="before PPO, fit the network to the PD law a = clip(-KP x_e - KD x_r) of the scaled features (\"\": none)")
    p.add_argument("--warm-start-steps", type=int, default=1500)
    p.add_argument("--no-progress", action="store_true")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse(argv)
    try:
        import torch
        from stable_baselines3 import PPO
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.logger import configure
        from stable_baselines3.common.vec_env import VecEnv, VecNormalize
    except ImportError as exc:
        print(f"train_policy: needs the learn extra (pip install -e '.[learn]'): {exc}", file=sys.stderr)
        return 2
    torch.set_num_threads(1)  # reproducible, and the env's threads get the other core

    class Vec(TwinVecEnv, VecEnv):
        def __init__(self, args, seed):
            TwinVecEnv.__init__(self, args, seed)
            VecEnv.__init__(self, self.num_envs, self.observation_space, self.action_space)

    class Budget(BaseCallback):
        """Stop at the wall-time budget."""

        def __init__(self, seconds):
            super().__init__()
            self.seconds, self.t0 = seconds, time.perf_counter()

        def _on_step(self) -> bool:
            return time.perf_counter() - self.t0 < self.seconds

    args.logdir.mkdir(parents=True, exist_ok=True)
    bare, adapted = vector_rate(args, args.rate_seconds) if args.rate_seconds > 0 else (math.nan, math.nan)
    env = VecNormalize(Vec(args, seed=args.seed), norm_obs=False, norm_reward=True, gamma=args.gamma)
    formats = ["stdout", "csv"]
    try:
        import tensorboard  # noqa: F401

        formats.append("tensorboard")
    except ImportError:
        pass
    hidden = [int(v) for v in args.hidden.split(",") if v]
    activation = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[args.activation]
    model = PPO(
        "MlpPolicy", env, n_steps=args.n_steps, batch_size=args.batch_size, n_epochs=args.epochs, gamma=args.gamma, gae_lambda=args.gae_lambda,
        learning_rate=args.lr, ent_coef=0.0, clip_range=args.clip, seed=args.seed, device="cpu", verbose=0,
        use_sde=args.sde_every != 0, sde_sample_freq=args.sde_every,
        policy_kwargs=dict(net_arch=dict(pi=hidden, vf=[64, 64]), activation_fn=activation, log_std_init=args.log_std),
    )  # fmt: skip
    if args.odd:
        # the problem is symmetric (the command for -e_v, -rate is minus that for e_v, rate): no biases, so that the
        # policy is odd, and a constant push (an output bias) cannot drift the frame away while the gains are learnt
        for m in [*model.policy.mlp_extractor.policy_net, model.policy.action_net]:
            if isinstance(m, torch.nn.Linear):
                torch.nn.init.zeros_(m.bias)
                m.bias.requires_grad_(False)
    if args.warm_start:
        fit = warm_start(model, args, torch)
        export(model, args, args.logdir / "warm-start.npz", {"warm_start": args.warm_start, "fit_rms": fit})  # before PPO, to compare
    model.set_logger(configure(str(args.logdir), formats))
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.timesteps, callback=Budget(args.minutes * 60.0), progress_bar=not args.no_progress)
    wall = time.perf_counter() - t0
    inside = model.num_timesteps * args.hold / wall  # control periods (env steps) per second; an SB3 step is hold of them
    info = {
        "trained_steps": int(model.num_timesteps) * args.hold, "decisions": int(model.num_timesteps), "hold": args.hold, "wall_s": round(wall, 1), "sb3_steps_per_s": round(inside, 1),
        "vector_env_steps_per_s": round(bare, 1) if math.isfinite(bare) else None,
        "adapter_steps_per_s": round(adapted, 1) if math.isfinite(adapted) else None, "ratio": round(inside / bare, 3) if math.isfinite(bare) else None, "seed": args.seed,
        "families": [name for name, _ in families()], "episode_s": args.episode_s, "initial_deg": args.initial_deg,
        "error_weight": args.error_weight, "effort_weight": args.effort_weight, "gamma": args.gamma, "hidden": hidden,
        "activation": args.activation, "action": args.action, "n_envs": env.num_envs, "reward_normalised": True, "n_steps": args.n_steps,
        "batch_size": args.batch_size, "epochs": args.epochs, "lr": args.lr, "clip": args.clip, "log_std": args.log_std, "action_gain": args.action_gain, "sde_every": args.sde_every,
        "gae_lambda": args.gae_lambda, "odd": args.odd, "warm_start": args.warm_start,
    }  # fmt: skip
    export(model, args, args.out, info)
    model.save(str(args.logdir / "model.zip"))
    if args.curve is not None:
        title = f"PPO on HoverTwin-v0 ({model.num_timesteps * args.hold / 1e6:.2f} M control periods, {wall / 60:.1f} min)"
        plot_curve(args.logdir / "progress.csv", args.curve, title, args.hold)
    env.close()
    print(json.dumps(info))
    return 0


if __name__ == "__main__":
    sys.exit(main())

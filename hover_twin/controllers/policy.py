"""A learned policy: a small MLP (``[policy] weights = "FILE.npz"``, :mod:`.mlp`) run in the compiled core.

Its features, from the measured and the desired quaternion only (as every controller sees them):
the error quaternion e = q_d^-1 (x) q of the paper's law (signed so that e_s >= 0: q and -q are one
attitude), its vector part e_v (3), and a rate estimate of each e_v component from the second-order
filter H(s) = wc^2 s / (s^2 + 2 zeta wc s + wc^2) that Quanser's LQR runs on its angles (cut-off and
damping from the file), discretised by exact ZOH at the control period; as in the LQR, the rate used
at t_k is the filter state before it is fed e_v(t_k). Then x = (features - obs_offset) / obs_scale,
the layers with the file's activation, and the command action_offset + action_scale clip(y, -1, 1):
u (eq. 5, V^2) for ``action = "virtual"`` (eq. 6 makes the voltages), V1..V4 for ``"voltage"``.

``features`` is the one implementation of the features: the training script calls it on the env's
observations, the control here on the core's samples, so the policy trained is the policy run.

The weights are packed into the params array (see P_* below) and the layer activations live in
the state array: a period allocates nothing.
"""

from __future__ import annotations

import math

import numpy as np
from .. import _jit  # noqa: F401  (numba's cache folder, before any cached function)
from numba import njit

from .. import quat
from ..param_checks import ParameterError
from .base import OUTPUT_VIRTUAL, OUTPUT_VOLTAGE, CompiledController, SignalGroup
from .discretize import rate_filter, zoh
from .mlp import ACTIVATIONS, N_FEATURES, PolicyFile, read_policy

KIND = 3
SIGNAL_GROUPS = (
    SignalGroup("error", "Error quaternion vector e_v", ("ev1", "ev2", "ev3")),
    SignalGroup("error_rate", "Filtered rate of e_v", ("ev_rate1", "ev_rate2", "ev_rate3"), "1/s"),
    SignalGroup("action", "Network output (clipped to [-1, 1])", ("a1", "a2", "a3", "a4")),
)

# params header: layers L, activation code, outputs, widest layer, hold periods, the rate filter's ZOH (a11, a12, a21,
# a22, b1, b2), then sizes (L + 1), obs_offset, obs_scale (n_in), action_offset, action_scale (n_out), then per layer
# W (row-major), b
P_LAYERS, P_ACTIVATION, P_OUT, P_WIDEST, P_HOLD, P_ZOH, P_SIZES = 0, 1, 2, 3, 4, 5, 11
# state: started, filter (x1, x2) per e_v component, periods since the network last ran, the held clipped outputs (4),
# then two activation buffers of the widest layer
S_STARTED, S_FILTER, S_SINCE, S_HELD, S_BUF = 0, 1, 7, 8, 12
N_INTERNALS = 10


@njit(cache=True)
def features(params, state, q_meas, q_des, x):
    """The raw features of one period into x[0:6] (e_v, its rate estimate); updates the filter in ``state``."""
    es, e1, e2, e3 = quat.error(q_meas, q_des)
    if es < 0.0:
        e1, e2, e3 = -e1, -e2, -e3
    x[0], x[1], x[2] = e1, e2, e3
    if state[S_STARTED] == 0.0:
        state[S_STARTED] = 1.0
        for i in range(3):  # x1 = e_v, x2 = 0: no rate spike on the first sample
            state[S_FILTER + 2 * i] = x[i]
            state[S_FILTER + 2 * i + 1] = 0.0
    a11, a12, a21, a22 = params[P_ZOH], params[P_ZOH + 1], params[P_ZOH + 2], params[P_ZOH + 3]
    b1, b2 = params[P_ZOH + 4], params[P_ZOH + 5]
    for i in range(3):
        j = S_FILTER + 2 * i
        f1, f2 = state[j], state[j + 1]
        x[3 + i] = f2
        state[j] = a11 * f1 + a12 * f2 + b1 * x[i]
        state[j + 1] = a21 * f1 + a22 * f2 + b2 * x[i]


@njit(cache=True)
def network(params, x, buf, n_buf, out):
    """The MLP of ``params`` on raw features x into out[0:n_out], each clipped to [-1, 1]; ``buf`` holds
    two scratch vectors of ``n_buf`` (the widest layer)."""
    n_layers = int(params[P_LAYERS])
    relu = params[P_ACTIVATION] == 1.0
    n_in = int(params[P_SIZES])
    n_out = int(params[P_SIZES + n_layers])
    at = P_SIZES + n_layers + 1
    for i in range(n_in):  # (x - offset) / scale into the first buffer
        buf[i] = (x[i] - params[at + i]) / params[at + n_in + i]
    at += 2 * n_in + 2 * n_out
    src = 0
    for layer in range(n_layers):
        width_in = int(params[P_SIZES + layer])
        width_out = int(params[P_SIZES + layer + 1])
        dst = n_buf - src  # the other buffer
        b_at = at + width_out * width_in
        last = layer == n_layers - 1
        for o in range(width_out):
            acc = params[b_at + o]
            row = at + o * width_in
            for i in range(width_in):
                acc += params[row + i] * buf[src + i]
            if not last:
                acc = (acc if acc > 0.0 else 0.0) if relu else math.tanh(acc)
            buf[dst + o] = acc
        at = b_at + width_out
        src = dst
    for o in range(n_out):
        y = buf[src + o]
        out[o] = 1.0 if y > 1.0 else (-1.0 if y < -1.0 else y)


@njit(cache=True)
def control(params, state, q_meas, q_des, cmd, internals):
    """One period: cmd[0:3] = u (virtual) or cmd[0:4] = V1..V4 (voltage); internals e_v, its rate, the clipped outputs."""
    first = state[S_STARTED] == 0.0
    features(params, state, q_meas, q_des, internals)
    n_layers = int(params[P_LAYERS])
    n_in = int(params[P_SIZES])
    n_out = int(params[P_OUT])
    held = state[S_HELD : S_HELD + n_out]
    if first or state[S_SINCE] + 1.0 >= params[P_HOLD]:  # the network's period (every one with hold 1)
        n_buf = int(params[P_WIDEST])
        network(params, internals[0:6], state[S_BUF : S_BUF + 2 * n_buf], n_buf, held)
        state[S_SINCE] = 0.0
    else:
        state[S_SINCE] += 1.0
    internals[9] = 0.0
    at = P_SIZES + n_layers + 1 + 2 * n_in
    for o in range(n_out):
        internals[6 + o] = held[o]
        cmd[o] = params[at + o] + params[at + n_out + o] * held[o]


def feature_params(rate_cutoff_hz: float, rate_damping: float, control_dt: float) -> np.ndarray:
    """The head of a params array that :func:`features` reads (the rate filter), for training on an env."""
    ad, bd = zoh(*rate_filter(rate_cutoff_hz, rate_damping), control_dt)
    head = np.zeros(P_SIZES)
    head[P_ZOH : P_ZOH + 4] = ad.ravel()
    head[P_ZOH + 4 : P_ZOH + 6] = bd
    return head


def pack(policy: PolicyFile, control_dt: float) -> np.ndarray:
    """The params array of ``policy`` at the control period ``control_dt``."""
    head = feature_params(policy.rate_cutoff_hz, policy.rate_damping, control_dt)
    sizes = policy.sizes
    head[:P_ZOH] = [len(sizes) - 1, ACTIVATIONS.index(policy.activation), sizes[-1], max(sizes), policy.hold_periods]
    header = head.tolist()
    parts = [np.array(header, dtype=np.float64), np.array(sizes, dtype=np.float64), policy.obs_offset, policy.obs_scale,
             policy.action_offset, policy.action_scale]  # fmt: skip
    for w, b in zip(policy.weights, policy.biases):
        parts += [w.ravel(), b]
    params = np.concatenate(parts)
    assert params.size == P_SIZES + len(sizes) + 2 * sizes[0] + 2 * sizes[-1] + sum(
        w.size + b.size for w, b in zip(policy.weights, policy.biases)
    )
    return params


class PolicyController(CompiledController):
    """A learned MLP policy of a checked policy file at the control period ``control_dt``."""

    name = "policy"
    kind = KIND
    internal_names = ("ev1", "ev2", "ev3", "ev_rate1", "ev_rate2", "ev_rate3", "a1", "a2", "a3", "a4")

    def __init__(self, policy: PolicyFile, control_dt: float):
        if not (isinstance(control_dt, (int, float)) and math.isfinite(control_dt) and control_dt > 0):
            raise ParameterError("rates.control_hz", f"control period must be a finite number > 0, got {control_dt!r}")
        self.policy = policy
        self.control_dt = float(control_dt)
        self.output = OUTPUT_VIRTUAL if policy.action == "virtual" else OUTPUT_VOLTAGE
        self.params = pack(policy, self.control_dt)
        self.reset()

    def initial_state(self) -> np.ndarray:
        return np.zeros(S_BUF + 2 * max(self.policy.sizes))


assert len(PolicyController.internal_names) == N_INTERNALS and N_FEATURES == 6


def policy_file(config) -> PolicyFile:
    """The config's checked policy file; a run of the policy controller needs one."""
    weights = config.policy.weights
    if not weights:
        raise ParameterError("policy.weights", 'the policy controller needs [policy] weights = "FILE.npz" (scripts/train_policy.py writes one)')
    return read_policy(weights)


def make(config) -> PolicyController:
    return PolicyController(policy_file(config), config.rates.control_dt)


def label(config) -> str:
    p = policy_file(config)
    return f"learned MLP {'x'.join(str(s) for s in p.sizes)} {p.activation}, {p.action} action, {p.path}"


def recorded_parameters(config) -> tuple[list[str], dict]:
    """(markdown lines, flat values) of this controller's parameters for a run's recording."""
    p = policy_file(config)
    lines = [
        f"- controller: learned MLP policy {p.path} (sha256 {p.sha256[:16]}), layers {list(p.sizes)}, {p.activation}, "
        f"{p.action} action, run every {p.hold_periods} control period(s)",
        f"- features: e_v and its rate (filter w_c = 2 pi {p.rate_cutoff_hz:g} rad/s, zeta = {p.rate_damping:g}); "
        f"obs_scale {[float(v) for v in p.obs_scale]}; action_scale {[float(v) for v in p.action_scale]}",
    ]
    flat = {
        "weights": p.path, "sha256": p.sha256, "sizes": list(p.sizes), "activation": p.activation, "action": p.action,
        "obs_offset": p.obs_offset.tolist(), "obs_scale": p.obs_scale.tolist(), "action_offset": p.action_offset.tolist(),
        "action_scale": p.action_scale.tolist(), "rate_cutoff_hz": p.rate_cutoff_hz, "rate_damping": p.rate_damping, "hold_periods": p.hold_periods,
    }  # fmt: skip
    return lines, flat


def bias_voltage(config) -> float:
    """Virtual action: eq. (6)'s V_b at u = 0; voltage action: the file's offset, the voltages at zero network output (their mean)."""
    p = policy_file(config)
    if p.action == "virtual":
        return config.actuator.bias_voltage
    return float(np.mean(p.action_offset))


@njit(cache=True)
def features_batch(params, states, q_meas, q_des, x):
    """:func:`features` of many runs at once (row i: its state, samples and features), for training on a vector env."""
    for i in range(x.shape[0]):
        features(params, states[i], q_meas[i], q_des[i], x[i])

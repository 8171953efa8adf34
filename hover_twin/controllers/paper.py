"""The paper's output-feedback law: filters (17)-(19), u = B_hat^-1 k e_f (30)-(31).

The filters run in discrete time by exact ZOH over the control period, driven by e_v of the
current measurement; e_f is formed from the state before the update, so u at t_k uses
measurements up to t_k only.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from .. import _jit  # noqa: F401  (numba's cache folder, before any cached function)
from numba import njit

from .. import quat
from .paper_params import EstimateParams, Gains, input_gain_mismatch
from .base import OUTPUT_VIRTUAL, CompiledController, SignalGroup
from .discretize import zoh

KIND = 0
# what a recording of a run shows of this controller: (key, title, signal names, unit)
SIGNAL_GROUPS = (
    SignalGroup("p", "Filter state p", ("p1", "p2", "p3")),
    SignalGroup("eta", "Filter state eta", ("eta1", "eta2", "eta3")),
    SignalGroup("e_f", "Filtered error e_f", ("ef1", "ef2", "ef3"), series=("e_f1", "e_f2", "e_f3")),
)
# params: law gain B_hat^-1 k (3), error gain 2 (k + alpha) (3), per axis ZOH (a11, a12, a21, a22, b1, b2) (18), bumpless
P_GAIN, P_ERR, P_ZOH, P_BUMPLESS, N_PARAMS = 0, 3, 6, 24, 25
# state: started, p (3), eta (3)
S_STARTED, S_P, S_ETA, N_STATE = 0, 1, 4, 7


def filter_matrices(k: float, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous filter (17)-(18) for one axis: d/dt [p, eta] = A [p, eta] + b e_v."""
    a = np.array([[-(k + 2 * alpha), -1.0], [1.0, -alpha]])
    b = np.array([2 * (k + alpha) ** 2 + 1.0, -2 * (k + alpha)])
    return a, b


@lru_cache(maxsize=256)
def _zoh_filter(k: float, alpha: float, dt: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    ad, bd = zoh(*filter_matrices(k, alpha), dt)
    return tuple(ad.ravel().tolist()), tuple(bd.tolist())


def zoh_filter(k: float, alpha: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: x+ = Ad x + Bd e_v with e_v held over dt (computed
    once per gains and period: a sweep builds a controller per run)."""
    ad, bd = _zoh_filter(float(k), float(alpha), float(dt))
    return np.array(ad).reshape(2, 2), np.array(bd)


@njit(cache=True)
def control(params, state, q_meas, q_des, cmd, internals):
    """One period: cmd[0:3] = u; internals = e_v (3), e_s, p (3), eta (3), e_f (3) before the update."""
    es, e1, e2, e3 = quat.error(q_meas, q_des)  # e = q_d^-1 (x) q
    if state[S_STARTED] == 0.0:
        state[S_STARTED] = 1.0
        if params[P_BUMPLESS] != 0.0:
            state[S_P] = params[P_ERR] * e1
            state[S_P + 1] = params[P_ERR + 1] * e2
            state[S_P + 2] = params[P_ERR + 2] * e3
    internals[0] = e1
    internals[1] = e2
    internals[2] = e3
    internals[3] = es
    for i in range(3):
        e = internals[i]
        p = state[S_P + i]
        h = state[S_ETA + i]
        f = p - params[P_ERR + i] * e
        z = P_ZOH + 6 * i
        state[S_P + i] = params[z] * p + params[z + 1] * h + params[z + 4] * e
        state[S_ETA + i] = params[z + 2] * p + params[z + 3] * h + params[z + 5] * e
        cmd[i] = params[P_GAIN + i] * f
        internals[4 + i] = p
        internals[7 + i] = h
        internals[10 + i] = f


class PaperController(CompiledController):
    """The paper's controller for given gains, estimates B_hat and control period."""

    name = "paper"
    kind = KIND
    output = OUTPUT_VIRTUAL
    internal_names = (
        "ev_meas1", "ev_meas2", "ev_meas3", "es_meas",
        "p1", "p2", "p3",
        "eta1", "eta2", "eta3",
        "ef1", "ef2", "ef3",
    )  # fmt: skip

    def __init__(self, gains: Gains, estimates: EstimateParams, control_dt: float):
        self.gains = gains
        self.estimates = estimates
        self.control_dt = control_dt
        b_hat = estimates.input_gain
        self.law_gain = tuple(k / bh for k, bh in zip(gains.k, b_hat))  # B_hat^-1 k (diagonal): u = law_gain e_f
        self.error_gain = tuple(2.0 * (k + a) for k, a in zip(gains.k, gains.alpha))  # e_f = p - error_gain e_v
        mats = [zoh_filter(k, a, control_dt) for k, a in zip(gains.k, gains.alpha)]
        self.zoh = tuple(
            (float(ad[0, 0]), float(ad[0, 1]), float(ad[1, 0]), float(ad[1, 1]), float(bd[0]), float(bd[1])) for ad, bd in mats
        )
        self.bumpless = gains.filter_init == "bumpless"
        self.params = np.array([*self.law_gain, *self.error_gain, *(v for axis in self.zoh for v in axis), float(self.bumpless)])
        assert self.params.size == N_PARAMS
        self.reset()

    def initial_state(self) -> np.ndarray:
        return np.zeros(N_STATE)


def make(config) -> PaperController:
    return PaperController(config.gains, config.estimates, config.rates.control_dt)


def label(config) -> str:
    return "quaternion output feedback, eqs. 17-19 and 30-31"


def recorded_parameters(config) -> tuple[list[str], dict]:
    """(markdown lines, flat values) of this controller's parameters for a run's recording."""
    e, g, a = config.estimates, config.gains, config.actuator
    diag = lambda v: "diag(" + ", ".join(f"{x:.5g}" for x in v) + ")"  # noqa: E731
    lines = [
        f"- controller: the paper's law (eqs. 17-19, 30-31), gains alpha = {tuple(g.alpha)}, k = {tuple(g.k)}, filter init {g.filter_init}",
        f"- B_hat = {diag(e.input_gain)} N m/V^2 (b_hat {e.thrust_coef:.6g}, d_hat {e.drag_coef:.6g}, Kv_hat {e.voltage_const:.6g}, l_hat {e.arm_length:.6g})",
        f"- **Lambda = B B_hat^-1 = {diag(input_gain_mismatch(config))}**",
        f"- V_b = {a.bias_voltage:g} V (eq. 6)",
    ]
    flat = {
        "b_hat": e.thrust_coef, "d_hat": e.drag_coef, "Kv_hat": e.voltage_const, "l_hat": e.arm_length,
        "B_hat_diag": list(e.input_gain), "Lambda_diag": list(input_gain_mismatch(config)),
        "alpha": list(g.alpha), "k": list(g.k), "V_b": a.bias_voltage,
    }  # fmt: skip
    return lines, flat


def bias_voltage(config) -> float:
    """The voltage every motor holds at zero command (eq. 6's V_b)."""
    return config.actuator.bias_voltage

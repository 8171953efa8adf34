"""Quanser's own LQR for the 3 DOF Hover (setup_lab_hover.m, 2010), on the twin.

Quanser's design: the linear model of the rig with F = Kf V per motor (motors front, back, left,
right), state x = [yaw, pitch, roll, yaw rate, pitch rate, roll rate], K = R^-1 B^T P from the
continuous Riccati equation, V = V_bias + K (x_d - x) with x_d = [yaw_d, pitch_d, roll_d, 0, 0, 0],
the reference angles through Quanser's command rate limit (60 deg/s; ``lqr.command_rate_limit_deg_s``).
The measured angles are the Z-Y-X Euler (gimbal) angles of the measured quaternion, the rates come
from Quanser's second-order filter H(s) = wc^2 s / (s^2 + 2 zeta wc s + wc^2) on each angle.

Quanser's names on the twin (CONVENTIONS.md rotor table; thrust at +x pitches the twin negative):
front = rotor 3 (-l, 0, 0), back = rotor 1 (+l, 0, 0), left = rotor 2 (0, -l, 0), right = rotor 4
(0, +l, 0): with the back motor on +x_B and z_B up, +y_B points to the rig's right. Pitch and roll are
the twin's (positive roll raises the right motor), Quanser's yaw is minus the twin's (the hardware's
yaw encoder counts the other way). A real rig's log proves it: the controller fed the logged angles
gives the logged voltages of sample_data_Vl on rotor 2 and of sample_data_Vr on rotor 4 to 0.1-0.2 V
RMS, and 4.4 V RMS the other way round (docs/real-rig.md). The compiled control
works in the twin's coordinates: K_twin = K_quanser[MOTOR_OF_ROTOR, :] diag(STATE_SIGN), so its rows
are rotors 1..4.

Rate-estimate timing: the rate used at t_k is the filter state before it is fed theta_k, i.e. the
exact ZOH equivalent of the continuous filter driven by the sample-and-held angle (its output has
no direct feedthrough), as in paper.py. It uses measurements up to t_(k-1); the filter's own group
delay (2 zeta / wc = 9.5 ms at 20 Hz) dwarfs that 2 ms.
"""

from __future__ import annotations

import functools
import math
import numpy as np
from scipy.linalg import schur

from .. import _jit  # noqa: F401  (numba's cache folder, before any cached function)
from numba import njit

from ..param_checks import ParameterError
from .lqr_params import LqrParams
from ..quat import to_euler
from .base import OUTPUT_VOLTAGE, CompiledController, SignalGroup
from . import discretize
from .discretize import zoh

KIND = 1

MOTORS = ("front", "back", "left", "right")  # Quanser's column order of B
MOTOR_OF_ROTOR = (1, 2, 0, 3)  # twin rotor i (0-based) is Quanser motor MOTOR_OF_ROTOR[i]: back, left, front, right
ROTOR_OF_MOTOR = (2, 0, 1, 3)  # Quanser motor m is twin rotor ROTOR_OF_MOTOR[m] (0-based): 3, 1, 2, 4
AXIS_SIGN = (-1.0, 1.0, 1.0)  # twin angle = AXIS_SIGN * Quanser angle, axes (yaw, pitch, roll)
STATE_SIGN = AXIS_SIGN + AXIS_SIGN  # the same for the rates

# params: K_twin (4x6 row-major, V/rad and V s/rad), V_bias (V), rate filter ZOH (a11, a12, a21, a22, b1, b2),
# the reference's largest change in one period (rad; inf: no limit)
P_K, P_VBIAS, P_ZOH, P_REF_STEP, N_PARAMS = 0, 24, 25, 31, 32
# state: started, previous unwrapped yaw measured and desired (twin, rad), filter (x1, x2) per axis yaw, pitch, roll,
# the rate-limited reference yaw, pitch, roll (rad)
S_STARTED, S_YAW, S_YAW_DES, S_FILTER, S_REF, N_STATE = 0, 1, 2, 3, 9, 12

TWO_PI = 2.0 * math.pi
# what a recording of a run shows of this controller
SIGNAL_GROUPS = (
    SignalGroup("angles", "Measured angles yaw, pitch, roll", ("yaw_meas_rad", "pitch_meas_rad", "roll_meas_rad"), "rad"),
    SignalGroup("rates", "Filtered rates (Quanser's filter)", ("yaw_rate_est_rad_s", "pitch_rate_est_rad_s", "roll_rate_est_rad_s"), "rad/s"),
    SignalGroup("reference", "Rate-limited reference", ("yaw_des_rad", "pitch_des_rad", "roll_des_rad"), "rad"),
)


def linear_model(lqr: LqrParams) -> tuple[np.ndarray, np.ndarray]:
    """(A 6x6, B 6x4) in Quanser's coordinates: state [yaw, pitch, roll, rates], motors front, back, left, right."""
    jy, jp, jr = lqr.inertia
    lkf, kt = lqr.arm_length * lqr.kf, lqr.kt
    a = np.zeros((6, 6))
    a[:3, 3:] = np.eye(3)
    b = np.zeros((6, 4))
    b[3] = np.array([-kt, -kt, kt, kt]) / jy
    b[4] = np.array([lkf, -lkf, 0.0, 0.0]) / jp
    b[5] = np.array([0.0, 0.0, -lkf, lkf]) / jr  # the right motor raises the roll
    return a, b


def twin_input_matrix(lqr: LqrParams) -> np.ndarray:
    """B (6x4) in the twin's coordinates: state [yaw, pitch, roll, rates] of the twin, columns rotors 1..4."""
    _, b = linear_model(lqr)
    return np.diag(STATE_SIGN) @ b[:, list(MOTOR_OF_ROTOR)]


STATE_NAMES = ("yaw", "pitch", "roll", "yaw rate", "pitch rate", "roll rate")  # Quanser's state order


def _null_space(m: np.ndarray) -> np.ndarray:
    """Rows spanning the right null space of m (numerical rank by the usual SVD tolerance)."""
    _, s, vh = np.linalg.svd(m)
    rank = int(np.sum(s > max(m.shape) * np.finfo(float).eps * max(1.0, s[0])))
    return vh[rank:]


def _modes(null: np.ndarray) -> str:
    """The states the null vectors of a PBH test move, by name."""
    v = np.abs(null).max(axis=0)
    return ", ".join(STATE_NAMES[i] for i in np.flatnonzero(v > 0.1 * v.max()))


def check_design(a: np.ndarray, b: np.ndarray, q: np.ndarray) -> None:
    """Refuse weights without a stabilising Riccati solution: Q must be positive semi-definite,
    (A, B) stabilisable and (A, Q^1/2) detectable, checked by the Popov-Belevitch-Hautus test at
    every eigenvalue lambda of A with Re(lambda) >= 0: rank [A - lambda I, B] = n and
    rank [A - lambda I; Q^1/2] = n. One ParameterError naming ``lqr.q_diag`` otherwise."""
    n = a.shape[0]
    w, v = np.linalg.eigh(0.5 * (q + q.T))
    if w.min() < -1e-12 * max(1.0, abs(w).max()):
        raise ParameterError("lqr.q_diag", f"Q is not positive semi-definite (eigenvalue {w.min():g})")
    q_half = v @ np.diag(np.sqrt(np.clip(w, 0.0, None))) @ v.T
    # the eigenvalues of a defective A (here all 0, in Jordan blocks) come out up to ~sqrt(eps) off
    tol = math.sqrt(np.finfo(float).eps) * max(1.0, np.linalg.norm(a, 1))
    for lam in np.linalg.eigvals(a):
        if lam.real < -tol:
            continue
        shifted = a - lam * np.eye(n)
        # rank [A - lambda I, B] < n: a left null vector, the right null space of the conjugate transpose
        unreachable = _null_space(np.hstack([shifted, b]).conj().T)
        if len(unreachable):
            # no weight can fix this: the model constants (kf, kt, arm_length, ...) leave a mode unreachable
            raise ParameterError(
                "lqr.q_diag",
                f"no stabilising LQR for this model: (A, B) is not stabilisable, the motors cannot move "
                f"the mode at lambda = {lam.real + 0.0:g} ({_modes(unreachable)}); check kf, kt, arm_length",
            )
        unseen = _null_space(np.vstack([shifted, q_half]))
        if len(unseen):
            raise ParameterError(
                "lqr.q_diag",
                f"(A, Q^1/2) is not detectable: Q gives no weight to the mode at lambda = {lam.real + 0.0:g} "
                f"({_modes(unseen)}); each angle needs a weight > 0",
            )


@functools.lru_cache(maxsize=32)
def _solution(lqr: LqrParams) -> tuple[np.ndarray, np.ndarray]:
    # Laub's method: P from the ordered real Schur form of the Hamiltonian; valid for Q >= 0 with
    # (A, B) stabilisable and (A, Q^1/2) detectable (then the Hamiltonian has no imaginary
    # eigenvalue and exactly n stable ones). Not scipy.linalg.solve_continuous_are: it leaves
    # OpenBLAS worker threads spinning for 0.1 s (as discretize.py notes for expm); the ordered
    # Schur form here does not.
    a, b = linear_model(lqr)
    r_inv = np.diag(1.0 / np.array(lqr.r_diag))
    q = np.diag(lqr.q_diag)
    check_design(a, b, q)
    h = np.block([[a, -b @ r_inv @ b.T], [-q, -a.T]])
    try:
        _, u, n_stable = schur(h, output="real", sort="lhp")
    except np.linalg.LinAlgError as exc:  # weights so extreme that the ordering fails numerically
        raise ParameterError("lqr.q_diag", f"no Riccati solution for these weights ({exc})") from None
    if n_stable != 6:
        raise ParameterError("lqr.q_diag", f"no stabilising Riccati solution ({n_stable} of 12 Hamiltonian eigenvalues stable)")
    u11, u21 = u[:6, :6], u[6:, :6]
    p = np.linalg.solve(u11.T, u21.T).T  # P = U21 U11^-1
    p = 0.5 * (p + p.T)
    k = r_inv @ b.T @ p
    p.flags.writeable = False  # cached and shared
    k.flags.writeable = False
    return p, k


def riccati_solution(lqr: LqrParams) -> np.ndarray:
    """P (6x6), the stabilising solution of A^T P + P A - P B R^-1 B^T P + Q = 0 (Quanser's coordinates). Read-only."""
    return _solution(lqr)[0]


def gain_matrix(lqr: LqrParams) -> np.ndarray:
    """K (4x6) in Quanser's coordinates, V per rad and V per rad/s: V = V_bias + K (x_d - x). Read-only."""
    return _solution(lqr)[1]


def twin_gain_matrix(lqr: LqrParams) -> np.ndarray:
    """K (4x6) in the twin's coordinates: rows rotors 1..4, columns the twin's [yaw, pitch, roll, rates]."""
    return gain_matrix(lqr)[list(MOTOR_OF_ROTOR), :] @ np.diag(STATE_SIGN)


def closed_loop_poles(lqr: LqrParams) -> np.ndarray:
    a, b = linear_model(lqr)
    return np.linalg.eigvals(a - b @ gain_matrix(lqr))


def rate_filter(lqr: LqrParams) -> tuple[np.ndarray, np.ndarray]:
    """Continuous H(s) = wc^2 s / (s^2 + 2 zeta wc s + wc^2) as x' = a x + b theta, rate estimate x2."""
    return discretize.rate_filter(lqr.filter_cutoff_hz, lqr.filter_damping)


@njit(cache=True)
def _wrap(angle):
    """angle into [-pi, pi)."""
    return angle - TWO_PI * math.floor((angle + math.pi) / TWO_PI)


@njit(cache=True)
def _rate_limited(previous, target, max_step):
    """``target``, or the nearest value within ``max_step`` of ``previous`` (Simulink's Rate Limiter:
    ``target`` itself, to the bit, whenever the limit does not act)."""
    if target - previous > max_step:
        return previous + max_step
    if previous - target > max_step:
        return previous - max_step
    return target


@njit(cache=True)
def control(params, state, q_meas, q_des, cmd, internals):
    """One period: cmd[0:4] = V1..V4 (twin rotors, before any limit); internals as LqrController.internal_names."""
    roll, pitch, yaw = to_euler(q_meas[0], q_meas[1], q_meas[2], q_meas[3])
    roll_d, pitch_d, yaw_d = to_euler(q_des[0], q_des[1], q_des[2], q_des[3])
    first = state[S_STARTED] == 0.0
    if first:
        state[S_STARTED] = 1.0
        # the desired yaw is only known modulo 2 pi: start on the branch nearest the measured yaw
        yaw_d = yaw + _wrap(yaw_d - yaw)
        state[S_FILTER + 0] = yaw  # x1 = angle, x2 = 0: no rate spike on the first sample
        state[S_FILTER + 2] = pitch
        state[S_FILTER + 4] = roll
        state[S_FILTER + 1] = 0.0
        state[S_FILTER + 3] = 0.0
        state[S_FILTER + 5] = 0.0
    else:
        # the Euler yaw wraps at +/-pi; the test bed's yaw encoder does not
        yaw = state[S_YAW] + _wrap(yaw - state[S_YAW])
        yaw_d = state[S_YAW_DES] + _wrap(yaw_d - state[S_YAW_DES])
    state[S_YAW] = yaw
    state[S_YAW_DES] = yaw_d
    # Quanser's command rate limit on the reference; it starts where the reference starts
    if not first:
        max_step = params[P_REF_STEP]
        yaw_d = _rate_limited(state[S_REF], yaw_d, max_step)
        pitch_d = _rate_limited(state[S_REF + 1], pitch_d, max_step)
        roll_d = _rate_limited(state[S_REF + 2], roll_d, max_step)
    state[S_REF], state[S_REF + 1], state[S_REF + 2] = yaw_d, pitch_d, roll_d

    # rates from the filter state before this sample (see the module docstring)
    yaw_rate = state[S_FILTER + 1]
    pitch_rate = state[S_FILTER + 3]
    roll_rate = state[S_FILTER + 5]
    a11, a12, a21, a22 = params[P_ZOH], params[P_ZOH + 1], params[P_ZOH + 2], params[P_ZOH + 3]
    b1, b2 = params[P_ZOH + 4], params[P_ZOH + 5]
    for i in range(3):
        theta = yaw if i == 0 else (pitch if i == 1 else roll)
        j = S_FILTER + 2 * i
        x1, x2 = state[j], state[j + 1]
        state[j] = a11 * x1 + a12 * x2 + b1 * theta
        state[j + 1] = a21 * x1 + a22 * x2 + b2 * theta

    # x_d - x in the twin's coordinates; Quanser's desired rates are zero
    e0, e1, e2 = yaw_d - yaw, pitch_d - pitch, roll_d - roll
    e3, e4, e5 = -yaw_rate, -pitch_rate, -roll_rate
    v_bias = params[P_VBIAS]
    for r in range(4):
        k = P_K + 6 * r
        cmd[r] = v_bias + (
            params[k] * e0 + params[k + 1] * e1 + params[k + 2] * e2 + params[k + 3] * e3 + params[k + 4] * e4 + params[k + 5] * e5
        )

    internals[0] = yaw
    internals[1] = pitch
    internals[2] = roll
    internals[3] = yaw_rate
    internals[4] = pitch_rate
    internals[5] = roll_rate
    internals[6] = yaw_d
    internals[7] = pitch_d
    internals[8] = roll_d


class LqrController(CompiledController):
    """Quanser's LQR with its rate filter discretised at the control period; commands motor voltages."""

    name = "lqr"
    kind = KIND
    output = OUTPUT_VOLTAGE
    # twin's Z-Y-X Euler angles (yaw unwrapped), the filter's rate estimates of them, the reference
    internal_names = (
        "yaw_meas_rad", "pitch_meas_rad", "roll_meas_rad",
        "yaw_rate_est_rad_s", "pitch_rate_est_rad_s", "roll_rate_est_rad_s",
        "yaw_des_rad", "pitch_des_rad", "roll_des_rad",
    )  # fmt: skip

    def __init__(self, lqr: LqrParams, control_dt: float):
        if not (isinstance(control_dt, (int, float)) and math.isfinite(control_dt) and control_dt > 0):
            raise ParameterError("rates.control_hz", f"control period must be a finite number > 0, got {control_dt!r}")
        self.lqr = lqr
        self.control_dt = float(control_dt)
        self.gain = twin_gain_matrix(lqr)  # 4x6, twin coordinates
        self.filter_ad, self.filter_bd = zoh(*rate_filter(lqr), self.control_dt)
        ref_step = math.radians(lqr.command_rate_limit_deg_s) * self.control_dt
        self.params = np.concatenate([self.gain.ravel(), [lqr.bias_voltage], self.filter_ad.ravel(), self.filter_bd, [ref_step]])
        assert self.params.size == N_PARAMS
        self.reset()

    def initial_state(self) -> np.ndarray:
        return np.zeros(N_STATE)


def make(config) -> LqrController:
    return LqrController(config.lqr, config.rates.control_dt)


def label(config) -> str:
    return f"Quanser's LQR, V_bias {config.lqr.bias_voltage:g} V"


def recorded_parameters(config) -> tuple[list[str], dict]:
    """(markdown lines, flat values) of this controller's parameters for a run's recording."""
    lqr = config.lqr
    k = twin_gain_matrix(lqr)
    lines = [
        f"- controller: Quanser's LQR, Q = diag{tuple(lqr.q_diag)}, R = diag{tuple(lqr.r_diag)}, V_bias = {lqr.bias_voltage:g} V",
        f"- rate filter: w_c = 2 pi {lqr.filter_cutoff_hz:g} rad/s, zeta = {lqr.filter_damping:g}; "
        f"command rate limit {lqr.command_rate_limit_deg_s:g} deg/s",
        "- K (rotors 1..4; columns yaw, pitch, roll, then rates, the twin's signs):",
        "",
        "| rotor | yaw | pitch | roll | yaw rate | pitch rate | roll rate |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [f"| {i + 1} | " + " | ".join(f"{v if abs(v) > 1e-9 else 0.0:.4g}" for v in row) + " |" for i, row in enumerate(k)]
    flat = {
        "K": [float(v) for v in k.ravel()], "Q_diag": list(lqr.q_diag), "R_diag": list(lqr.r_diag),
        "V_bias": lqr.bias_voltage, "filter_cutoff_hz": lqr.filter_cutoff_hz, "filter_damping": lqr.filter_damping,
        "command_rate_limit_deg_s": lqr.command_rate_limit_deg_s,
    }  # fmt: skip
    return lines, flat


def bias_voltage(config) -> float:
    """The voltage every motor holds at zero error (V_bias)."""
    return config.lqr.bias_voltage

"""The twin against an independent reference simulation of the paper's ideal closed loop.

The reference below uses neither MuJoCo nor hover_twin's quat, sensor, controller or actuator
modules; it takes only the numbers from ``hover_twin.params``. It is written from the paper and
CONVENTIONS.md:

- plant: Euler's equation (1) with the torque of eq. (2) (J_r = 0 in the ideal configuration, so no
  chi term), built here from the rotor table of CONVENTIONS.md (r_i x F_i plus the drag torques),
  and the kinematics (7)-(8); integrated with scipy's DOP853 at rtol 1e-10, atol 1e-12, one
  solve_ivp call per control period with the voltages held (zero-order hold);
- controller: e = q_d^-1 (x) q, filters (17)-(18) discretised by exact ZOH (scipy.linalg.expm of the
  augmented 6-state system), e_f (19) from the filter state before the update, law (30)-(31);
- actuator: eq. (6) with V_b = 2 V, V_max = inf;
- reference trajectory: eq. (46) on the tracked axis, Z-Y-X Euler angles composed as
  q_z(yaw) (x) q_y(pitch) (x) q_x(roll) with the Hamilton product.

Timing as in the twin: at t_k = k / control_hz the controller reads q(t_k), forms u_k, and u_k (as
voltages) is held over [t_k, t_k+1); row k of both runs is the state at t_k.

Sign of the quaternion: the reference integrates q continuously from q(0) with w > 0 and never
flips it (e_s stays > 0 in these runs, which a test checks); the comparison metric
2 acos(|<q_ref, q_twin>|) ignores the sign anyway. It is evaluated as
2 atan2(|vec(q_ref^-1 (x) q_twin)|, |scalar(...)|), the same angle without acos's loss of precision
near 1.

Measured on the default rates (physics 1 kHz, control 500 Hz), see the bounds below: the twin
stays within 0.030 deg of the reference over 20 s. The whole difference is MuJoCo's first-order
(implicitfast, i.e. semi-implicit Euler) integration error: it halves exactly when physics_hz
doubles, and a Richardson extrapolation of the 1 kHz and 2 kHz runs agrees with the reference to
1e-4 deg. The controller and voltage map of the twin, replayed on the twin's own trajectory, agree
with the reference ones to rounding.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from hover_twin.params import RateParams, RunConfig, ScenarioParams
from hover_twin.core.simulation import simulate

BOUND_DEG = 0.05  # attitude error angle between reference and twin over the whole run
AXIS_NAMES = ("roll", "pitch", "yaw")


# ---------------------------------------------------------------------------------------------
# Quaternion helpers (wxyz, Hamilton product), written here on purpose
# ---------------------------------------------------------------------------------------------


def qmul(a, b):
    """Hamilton product a (x) b of (w, x, y, z) quaternions, from s = a_s b_s - a_v.b_v, v = a_s b_v + b_s a_v + a_v x b_v."""
    a_s, a_v = a[0], np.asarray(a[1:], dtype=float)
    b_s, b_v = b[0], np.asarray(b[1:], dtype=float)
    s = a_s * b_s - a_v @ b_v
    v = a_s * b_v + b_s * a_v + np.cross(a_v, b_v)
    return np.array([s, *v])


def qconj(q):
    return np.array([q[0], -q[1], -q[2], -q[3]])


def axis_quat(axis: int, angle: float):
    """Rotation by ``angle`` about body axis 0 = x, 1 = y, 2 = z."""
    q = np.zeros(4)
    q[0] = math.cos(0.5 * angle)
    q[1 + axis] = math.sin(0.5 * angle)
    return q


def euler_to_quat(roll: float, pitch: float, yaw: float):
    """Intrinsic Z-Y-X: q = q_z(yaw) (x) q_y(pitch) (x) q_x(roll)."""
    return qmul(qmul(axis_quat(2, yaw), axis_quat(1, pitch)), axis_quat(0, roll))


def quat_to_euler(q):
    """(roll, pitch, yaw) of a unit quaternion via the rotation matrix B -> W: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    w, x, y, z = q
    r20 = 2.0 * (x * z - w * y)  # = -sin(pitch)
    r21 = 2.0 * (y * z + w * x)  # = cos(pitch) sin(roll)
    r22 = 1.0 - 2.0 * (x * x + y * y)  # = cos(pitch) cos(roll)
    r10 = 2.0 * (x * y + w * z)  # = cos(pitch) sin(yaw)
    r00 = 1.0 - 2.0 * (y * y + z * z)  # = cos(pitch) cos(yaw)
    return math.atan2(r21, r22), math.asin(max(-1.0, min(1.0, -r20))), math.atan2(r10, r00)


def error_quat(q, q_des):
    """e = q_d^-1 (x) q (CONVENTIONS.md), as [e_s, e_v]."""
    return qmul(qconj(q_des), q)


def angle_between_deg(q_a: np.ndarray, q_b: np.ndarray) -> np.ndarray:
    """Row-wise 2 acos(|<q_a, q_b>|) in degrees, computed as 2 atan2(|vec|, |scalar|) of q_a^-1 (x) q_b."""
    a = np.asarray(q_a, dtype=float)
    b = np.asarray(q_b, dtype=float)
    s = np.sum(a * b, axis=1)
    v = a[:, :1] * b[:, 1:] - b[:, :1] * a[:, 1:] - np.cross(a[:, 1:], b[:, 1:])
    return np.degrees(2.0 * np.arctan2(np.linalg.norm(v, axis=1), np.abs(s)))


# ---------------------------------------------------------------------------------------------
# Reference trajectory, actuator, torque, filters
# ---------------------------------------------------------------------------------------------


def desired_quat_ref(scenario: ScenarioParams, t: float):
    """Eq. (46): amplitude sin(frequency t) deg on the tracked axis, plus the scenario's steps."""
    euler_deg = list(scenario.step_deg)
    if scenario.track_axis in AXIS_NAMES:
        euler_deg[AXIS_NAMES.index(scenario.track_axis)] += scenario.amplitude_deg * math.sin(scenario.frequency * t)
    return euler_to_quat(*(math.radians(a) for a in euler_deg))


def voltage_map(u, v_bias: float):
    """Eq. (6): V_1..V_4 from the virtual input u (no upper limit: V_max = inf in the ideal configuration)."""
    u1, u2, u3 = (float(x) for x in u)
    u_hat = 0.5 * (u1 - u2 + u3)
    v2_sq = max(-min(u1, 0.0), -min(u2, 0.0) - u_hat) + v_bias**2
    v1_sq = v2_sq + u_hat
    v3_sq = v1_sq + u2
    v4_sq = v2_sq + u1
    return np.sqrt([v1_sq, v2_sq, v3_sq, v4_sq])


# CONVENTIONS.md rotor table: position unit vector in B (times l) and yaw torque sign (times d (Kv V)^2)
ROTOR_POSITIONS = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
ROTOR_YAW_SIGN = np.array([1.0, -1.0, 1.0, -1.0])


def rotor_torque(voltage, b: float, d: float, kv: float, l: float) -> np.ndarray:
    """Torque on the frame in B: sum of r_i x F_i (F_i = b (Kv V_i)^2 z_B) and the drag torques."""
    speed_sq = (kv * np.asarray(voltage, dtype=float)) ** 2
    tau = np.zeros(3)
    for i in range(4):
        force = np.array([0.0, 0.0, b * speed_sq[i]])
        tau += np.cross(l * ROTOR_POSITIONS[i], force)
        tau[2] += ROTOR_YAW_SIGN[i] * d * speed_sq[i]
    return tau


def filter_zoh(k, alpha, dt: float):
    """Exact ZOH of (17)-(18) for all three axes: x = [p, eta] (6), x+ = Ad x + Bd e_v."""
    k = np.diag(k)
    a = np.diag(alpha)
    eye = np.eye(3)
    a_c = np.block([[-(k + 2 * a), -eye], [eye, -a]])
    b_c = np.vstack([2 * (k + a) @ (k + a) + eye, -2 * (k + a)])
    aug = np.zeros((9, 9))
    aug[:6, :6] = a_c
    aug[:6, 6:] = b_c
    phi = scipy.linalg.expm(aug * dt)
    return phi[:6, :6], phi[:6, 6:], a_c, b_c


class ReferenceController:
    """Filters (17)-(19) by ZOH and the law (30)-(31), filter start "zero" (p = eta = 0)."""

    def __init__(self, config: RunConfig):
        est, gains = config.estimates, config.gains
        self.k = np.array(gains.k)
        self.alpha = np.array(gains.alpha)
        kv2 = est.voltage_const**2
        self.b_hat = np.diag([est.thrust_coef * est.arm_length * kv2] * 2 + [est.drag_coef * kv2])  # eq. (31)
        self.ad, self.bd, _, _ = filter_zoh(self.k, self.alpha, config.rates.control_dt)
        self.x = np.zeros(6)

    def control(self, q, q_des):
        e = error_quat(q, q_des)
        e_v = e[1:]
        e_f = self.x[:3] - 2.0 * (self.k + self.alpha) * e_v  # eq. (19), state before the update
        u = np.linalg.solve(self.b_hat, self.k * e_f)  # eq. (30)
        self.x = self.ad @ self.x + self.bd @ e_v  # e_v held over the period
        return u, e_f, e[0]


def rigid_body_rhs(inertia, tau):
    """Eqs. (1), (7), (8) with tau held; state [q_s, q_v, omega_B], plain floats for speed."""
    jx, jy, jz = (float(j) for j in inertia)
    tx, ty, tz = (float(t) for t in tau)

    def rhs(_t, y):
        qs, q1, q2, q3, wx, wy, wz = y.tolist()
        return [
            -0.5 * (q1 * wx + q2 * wy + q3 * wz),  # (8)
            0.5 * ((q2 * wz - q3 * wy) + qs * wx),  # (7): 1/2 (q_v x omega + q_s omega)
            0.5 * ((q3 * wx - q1 * wz) + qs * wy),
            0.5 * ((q1 * wy - q2 * wx) + qs * wz),
            (tx - (wy * jz * wz - wz * jy * wy)) / jx,  # (1): J omega_dot = -omega x J omega + tau
            (ty - (wz * jx * wx - wx * jz * wz)) / jy,
            (tz - (wx * jy * wy - wy * jx * wx)) / jz,
        ]

    return rhs


@dataclass
class ReferenceRun:
    time_s: np.ndarray
    quat_wxyz: np.ndarray  # (n, 4) at t_k
    voltage_V: np.ndarray  # (n, 4) held over [t_k, t_k+1)
    u: np.ndarray  # (n, 3)
    e_f: np.ndarray  # (n, 3)
    e_s: np.ndarray  # (n,)


def reference_simulation(config: RunConfig) -> ReferenceRun:
    plant = config.plant
    assert plant.rotor_inertia == 0.0 and plant.motor_time_constant == 0.0, "the reference is the ideal plant"
    assert math.isinf(config.actuator.max_voltage) and config.sensor.noise == 0.0 and config.sensor.counts_per_rev == 0
    dt, n = config.rates.control_dt, config.n_periods
    ctl = ReferenceController(config)
    y = np.concatenate([euler_to_quat(*np.radians(config.scenario.initial_euler_deg)), np.zeros(3)])
    out = ReferenceRun(np.arange(n) * dt, np.empty((n, 4)), np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3)), np.empty(n))
    for k in range(n):
        t = k * dt
        q = y[:4]
        u, e_f, e_s = ctl.control(q, desired_quat_ref(config.scenario, t))
        volt = voltage_map(u, config.actuator.bias_voltage)
        tau = rotor_torque(volt, plant.thrust_coef, plant.drag_coef, plant.voltage_const, plant.arm_length)
        out.quat_wxyz[k], out.voltage_V[k], out.u[k], out.e_f[k], out.e_s[k] = q, volt, u, e_f, e_s
        sol = solve_ivp(rigid_body_rhs(plant.inertia, tau), (t, t + dt), y, method="DOP853", rtol=1e-10, atol=1e-12)
        assert sol.success, sol.message
        y = sol.y[:, -1]
    return out


# ---------------------------------------------------------------------------------------------
# Fixtures: each run once per module
# ---------------------------------------------------------------------------------------------


def with_physics_hz(config: RunConfig, physics_hz: float) -> RunConfig:
    return dataclasses.replace(config, rates=RateParams(physics_hz=physics_hz, control_hz=config.rates.control_hz))


@pytest.fixture(scope="module")
def configs() -> dict[str, RunConfig]:
    ideal = RunConfig().ideal()  # physics 1 kHz, control 500 Hz, initial Euler (10, 10, 10) deg, 20 s
    assert ideal.rates.physics_hz == 1000.0 and ideal.rates.control_hz == 500.0
    assert ideal.scenario.duration == 20.0 and ideal.scenario.initial_euler_deg == (10.0, 10.0, 10.0)
    return {
        "pitch": ideal,
        "roll": dataclasses.replace(ideal, scenario=ScenarioParams.preset("roll")),
    }


@pytest.fixture(scope="module")
def references(configs) -> dict[str, ReferenceRun]:
    return {name: reference_simulation(c) for name, c in configs.items()}


@pytest.fixture(scope="module")
def twins(configs):
    """Twin runs keyed by (scenario, physics_hz)."""
    runs = {}
    for name, c in configs.items():
        for hz in (1000.0, 2000.0):
            r = simulate(with_physics_hz(c, hz))
            assert r.status.ok, r.message
            assert r.n == c.n_periods
            runs[name, hz] = r
    return runs


# ---------------------------------------------------------------------------------------------
# Self-checks of the reference's own pieces (so that a disagreement points at the twin)
# ---------------------------------------------------------------------------------------------


def test_reference_helpers():
    rng = np.random.default_rng(1)
    # Z-Y-X round trip and single-axis cases
    for roll, pitch, yaw in rng.uniform(-1.2, 1.2, (20, 3)):
        assert np.allclose(quat_to_euler(euler_to_quat(roll, pitch, yaw)), (roll, pitch, yaw), atol=1e-12)
    assert np.allclose(euler_to_quat(0.0, 0.3, 0.0), [math.cos(0.15), 0.0, math.sin(0.15), 0.0])
    # e = q_d^-1 (x) q, component form of CONVENTIONS.md
    q, qd = euler_to_quat(*rng.uniform(-1, 1, 3)), euler_to_quat(*rng.uniform(-1, 1, 3))
    e = error_quat(q, qd)
    assert math.isclose(e[0], q[0] * qd[0] + q[1:] @ qd[1:], abs_tol=1e-15)
    assert np.allclose(e[1:], qd[0] * q[1:] - q[0] * qd[1:] + np.cross(q[1:], qd[1:]), atol=1e-15)
    # rotor table reproduces eq. (2) with J_r = 0, every sign included
    b, d, kv, l = 3.9e-6, 1.2e-7, 55.0, 0.2
    for volt in rng.uniform(2.0, 20.0, (10, 4)):
        s = (kv * volt) ** 2
        eq2 = [b * l * (s[3] - s[1]), b * l * (s[2] - s[0]), d * (s[0] - s[1] + s[2] - s[3])]
        assert np.allclose(rotor_torque(volt, b, d, kv, l), eq2, rtol=1e-12, atol=0.0)
    # eq. (6) inverts eq. (5) and keeps every V_i >= V_b
    for u in rng.normal(0.0, 200.0, (50, 3)):
        v = voltage_map(u, 2.0)
        sq = v**2
        assert np.allclose([sq[3] - sq[1], sq[2] - sq[0], sq[0] - sq[1] + sq[2] - sq[3]], u, rtol=0, atol=1e-9)
        assert v.min() >= 2.0 - 1e-12
    # ZOH filter equals the continuous (17)-(18) integrated over one period with e_v held
    k, alpha, dt = np.array([4.2, 0.7, 0.7]), np.array([2.7, 3.0, 3.0]), 0.002
    ad, bd, a_c, b_c = filter_zoh(k, alpha, dt)
    x0, ev = rng.normal(size=6), rng.normal(size=3)
    sol = solve_ivp(lambda _t, x: a_c @ x + b_c @ ev, (0.0, dt), x0, method="DOP853", rtol=1e-12, atol=1e-14)
    assert np.allclose(ad @ x0 + bd @ ev, sol.y[:, -1], rtol=0, atol=1e-11)
    # (17) written out for axis 1, to pin the block layout of a_c, b_c
    p, eta = x0[0], x0[3]
    assert math.isclose((a_c @ x0 + b_c @ ev)[0], -(k[0] + 2 * alpha[0]) * p - eta + 2 * (k[0] + alpha[0]) ** 2 * ev[0] + ev[0])
    assert math.isclose((a_c @ x0 + b_c @ ev)[3], p - alpha[0] * eta - 2 * (k[0] + alpha[0]) * ev[0])


# ---------------------------------------------------------------------------------------------
# The twin against the reference
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("scenario", ["pitch", "roll"])
def test_first_command_matches(scenario, references, twins):
    """At t_0 both start from the same state: u_0 and V_0 agree to rounding."""
    ref, twin = references[scenario], twins[scenario, 1000.0]
    assert np.allclose(twin.quat_wxyz[0], ref.quat_wxyz[0], rtol=0, atol=1e-15)
    assert np.allclose(twin.u[0], ref.u[0], rtol=1e-12, atol=1e-9)
    assert np.allclose(twin.voltage_V[0], ref.voltage_V[0], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("scenario", ["pitch", "roll"])
def test_controller_replay_on_twin_trajectory(scenario, configs, twins):
    """The reference controller and eq. (6), fed the twin's own attitude samples, give the twin's u, e_f and V.

    This isolates the controller, its timing (e_f before the filter update) and the voltage map from
    the physics: only rounding remains (measured 7e-16 (pitch), 3e-15 (roll) relative in u).
    """
    config, twin = configs[scenario], twins[scenario, 1000.0]
    ctl = ReferenceController(config)
    u = np.empty((twin.n, 3))
    e_f = np.empty((twin.n, 3))
    volt = np.empty((twin.n, 4))
    for k in range(twin.n):
        u[k], e_f[k], _ = ctl.control(twin.quat_wxyz[k], desired_quat_ref(config.scenario, twin.time_s[k]))
        volt[k] = voltage_map(u[k], config.actuator.bias_voltage)
    scale_u = np.abs(u).max()
    assert np.abs(twin.u - u).max() < 1e-9 * scale_u
    assert np.abs(twin.controller_block("ef") - e_f).max() < 1e-9 * np.abs(e_f).max()
    assert np.abs(twin.voltage_V - volt).max() < 1e-9 * volt.max()


# Measured maxima of the attitude error angle, reference vs twin at physics 1 kHz / control 500 Hz
# over 20 s (at t = 0.402 s and 0.394 s, in the initial transient):
#   pitch: 0.0296 deg,  roll: 0.0298 deg   (bound 0.05 deg).
# The default physics rate of 1 kHz is used: it meets the bound with a margin of 1.7x, and the
# residual is the integrator's (see test_difference_is_first_order_integrator_error).
@pytest.mark.parametrize("scenario", ["pitch", "roll"])
def test_twin_tracks_reference(scenario, configs, references, twins):
    ref, twin = references[scenario], twins[scenario, 1000.0]
    assert np.allclose(twin.time_s, ref.time_s, rtol=0, atol=1e-12)
    assert ref.e_s.min() > 0.0  # the reference never needs a sign flip: e_s > 0 all along
    err = angle_between_deg(ref.quat_wxyz, twin.quat_wxyz)
    assert err.max() < BOUND_DEG, f"{scenario}: max {err.max():.4f} deg at t = {ref.time_s[err.argmax()]:.3f} s"
    # the Euler angles the paper plots agree alike (measured max 0.0286 deg on any axis, pitch and roll)
    euler_ref = np.degrees([quat_to_euler(q) for q in ref.quat_wxyz])
    assert np.abs(twin.euler_deg - euler_ref).max() < BOUND_DEG
    # and the loop is not trivially idle: its tracking error contracts window by window. Measured
    # maxima over [4, 10), [10, 15), [15, 20) s: pitch 5.45, 3.04, 2.07 deg; roll 5.13, 3.07, 1.85 deg.
    # (Slow, mostly yaw: with the paper's gains the linearised yaw loop has a lightly damped pole pair
    # at -0.108 +/- 0.99j rad/s, time constant 9.3 s, and pitch one at -0.37 +/- 1.86j, 2.7 s; so the
    # paper's "tracking within 4 s" is not what its own gains give on the nominal plant -- the
    # reference shows the same, this is not a twin defect.)
    tracking = angle_between_deg(
        twin.quat_wxyz, np.array([desired_quat_ref(configs[scenario].scenario, t) for t in twin.time_s])
    )
    t = twin.time_s
    windows = [tracking[(t >= a) & (t < b)].max() for a, b in ((4, 10), (10, 15), (15, 20))]
    assert windows[0] > windows[1] > windows[2], windows


# Measured: max error 0.0296 / 0.0148 deg (pitch) and 0.0298 / 0.0149 deg (roll) at physics 1 / 2 kHz,
# ratio 0.501; Richardson extrapolation 2 q(2 kHz) - q(1 kHz): 7.6e-5 deg (pitch and roll).
@pytest.mark.parametrize("scenario", ["pitch", "roll"])
def test_difference_is_first_order_integrator_error(scenario, references, twins):
    """The residual is MuJoCo's implicitfast (semi-implicit Euler) error at physics_dt, nothing else.

    It halves when physics_hz doubles (global error O(h)), and the Richardson extrapolation of the
    1 kHz and 2 kHz twin runs removes it almost entirely, which leaves no room for a modelling
    difference (a wrong parameter or sign would leave a floor that does not shrink with h).
    """
    ref = references[scenario]
    q1, q2 = twins[scenario, 1000.0].quat_wxyz, twins[scenario, 2000.0].quat_wxyz
    e1 = angle_between_deg(ref.quat_wxyz, q1).max()
    e2 = angle_between_deg(ref.quat_wxyz, q2).max()
    assert 0.45 < e2 / e1 < 0.55
    q1 = q1 * np.sign(np.sum(q1 * q2, axis=1))[:, None]
    q_rich = 2.0 * q2 - q1
    q_rich /= np.linalg.norm(q_rich, axis=1)[:, None]
    assert angle_between_deg(ref.quat_wxyz, q_rich).max() < 5e-4


# A twin with one parameter 10 % off must miss the reference by far more than the bound.
# Measured maxima against the nominal pitch reference: inertia x 1.1: 1.80 deg; gain k x 1.1: 1.91 deg;
# drag coefficient d x 1.1 (yaw torque only): 1.70 deg -- all > 30x the 0.05 deg bound.
WRONG_TWINS = {
    "inertia x 1.1": lambda c: dataclasses.replace(
        c, plant=dataclasses.replace(c.plant, inertia=tuple(1.1 * j for j in c.plant.inertia))
    ),
    "gains.k x 1.1": lambda c: dataclasses.replace(
        c, gains=dataclasses.replace(c.gains, k=tuple(1.1 * k for k in c.gains.k))
    ),
    "drag_coef x 1.1": lambda c: dataclasses.replace(
        c, plant=dataclasses.replace(c.plant, drag_coef=1.1 * c.plant.drag_coef)
    ),
}


@pytest.mark.parametrize("change", list(WRONG_TWINS))
def test_comparison_detects_wrong_twin(change, configs, references):
    wrong = simulate(WRONG_TWINS[change](configs["pitch"]))
    assert wrong.status.ok, wrong.message
    err = angle_between_deg(references["pitch"].quat_wxyz, wrong.quat_wxyz)
    assert err.max() > 10 * BOUND_DEG, f"{change}: max {err.max():.4f} deg"

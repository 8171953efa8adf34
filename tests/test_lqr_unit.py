"""Quanser's LQR (hover_twin.controllers.lqr): the gain, the mapping onto the twin's rotors, the step."""

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from hover_twin import quat
from hover_twin.controllers import lqr as L
from hover_twin.params import ParameterError, PlantParams, RateParams
from hover_twin.plant import ROTOR_SPIN_SIGNS, build_plant

DT = 0.002
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
DEFAULT = L.LqrParams()
# non-uniform weights break the per-axis decoupling, so the general path is exercised too
SKEWED = L.LqrParams(q_diag=(300.0, 500.0, 200.0, 10.0, 30.0, 15.0), r_diag=(0.01, 0.02, 0.005, 0.03))
UNLIMITED = L.LqrParams(command_rate_limit_deg_s=math.inf)
NO_RATE_WEIGHTS = L.LqrParams(q_diag=(150.0, 100.0, 100.0, 0.0, 0.0, 0.0))  # Q semi-definite on every rate


def q_of(roll, pitch, yaw):
    return np.array(quat.from_euler(roll, pitch, yaw))


def rel_err(a, b):
    return np.abs(np.asarray(a) - np.asarray(b)).max() / np.abs(b).max()


def hamiltonian_eig_gain(a, b, q, r):
    """K from the stable eigenvectors of the Hamiltonian (numpy eig, not a Schur form, not scipy)."""
    r_inv = np.linalg.inv(r)
    h = np.block([[a, -b @ r_inv @ b.T], [-q, -a.T]])
    w, v = np.linalg.eig(h)
    stable = v[:, w.real < 0]
    assert stable.shape[1] == a.shape[0]
    p = np.real(stable[a.shape[0] :] @ np.linalg.inv(stable[: a.shape[0]]))
    return r_inv @ b.T @ p


def closed_form_gain(lqr):
    """Default weights: B R^-1 B^T is diagonal, so P is three 2x2 double-integrator solutions."""
    a, b = L.linear_model(lqr)
    r = lqr.r_diag[0]
    assert all(v == r for v in lqr.r_diag)
    p = np.zeros((6, 6))
    for i in range(3):
        g = np.sum(b[3 + i] ** 2) / r
        q1, q2 = lqr.q_diag[i], lqr.q_diag[3 + i]
        p12 = math.sqrt(q1 / g)
        p22 = math.sqrt((q2 + 2 * p12) / g)
        p[i, i], p[i, 3 + i], p[3 + i, i], p[3 + i, 3 + i] = g * p12 * p22, p12, p12, p22
    return b.T @ p / r


# --- the gain --------------------------------------------------------------------------------


@pytest.mark.parametrize("lqr", [DEFAULT, SKEWED], ids=["default", "skewed"])
def test_gain_equals_hamiltonian_eigenvector_solution(lqr):
    a, b = L.linear_model(lqr)
    k_ref = hamiltonian_eig_gain(a, b, np.diag(lqr.q_diag), np.diag(lqr.r_diag))
    assert rel_err(L.gain_matrix(lqr), k_ref) < 1e-8


def test_gain_equals_closed_form():
    assert rel_err(L.gain_matrix(DEFAULT), closed_form_gain(DEFAULT)) < 1e-8
    assert rel_err(L.gain_matrix(NO_RATE_WEIGHTS), closed_form_gain(NO_RATE_WEIGHTS)) < 1e-8


@pytest.mark.parametrize("lqr", [DEFAULT, SKEWED, NO_RATE_WEIGHTS], ids=["default", "skewed", "no-rate-weights"])
def test_gain_and_riccati_solution_equal_scipy_and_solve_the_riccati_equation(lqr):
    from scipy.linalg import solve_continuous_are

    a, b = L.linear_model(lqr)
    q, r = np.diag(lqr.q_diag), np.diag(lqr.r_diag)
    p_ref = solve_continuous_are(a, b, q, r)
    p = L.riccati_solution(lqr)
    assert rel_err(p, p_ref) < 1e-8
    assert rel_err(L.gain_matrix(lqr), np.linalg.solve(r, b.T @ p_ref)) < 1e-8
    residual = a.T @ p + p @ a - p @ b @ np.linalg.solve(r, b.T @ p) + q
    assert np.abs(residual).max() < 1e-9 * np.abs(q).max()
    np.testing.assert_array_equal(p, p.T)
    assert np.linalg.eigvalsh(p).min() > 0  # detectable: P is positive definite even with Q only semi-definite


def test_default_weights_are_quansers_and_semi_definite():
    assert DEFAULT.q_diag == (150.0, 100.0, 100.0, 0.0, 20.0, 20.0)  # setup_lab_hover.m: no yaw-rate weight
    assert DEFAULT.r_diag == (0.01,) * 4 and DEFAULT.bias_voltage == 2.0


def test_default_gain_values_and_inertia():
    jy, jp, jr = DEFAULT.inertia
    assert jp == jr == pytest.approx(0.05522, rel=1e-3) and jy == pytest.approx(0.11045, rel=1e-3)  # Quanser's manual
    k = L.gain_matrix(DEFAULT)
    # front row: yaw, pitch, roll, yaw rate, pitch rate, roll rate (Quanser's coordinates); the angle
    # gains are sqrt(q / r) / 2 (yaw, four motors) and sqrt(q / r) / sqrt(2) (pitch, two motors)
    np.testing.assert_allclose(k[0], [-61.237, 70.711, 0.0, -30.649, 34.161, 0.0], rtol=1e-4, atol=1e-9)
    assert k[0, 0] == pytest.approx(-math.sqrt(150.0 / 0.01) / 2, rel=1e-10)
    assert k[0, 1] == pytest.approx(math.sqrt(100.0 / 0.01) / math.sqrt(2), rel=1e-10)


def test_default_closed_loop_poles():
    poles = np.sort_complex(L.closed_loop_poles(DEFAULT))
    # yaw: no rate weight, so the double integrator's LQR poles sit at 45 deg (damping 0.707);
    # pitch and roll: one slow and one fast real pole each
    np.testing.assert_allclose(poles, [-26.689, -26.689, -2.2440, -2.2440, -1.9980 - 1.9980j, -1.9980 + 1.9980j], rtol=1e-4)


@pytest.mark.parametrize("lqr", [DEFAULT, SKEWED, NO_RATE_WEIGHTS], ids=["default", "skewed", "no-rate-weights"])
def test_closed_loop_is_hurwitz(lqr):
    a, b = L.linear_model(lqr)
    poles = np.linalg.eigvals(a - b @ L.gain_matrix(lqr))
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(L.closed_loop_poles(lqr)), rtol=1e-12)
    assert poles.size == 6 and poles.real.max() < -1.0


# --- which weights have a stabilising solution --------------------------------------------------


@pytest.mark.parametrize(
    "q_diag",
    [(150.0, 100.0, 100.0, 0.0, 20.0, 20.0), (150.0, 100.0, 100.0, 0.0, 0.0, 0.0), (1.0, 1.0, 1.0, 0.0, 0.0, 20.0)],
)
def test_semi_definite_q_with_every_angle_weighted_is_accepted(q_diag):
    lqr = L.LqrParams(q_diag=q_diag)
    assert L.closed_loop_poles(lqr).real.max() < 0
    L.LqrController(lqr, DT)


@pytest.mark.parametrize(
    "q_diag,mode",
    [
        ((0.0, 100.0, 100.0, 0.0, 20.0, 20.0), "yaw"),  # no yaw angle weight: yaw drifts unseen by the cost
        ((0.0, 100.0, 100.0, 20.0, 20.0, 20.0), "yaw"),  # a rate weight does not make the angle detectable
        ((150.0, 0.0, 100.0, 20.0, 20.0, 20.0), "pitch"),
        ((150.0, 100.0, 0.0, 20.0, 20.0, 20.0), "roll"),
        ((0.0,) * 6, "yaw, pitch, roll"),
    ],
)
def test_undetectable_q_is_refused_naming_the_mode(q_diag, mode):
    lqr = L.LqrParams(q_diag=q_diag)  # a valid Q >= 0: the design, not the parameter check, refuses it
    for build in (L.gain_matrix, L.riccati_solution, lambda p: L.LqrController(p, DT)):
        with pytest.raises(ParameterError) as err:
            build(lqr)
        assert err.value.key == "lqr.q_diag"
        message = str(err.value)
        assert "\n" not in message and "not detectable" in message and f"({mode})" in message, message


def test_check_design_refuses_an_unstabilisable_model():
    a, b = L.linear_model(DEFAULT)
    q = np.diag(DEFAULT.q_diag)
    L.check_design(a, b, q)
    unreachable = b.copy()
    unreachable[3] = 0.0  # kt = 0: no motor moves yaw
    with pytest.raises(ParameterError) as err:
        L.check_design(a, unreachable, q)
    assert err.value.key == "lqr.q_diag" and "not stabilisable" in str(err.value) and "yaw" in str(err.value)
    # a stable mode the motors cannot reach is stabilisable: no refusal
    damped = a.copy()
    damped[3, 3] = -1.0
    damped[0, 0] = -1.0
    L.check_design(damped, unreachable, q)


def test_check_design_refuses_an_indefinite_q():
    a, b = L.linear_model(DEFAULT)
    q = np.diag(DEFAULT.q_diag)
    q[0, 1] = q[1, 0] = 1000.0  # diagonal >= 0, yet not semi-definite
    with pytest.raises(ParameterError) as err:
        L.check_design(a, b, q)
    assert err.value.key == "lqr.q_diag" and "not positive semi-definite" in str(err.value)


def test_check_design_sees_a_mode_only_a_cross_weight_makes_detectable():
    # Q = c c^T with c = yaw + yaw rate: rank 1, yet every unstable mode of yaw is seen (general Q, not just diagonal)
    a, b = L.linear_model(DEFAULT)
    c = np.zeros(6)
    c[[0, 3]] = 1.0
    q = np.diag([0.0, 100.0, 100.0, 0.0, 20.0, 20.0]) + np.outer(c, c)
    L.check_design(a, b, q)
    with pytest.raises(ParameterError, match=r"\(yaw\)"):
        L.check_design(a, b, np.diag([0.0, 100.0, 100.0, 1.0, 20.0, 20.0]))


def test_gain_is_cached_and_read_only():
    k = L.gain_matrix(DEFAULT)
    assert L.gain_matrix(L.LqrParams()) is k
    with pytest.raises(ValueError):
        k[0, 0] = 0.0


# --- the mapping onto the twin -----------------------------------------------------------------


def test_rotor_motor_maps_are_inverse():
    assert sorted(L.MOTOR_OF_ROTOR) == [0, 1, 2, 3]
    for rotor, motor in enumerate(L.MOTOR_OF_ROTOR):
        assert L.ROTOR_OF_MOTOR[motor] == rotor
    names = [L.MOTORS[m] for m in L.MOTOR_OF_ROTOR]
    assert names == ["back", "left", "front", "right"]  # back on +x_B, z_B up: +y_B is the right


@pytest.mark.parametrize("lqr", [DEFAULT, SKEWED], ids=["default", "skewed"])
def test_twin_input_matrix_is_the_twins_torque_table(lqr):
    _, b_q = L.linear_model(lqr)
    b_t = L.twin_input_matrix(lqr)
    np.testing.assert_array_equal(b_t, np.diag(L.STATE_SIGN) @ b_q[:, list(L.MOTOR_OF_ROTOR)])
    jy, jp, jr = lqr.inertia
    lkf, kt = lqr.arm_length * lqr.kf, lqr.kt
    expected = np.array(
        [
            [kt, -kt, kt, -kt],  # twin yaw: CONVENTIONS.md's +d, -d, +d, -d
            [-lkf, 0.0, lkf, 0.0],  # twin pitch: thrust at +x pitches negative
            [0.0, -lkf, 0.0, lkf],  # twin roll: thrust at +y rolls positive
        ]
    ) / np.array([[jy], [jp], [jr]])
    np.testing.assert_allclose(b_t[3:], expected, rtol=1e-15)
    assert np.all(b_t[:3] == 0)


def test_twin_gain_is_the_lqr_of_the_twin_model():
    # the same design posed directly in the twin's coordinates (R permuted to rotor order) gives K_twin
    a, _ = L.linear_model(SKEWED)
    b_t = L.twin_input_matrix(SKEWED)
    r_t = np.diag([SKEWED.r_diag[m] for m in L.MOTOR_OF_ROTOR])
    k_ref = hamiltonian_eig_gain(a, b_t, np.diag(SKEWED.q_diag), r_t)
    assert rel_err(L.twin_gain_matrix(SKEWED), k_ref) < 1e-8


def test_mujoco_frame_torque_of_each_rotor_has_the_twin_input_matrix_signs():
    params = PlantParams()
    plant = build_plant(params, RateParams())
    model = plant.model
    data = plant.new_data()
    b_t = L.twin_input_matrix(DEFAULT)[3:]  # rows yaw, pitch, roll
    twin_axis = (2, 1, 0)  # body z = yaw, y = pitch, x = roll
    gain = dict(zip((0, 1, 2), params.input_gain))  # N m / V^2 about body x, y, z
    volts = 10.0
    for i in range(4):
        data.ctrl[:] = 0.0
        data.qvel[:] = 0.0
        data.ctrl[i] = volts**2
        if model.nu == 8:
            data.ctrl[4 + i] = volts
            # run the rotor at the servo's set speed: the servo then exerts nothing, so
            # qfrc_actuator is the thrust actuator's alone
            data.qvel[plant.spin_dof[i]] = ROTOR_SPIN_SIGNS[i] * params.voltage_const * volts
        mujoco.mj_forward(model, data)
        if model.nu == 8:
            assert np.abs(data.actuator_force[4:]).max() < 1e-9
        tau = data.qfrc_actuator[plant.pivot_dof : plant.pivot_dof + 3]
        for row, axis in enumerate(twin_axis):
            sign = np.sign(b_t[row, i])
            if sign == 0:
                assert abs(tau[axis]) < 1e-9, (i, axis, tau)
            else:
                assert np.sign(tau[axis]) == sign, (i, axis, tau)
                # and the magnitude is the plant's eq. (2) entry, so no other force hides in it
                assert tau[axis] == pytest.approx(sign * gain[axis] * volts**2, rel=1e-9)


# --- the compiled step -------------------------------------------------------------------------


def run_step(ctl, q_meas, q_des=IDENTITY):
    cmd = np.zeros(4)
    internals = np.zeros(len(ctl.internal_names))
    L.control(ctl.params, ctl._state, np.asarray(q_meas, float), np.asarray(q_des, float), cmd, internals)
    return cmd, dict(zip(ctl.internal_names, internals))


def controller(lqr=DEFAULT):
    return L.LqrController(lqr, DT)


def test_zero_error_commands_bias_on_every_motor():
    ctl = controller()
    for _ in range(3):
        cmd, _ = run_step(ctl, IDENTITY, IDENTITY)
        np.testing.assert_array_equal(cmd, [2.0] * 4)
    ctl = controller()
    q = q_of(0.1, -0.2, 3.0)
    cmd, _ = run_step(ctl, q, q)
    np.testing.assert_allclose(cmd, [2.0] * 4, atol=1e-12)


@pytest.mark.parametrize(
    "axis,euler,rotors_up,rotors_down",
    [
        ("pitch", (0.0, 0.02, 0.0), (0,), (2,)),  # rotor 1 (+x) pitches negative
        ("roll", (0.02, 0.0, 0.0), (1,), (3,)),  # rotor 2 (-y) rolls negative
        ("yaw", (0.0, 0.0, 0.02), (1, 3), (0, 2)),  # rotors 2, 4 yaw negative
    ],
)
def test_error_drives_its_axis_back(axis, euler, rotors_up, rotors_down):
    ctl = controller()
    cmd, _ = run_step(ctl, q_of(*euler), IDENTITY)  # measured above desired
    dv = cmd - DEFAULT.bias_voltage
    torque = L.twin_input_matrix(DEFAULT)[3:] @ dv  # yaw, pitch, roll of the twin
    row = ("yaw", "pitch", "roll").index(axis)
    assert torque[row] < 0
    assert np.abs(np.delete(torque, row)).max() < 1e-9 * abs(torque[row])
    assert all(dv[i] > 0.1 for i in rotors_up) and all(dv[i] < -0.1 for i in rotors_down)
    idle = [i for i in range(4) if i not in rotors_up + rotors_down]
    assert np.abs(dv[idle]).max(initial=0.0) < 1e-9


def test_command_is_quanser_law_through_the_mapping():
    ctl = controller(SKEWED)
    euler = (0.03, -0.05, 2.5)
    euler_d = (-0.01, 0.02, 2.4)
    cmd, _ = run_step(ctl, q_of(*euler), q_of(*euler_d))
    # Quanser's coordinates: yaw negated, rates 0 on the first sample
    x = np.array([-euler[2], euler[1], euler[0], 0.0, 0.0, 0.0])
    x_d = np.array([-euler_d[2], euler_d[1], euler_d[0], 0.0, 0.0, 0.0])
    v_motor = SKEWED.bias_voltage + L.gain_matrix(SKEWED) @ (x_d - x)  # front, back, left, right
    np.testing.assert_allclose(cmd, v_motor[list(L.MOTOR_OF_ROTOR)], rtol=1e-12)


def test_yaw_unwraps_across_pi():
    # the same motion 180 deg away from the wrap must give the same commands
    ctl, shifted = controller(), controller()
    yaw_d = math.radians(179.0)
    seen = []
    for deg in (178.0, 179.0, -179.0, -177.0, 179.0):
        cmd, sig = run_step(ctl, q_of(0.0, 0.0, math.radians(deg)), q_of(0.0, 0.0, yaw_d))
        ref, _ = run_step(shifted, q_of(0.0, 0.0, math.radians(deg - math.copysign(180.0, deg))), q_of(0.0, 0.0, yaw_d - math.pi))
        seen.append(sig["yaw_meas_rad"])
        np.testing.assert_allclose(cmd, ref, rtol=0, atol=1e-9)
        assert sig["yaw_des_rad"] == pytest.approx(yaw_d)
    np.testing.assert_allclose(np.degrees(seen), [178.0, 179.0, 181.0, 183.0, 179.0], atol=1e-9)


def test_desired_yaw_starts_on_the_measured_branch_and_unwraps():
    ctl = controller(UNLIMITED)
    _, sig = run_step(ctl, q_of(0.0, 0.0, math.radians(179.0)), q_of(0.0, 0.0, math.radians(-179.0)))
    assert math.degrees(sig["yaw_des_rad"]) == pytest.approx(181.0)
    _, sig = run_step(ctl, q_of(0.0, 0.0, math.radians(179.0)), q_of(0.0, 0.0, math.radians(-170.0)))
    assert math.degrees(sig["yaw_des_rad"]) == pytest.approx(190.0)


@pytest.mark.parametrize("axis,start,slope", [("pitch", -0.1, 0.4), ("roll", 0.05, -0.3), ("yaw", math.radians(170.0), 1.0)])
def test_rate_estimate_converges_to_a_ramps_slope(axis, start, slope):
    ctl = controller()
    index = ("roll", "pitch", "yaw").index(axis)
    n = int(round(0.5 / DT))
    for k in range(n + 1):  # the yaw ramp passes through 180 deg
        euler = [0.0, 0.0, 0.0]
        euler[index] = start + slope * k * DT
        _, sig = run_step(ctl, q_of(*euler), IDENTITY)
        if k == 0:
            assert sig[f"{axis}_rate_est_rad_s"] == 0.0
        # no spike from the initial angle: at most the filter's step overshoot (9.5 % at zeta = 0.6)
        assert abs(sig[f"{axis}_rate_est_rad_s"]) < 1.15 * abs(slope)
    assert sig[f"{axis}_rate_est_rad_s"] == pytest.approx(slope, rel=0.01)
    others = [a for a in ("roll", "pitch", "yaw") if a != axis]
    assert max(abs(sig[f"{a}_rate_est_rad_s"]) for a in others) < 1e-9


def test_rate_at_a_sample_does_not_use_that_sample():
    # the chosen timing: the estimate at t_k is the filter state before theta_k is fed
    a, b = controller(), controller()
    for k in range(5):
        run_step(a, q_of(0.0, 0.01 * k, 0.0))
        run_step(b, q_of(0.0, 0.01 * k, 0.0))
    _, sig_a = run_step(a, q_of(0.0, 0.05, 0.0))
    _, sig_b = run_step(b, q_of(0.0, 0.30, 0.0))
    assert sig_a["pitch_rate_est_rad_s"] == sig_b["pitch_rate_est_rad_s"] > 0.5
    _, sig_a = run_step(a, q_of(0.0, 0.06, 0.0))
    _, sig_b = run_step(b, q_of(0.0, 0.06, 0.0))
    assert sig_b["pitch_rate_est_rad_s"] > sig_a["pitch_rate_est_rad_s"] + 1.0


def test_rate_filter_zoh_matches_the_continuous_filter():
    from scipy.integrate import solve_ivp

    ctl = controller()
    a, b = L.rate_filter(DEFAULT)
    x0, theta = np.array([0.3, -1.2]), 0.7
    sol = solve_ivp(lambda t, x: a @ x + b * theta, (0, DT), x0, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ctl.filter_ad @ x0 + ctl.filter_bd * theta, sol.y[:, -1], rtol=1e-9, atol=1e-12)
    # H(s) = wc^2 s / (s^2 + 2 zeta wc s + wc^2) at s = j wc: magnitude wc / (2 zeta)
    wc = 2 * math.pi * DEFAULT.filter_cutoff_hz
    s = 1j * wc
    h = (np.array([0.0, 1.0]) @ np.linalg.solve(s * np.eye(2) - a, b))
    assert abs(h) == pytest.approx(wc / (2 * DEFAULT.filter_damping), rel=1e-12)


# --- the controller object ---------------------------------------------------------------------


def test_plain_python_protocol_returns_voltages_then_internals():
    ctl = controller()
    assert (ctl.name, ctl.kind, ctl.output) == ("lqr", L.KIND, 1)
    assert ctl.params.shape == (L.N_PARAMS,) and ctl.params.dtype == np.float64
    state = ctl.initial_state()
    assert state.shape == (L.N_STATE,) and state.dtype == np.float64 and not state.any()
    assert ctl.initial_state() is not state
    out = ctl.control(q_of(0.0, 0.02, 0.0), IDENTITY)
    assert len(out) == 4 + len(ctl.internal_names)
    assert out[2] < 2.0 < out[0]  # rotor 1 up, rotor 3 down against positive pitch
    assert out[4 + ctl.internal_names.index("pitch_meas_rad")] == pytest.approx(0.02)
    assert ctl.signal_names[3:] == ctl.internal_names
    ctl.reset()
    assert not ctl._state.any()


def test_params_layout():
    ctl = controller(SKEWED)
    np.testing.assert_array_equal(ctl.params[L.P_K : L.P_K + 24].reshape(4, 6), L.twin_gain_matrix(SKEWED))
    assert ctl.params[L.P_VBIAS] == SKEWED.bias_voltage
    np.testing.assert_array_equal(ctl.params[L.P_ZOH : L.P_ZOH + 4].reshape(2, 2), ctl.filter_ad)
    np.testing.assert_array_equal(ctl.params[L.P_ZOH + 4 : L.P_ZOH + 6], ctl.filter_bd)
    assert ctl.params[L.P_REF_STEP] == pytest.approx(math.radians(60.0) * DT) and L.N_PARAMS == L.P_REF_STEP + 1


def test_the_reference_moves_at_most_at_the_command_rate_limit_and_is_exact_below_it():
    ctl, free = controller(), controller(UNLIMITED)
    step = math.radians(60.0) * DT
    # a 5 deg step on every axis at the second sample: the reference ramps at 60 deg/s (yaw in Quanser's sign too)
    target = (math.radians(5.0), math.radians(-5.0), math.radians(5.0))
    refs, free_refs = [], []
    for k in range(60):
        q_des = IDENTITY if k == 0 else q_of(*target)
        _, sig = run_step(ctl, IDENTITY, q_des)
        _, sig_free = run_step(free, IDENTITY, q_des)
        refs.append([sig["roll_des_rad"], sig["pitch_des_rad"], sig["yaw_des_rad"]])
        free_refs.append([sig_free["roll_des_rad"], sig_free["pitch_des_rad"], sig_free["yaw_des_rad"]])
    refs, free_refs = np.array(refs), np.array(free_refs)
    np.testing.assert_allclose(free_refs[1:], np.tile(target, (59, 1)), atol=1e-15)  # no limit: the step at once
    np.testing.assert_allclose(np.abs(np.diff(refs, axis=0))[:41], step, rtol=1e-12)  # 41 steps of 0.12 deg
    np.testing.assert_array_equal(refs[42:], free_refs[42:])  # reached, then exactly the reference
    # a reference slower than the limit comes through to the bit
    slow, free = controller(), controller(UNLIMITED)
    for k in range(50):
        q_des = q_of(0.0, 0.3 * math.sin(0.5 * k * DT), 0.0)
        a, sa = run_step(slow, IDENTITY, q_des)
        b, sb = run_step(free, IDENTITY, q_des)
        np.testing.assert_array_equal(a, b)
        assert sa == sb


@pytest.mark.parametrize(
    "field,value,key",
    [
        ("kf", -0.1, "lqr.kf"),
        ("kt", 0.0, "lqr.kt"),
        ("mass", float("nan"), "lqr.mass"),
        ("jm", -1e-6, "lqr.jm"),
        ("bias_voltage", True, "lqr.bias_voltage"),
        ("q_diag", (1.0,) * 5, "lqr.q_diag"),
        ("q_diag", (1.0, 1.0, -1e-9, 1.0, 1.0, 1.0), "lqr.q_diag[2]"),
        ("q_diag", (1.0, 1.0, 1.0, float("nan"), 1.0, 1.0), "lqr.q_diag[3]"),
        ("q_diag", (1.0, 1.0, 1.0, 1.0, float("inf"), 1.0), "lqr.q_diag[4]"),
        ("r_diag", "abcd", "lqr.r_diag"),
        ("r_diag", (0.01, 0.0, 0.01, 0.01), "lqr.r_diag[1]"),
        ("filter_cutoff_hz", 0, "lqr.filter_cutoff_hz"),
        ("filter_damping", float("inf"), "lqr.filter_damping"),
        ("command_rate_limit_deg_s", 0.0, "lqr.command_rate_limit_deg_s"),
        ("command_rate_limit_deg_s", float("nan"), "lqr.command_rate_limit_deg_s"),
    ],
)
def test_params_reject_bad_values(field, value, key):
    with pytest.raises(ParameterError) as err:
        dataclasses.replace(DEFAULT, **{field: value})
    assert err.value.key == key


def test_params_accept_lists_and_stay_hashable():
    p = L.LqrParams(q_diag=[150, 100, 100, 0, 20, 20], r_diag=[0.01] * 4)
    assert p == DEFAULT and hash(p) == hash(DEFAULT)
    assert L.LqrParams(q_diag=[150, 100, 100, -0.0, 20, 20]).q_diag[3] == 0.0  # -0.0 is a zero weight


@pytest.mark.parametrize(
    "q_diag,words",
    [
        ("[0.0, 100.0, 100.0, 0.0, 20.0, 20.0]", "lqr.q_diag: (A, Q^1/2) is not detectable"),
        ("[150.0, 100.0, 100.0, -1.0, 20.0, 20.0]", "lqr.q_diag[3]: expected a finite number >= 0"),
    ],
)
def test_command_line_refuses_bad_weights_in_one_line(tmp_path, capsys, q_diag, words):
    from hover_twin.cli import main

    cfg = tmp_path / "lqr.toml"
    cfg.write_text(f'[controller]\nname = "lqr"\n[lqr]\nq_diag = {q_diag}\n[scenario]\nduration = 0.1\n')
    assert main(["run", "--config", str(cfg)]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hover-twin: error: ") and words in lines[0], captured.err


def test_command_line_runs_quansers_semi_definite_weights(tmp_path, capsys):
    from hover_twin.cli import main

    cfg = tmp_path / "lqr.toml"
    cfg.write_text('[controller]\nname = "lqr"\n[lqr]\nq_diag = [150.0, 100.0, 100.0, 0.0, 20.0, 20.0]\n[scenario]\nduration = 0.1\n')
    assert main(["run", "--config", str(cfg)]) == 0
    assert "V_bias 2 V" in capsys.readouterr().out


def test_the_published_constants_are_pinned_as_literals():
    """Quanser's setup_lab_hover.m / config_hover.m constants, written out here (not read from the defaults):
    the model, the weights, the bias, the rate filter and the command rate limit; and the rate filter the
    controller runs is the one of wc = 2 pi 20 rad/s, zeta = 0.6, discretised at 500 Hz."""
    d = L.LqrParams()
    assert (d.kf, d.kt, d.arm_length, d.jm, d.mass) == (0.1188, 0.0036, 7.75 * 0.0254, 1.91e-6, 2.85)
    assert d.q_diag == (150.0, 100.0, 100.0, 0.0, 20.0, 20.0) and d.r_diag == (0.01, 0.01, 0.01, 0.01)
    assert (d.bias_voltage, d.filter_cutoff_hz, d.filter_damping, d.command_rate_limit_deg_s) == (2.0, 20.0, 0.6, 60.0)
    from scipy.linalg import expm

    wc, zeta = 2 * math.pi * 20.0, 0.6
    a = np.array([[0.0, 1.0], [-wc * wc, -2 * zeta * wc]])
    b = np.array([0.0, wc * wc])
    m = expm(np.block([[a, b[:, None]], [np.zeros((1, 3))]]) * 0.002)
    ctl = controller()
    np.testing.assert_allclose(ctl.filter_ad, m[:2, :2], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(ctl.filter_bd, m[:2, 2], rtol=1e-9, atol=1e-12)

"""The rig's own physics beyond the ball joint's Coulomb band (docs/rig-physics.md): stiction with the
Stribeck effect, per-rotor thrust gains, the motors' slew limit. Each against an independent
computation, each off by default and then bit for bit the twin of before, each fitted back from a
QUARC folder of a twin with a hidden value."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from hover_twin.core import binding, loop
from hover_twin.identify import identify_plant
from hover_twin.params import DisturbanceParams, ParameterError, PlantParams, RunConfig
from hover_twin.plant import ROTOR_DIRECTIONS, ROTOR_YAW_SIGNS, build_plant
from hover_twin.core.simulation import simulate

from test_rig_fit import base_config, rig_log

J = PlantParams().inertia
F_C, F_B, V_S = 0.02, 0.02, 0.05  # Coulomb level, breakaway excess (N m), Stribeck speed (rad/s)


# -- stiction and the Stribeck effect ---------------------------------------------------------------


def axis_plant(axis: int, fc=F_C, fb=F_B, vs=V_S, damping=0.0) -> PlantParams:
    """No rotor bodies, no tilt limit: one body axis turning alone is a rigid body on one axis."""
    only = lambda v: tuple(v if i == axis else 0.0 for i in range(3))  # noqa: E731
    return PlantParams(
        rotor_inertia=0.0, tilt_limit_deg=math.inf, joint_friction=only(fc), joint_breakaway=only(fb), stribeck_speed=vs,
        joint_damping=only(damping),
    )  # fmt: skip


def twin_axis(plant_params: PlantParams, axis: int, disturbance: DisturbanceParams, seconds: float, omega0: float = 0.0):
    """Body rate about ``axis`` at every control period: the motors off, the torque from [disturbance],
    through the closed loop's own physics steps (loop.physics) and its run_params."""
    config = RunConfig(plant=plant_params, disturbance=disturbance)
    plant = build_plant(plant_params, config.rates)
    data = plant.new_data()
    data.qvel[axis] = omega0
    run_params, run_state = binding.run_params(config), binding.initial_run_state(config, np.zeros(3))
    pointers = binding.pointers(plant, data)
    torque, no_gust = np.zeros(3), np.zeros((0, 3))
    out = np.zeros(int(round(seconds * config.rates.control_hz)) + 1)
    out[0] = data.qvel[axis]
    for k in range(out.size - 1):
        loop.physics(pointers[loop.P_MODEL], pointers[loop.P_DATA], data.qvel, data.qfrc_applied, k, run_params, run_state, no_gust, torque)
        out[k + 1] = data.qvel[axis]
    others = [i for i in range(3) if i != axis]
    assert np.abs(data.qvel[others]).max() < 1e-12  # one axis alone
    return out


def hand_axis(inertia, torque_of_t, fc, fb, vs, seconds, omega0=0.0, damping=0.0, h=2e-5, every=100):
    """An independent one-axis rigid body, I dw/dt = T(t) - F(w) sign(w) - c w with the friction law
    F(w) = F_c + F_b exp(-(w/v_s)^2), stuck (w = 0) while |T| <= F_c + F_b, by explicit Euler at step h;
    w sampled every ``every`` steps."""
    w, out = omega0, [omega0]
    breakaway = fc + fb
    for n in range(int(round(seconds / h))):
        t = n * h
        T = torque_of_t(t)
        if w == 0.0:
            if abs(T) > breakaway:
                w = h * (T - math.copysign(breakaway, T)) / inertia
        else:
            s = math.copysign(1.0, w)
            new = w + h * (T - s * (fc + fb * math.exp(-((w / vs) ** 2))) - damping * w) / inertia
            w = 0.0 if new * s <= 0.0 and abs(T) <= breakaway else new  # stops and holds at the reversal
        if (n + 1) % every == 0:
            out.append(w)
    return np.array(out)


@pytest.mark.parametrize("axis", [0, 2], ids=["x", "z"])
def test_held_below_breakaway_where_coulomb_alone_would_slide(axis):
    torque = 0.75 * (F_C + F_B)  # above the Coulomb level, below the breakaway
    push = DisturbanceParams(torque_body=tuple(torque if i == axis else 0.0 for i in range(3)))
    held = twin_axis(axis_plant(axis), axis, push, 2.0)
    assert np.abs(held).max() < 1e-5  # MuJoCo's soft constraint creeps at ~5e-6 rad/s
    coulomb = twin_axis(axis_plant(axis, fb=0.0), axis, push, 2.0)
    np.testing.assert_allclose(coulomb[-1], 2.0 * (torque - F_C) / J[axis], rtol=1e-6)


@pytest.mark.parametrize("axis", [0, 2], ids=["x", "z"])
def test_released_above_breakaway_and_sliding_at_the_coulomb_level(axis):
    torque = 1.25 * (F_C + F_B)
    push = DisturbanceParams(torque_body=tuple(torque if i == axis else 0.0 for i in range(3)))
    twin = twin_axis(axis_plant(axis), axis, push, 3.0)
    hand = hand_axis(J[axis], lambda t: torque, F_C, F_B, V_S, 3.0)
    assert twin[-1] > 0.5  # released
    np.testing.assert_allclose(twin, hand, atol=2e-3 * hand.max())
    # fast against v_s: the net friction is the Coulomb level (the excess given back entirely)
    accel = (twin[-1] - twin[-101]) / 0.2
    np.testing.assert_allclose(accel, (torque - F_C) / J[axis], rtol=1e-6)


def test_a_torque_that_cannot_start_the_motion_keeps_it_going():
    """Hysteresis: below breakaway from rest it holds, from a sliding start it accelerates at (T - F_c) / J."""
    torque = 0.75 * (F_C + F_B)
    push = DisturbanceParams(torque_body=(0.0, 0.0, torque))
    twin = twin_axis(axis_plant(2), 2, push, 2.0, omega0=0.5)
    hand = hand_axis(J[2], lambda t: torque, F_C, F_B, V_S, 2.0, omega0=0.5)
    np.testing.assert_allclose(twin, hand, rtol=1e-3)


def test_coasting_to_rest_then_stuck_against_a_hand_integration():
    """From 0.5 rad/s with no torque: decelerates by F(w) / J, the Stribeck rise near rest included, and stays."""
    twin = twin_axis(axis_plant(2, damping=0.01), 2, DisturbanceParams(), 4.0, omega0=0.5)
    hand = hand_axis(J[2], lambda t: 0.0, F_C, F_B, V_S, 4.0, omega0=0.5, damping=0.01)
    np.testing.assert_allclose(twin, hand, atol=1e-3)
    stop_twin, stop_hand = np.argmax(twin < 1e-6), np.argmax(hand == 0.0)
    assert abs(stop_twin - stop_hand) <= 2  # periods of 2 ms
    assert np.abs(twin[stop_twin:]).max() < 1e-6  # no reversal


def test_stick_slip_under_a_sinusoid_with_a_disturbance_and_stiction_adding():
    """A sinusoid above breakaway: slip, stop, stick while |T| < F_c + F_b, slip back; the disturbance
    and the Stribeck excess share qfrc_applied."""
    a, w = 0.05, 2.0
    push = DisturbanceParams(sinusoid_amplitude=(0.0, 0.0, a), sinusoid_frequency=w)
    twin = twin_axis(axis_plant(2), 2, push, 7.0)
    hand = hand_axis(J[2], lambda t: a * math.sin(w * t), F_C, F_B, V_S, 7.0)
    np.testing.assert_allclose(twin, hand, atol=0.01 * np.abs(hand).max())
    stuck_twin, stuck_hand = np.abs(twin) < 1e-5, hand == 0.0
    switches = np.flatnonzero(np.diff(stuck_hand.astype(int)))
    assert switches.size >= 7  # stick, slip, stick, ... (0.26 s stuck in every half period of 1.57 s)
    assert np.mean(stuck_twin != stuck_hand) < 0.01


def test_stribeck_excess_is_the_breakaway_level_above_the_curve():
    """F_s - F(v) along the motion, computed here from the law itself."""
    for v in (-0.3, -0.05, -1e-3, 0.0, 1e-3, 0.02, 0.05, 0.3):
        expected = math.copysign((F_C + F_B) - (F_C + F_B * math.exp(-((v / V_S) ** 2))), v) if v else 0.0
        assert loop.stribeck_excess(v, F_B, 1.0 / V_S**2) == pytest.approx(expected, rel=1e-12, abs=1e-18)


# -- per-rotor thrust gain -----------------------------------------------------------------------------


def test_thrust_gains_give_eq2s_torques_rotor_by_rotor():
    """tau_x = b l Kv^2 (g4 V4^2 - g2 V2^2), tau_y = b l Kv^2 (g3 V3^2 - g1 V1^2),
    tau_z = d Kv^2 (g1 V1^2 - g2 V2^2 + g3 V3^2 - g4 V4^2), by hand, against MuJoCo's actuator torques."""
    gains = (1.04, 0.97, 0.95, 1.02)
    p = PlantParams(rotor_inertia=0.0, thrust_gain=gains)
    config = RunConfig(plant=p)
    plant = build_plant(p, config.rates)
    b, d, kv, l = p.thrust_coef, p.drag_coef, p.voltage_const, p.arm_length
    g = np.array(gains)
    for volts in (np.array([3.0, 7.5, 12.0, 5.0]), np.array([9.0, 4.0, 9.0, 4.0])):
        data = plant.new_data()
        loop.apply(data.ctrl, volts, 0, binding.run_params(config), binding.initial_run_state(config, np.zeros(3)))
        mujoco.mj_forward(plant.model, data)
        s = g * volts**2
        tau = np.array([b * l * kv**2 * (s[3] - s[1]), b * l * kv**2 * (s[2] - s[0]), d * kv**2 * (s[0] - s[1] + s[2] - s[3])])
        np.testing.assert_allclose(data.qfrc_actuator[0:3], tau, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(data.actuator_force[list(plant.thrust_actuators)], b * kv**2 * s, rtol=1e-12)
    # equal front/back and equal left/right voltages (a yaw command): pitch moves by b l Kv^2 (g3 - g1) V^2
    assert abs(data.qfrc_actuator[1] - b * l * kv**2 * (g[2] - g[0]) * 81.0) < 1e-12
    assert data.qfrc_actuator[1] < 0  # g1 > g3: the back rotor (+x_B) pushes harder


def test_rotor_positions_and_signs_are_those_the_gains_follow():
    assert ROTOR_DIRECTIONS == ((1.0, 0.0), (0.0, -1.0), (-1.0, 0.0), (0.0, 1.0)) and ROTOR_YAW_SIGNS == (1.0, -1.0, 1.0, -1.0)


# -- the motors' slew limit ----------------------------------------------------------------------------


def test_slew_limit_ramps_the_motors_from_rest_by_hand():
    """From rest, W_k = min(V, k S dt) per period up, max(V, W_{k-1} - S dt) down; the thrust follows W^2."""
    slew_V_s = 400.0  # 0.8 V per 2 ms period
    p = PlantParams(rotor_inertia=0.0, motor_slew_V_s=slew_V_s)
    config = RunConfig(plant=p)
    plant = build_plant(p, config.rates)
    data = plant.new_data()
    run_params, run_state = binding.run_params(config), binding.initial_run_state(config, np.zeros(3))
    step = slew_V_s * config.rates.control_dt
    commands = np.array([[6.0, 0.5, 0.0, 20.0]] * 12 + [[0.0, 0.5, 3.0, 0.0]] * 30)
    w_hand = np.zeros(4)
    for v in commands:
        loop.apply(data.ctrl, v, 0, run_params, run_state)
        w_hand = np.clip(v, w_hand - step, w_hand + step)
        mujoco.mj_forward(plant.model, data)
        np.testing.assert_allclose(data.actuator_force[:4], p.thrust_coef * p.voltage_const**2 * w_hand**2, rtol=1e-12, atol=1e-15)
    assert w_hand[0] == 0.0 and w_hand[3] == 0.0  # 20 V fell to 0 V in 25 periods


def test_slew_limit_at_zero_volts_changes_the_closed_loop_and_off_is_the_twin_of_before():
    config = base_config(duration=2.0)
    base = simulate(config)
    assert (base.voltage_V == 0.0).any(axis=1).mean() > 0.05  # the LQR asks for 0 V on some motor
    slow = simulate(dataclasses.replace(config, plant=dataclasses.replace(config.plant, motor_slew_V_s=100.0)))
    assert np.abs(slow.euler_deg - base.euler_deg).max() > 0.1


def test_the_open_loop_replay_starts_slewing_motors_where_the_log_left_them(tmp_path):
    """identify's and compare's windows from the twin's own true state at each start: the motors' slew
    state follows the log's voltages before the window, so the replay is the log's run (the encoders'
    rounding apart); a replay that ignored the slew state would not be."""
    from hover_twin.identify.rollout import Windows
    from hover_twin.logs import read_log
    from hover_twin.quat import to_euler_array

    folder, truth = rig_log(tmp_path / "quarc", dict(motor_time_constant=0.03, motor_slew_V_s=60.0), duration=3.0)
    r = simulate(truth)
    w = Windows(read_log(folder), truth, length=100, lead_in=50)
    local = np.column_stack([to_euler_array(r.quat_wxyz[w.starts]), r.omega_B[w.starts]])
    err = w.residual_deg(truth.plant, local)
    assert np.sqrt(np.mean(err**2)) < 0.02  # 0.0127 deg RMS: the encoders' rounding alone
    unaware = w.residual_deg(dataclasses.replace(truth.plant, motor_slew_V_s=1e9), local)
    assert np.sqrt(np.mean(unaware**2)) > 0.05


# -- off by default: bit for bit -----------------------------------------------------------------------


def test_keys_off_are_the_twin_of_before_bit_for_bit():
    off = dict(joint_breakaway=(0.0, 0.0, 0.0), stribeck_speed=0.3, thrust_gain=(1.0, 1.0, 1.0, 1.0), motor_slew_V_s=0.0)
    for config in (base_config(duration=1.0), dataclasses.replace(RunConfig(), scenario=dataclasses.replace(RunConfig().scenario, duration=1.0))):
        rig = dataclasses.replace(config.plant, joint_friction=(0.01, 0.02, 0.01), joint_damping=(0.01, 0.0, 0.02))
        push = DisturbanceParams(torque_body=(0.01, -0.02, 0.005), gust_std=(0.01, 0.01, 0.0))
        for plant in (config.plant, rig):
            a = simulate(dataclasses.replace(config, plant=plant, disturbance=push))
            b = simulate(dataclasses.replace(config, plant=dataclasses.replace(plant, **off), disturbance=push))
            assert a.n == config.n_periods and np.array_equal(a.raw, b.raw)
    np.testing.assert_array_equal(binding.run_params(RunConfig())[[loop.R_STICTION, loop.R_SLEW]], 0.0)


@pytest.mark.parametrize(
    "key, value, words",
    [
        ("joint_breakaway", (0.0, -0.01, 0.0), "plant.joint_breakaway"),
        ("stribeck_speed", 0.0, "plant.stribeck_speed"),
        ("thrust_gain", (1.0, 1.0, 0.0, 1.0), "plant.thrust_gain[2]"),
        ("thrust_gain", (1.0, 1.0, 1.0), "plant.thrust_gain"),
        ("motor_slew_V_s", -1.0, "plant.motor_slew_V_s"),
    ],
)
def test_bad_values_are_refused_by_name(key, value, words):
    with pytest.raises(ParameterError, match=words.replace("[", r"\[")):
        PlantParams(**{key: value})


# -- fitted back from a QUARC folder of a twin with a hidden value ------------------------------------


@pytest.mark.parametrize(
    "truth, keys, max_relative",
    [
        (dict(joint_friction=(0.02, 0.015, 0.01), joint_breakaway=(0.02, 0.015, 0.01)), ("joint_friction", "joint_breakaway"), 0.05),
        (dict(thrust_gain=(1.05, 0.97, 0.94, 1.03)), ("thrust_gain",), 0.02),
        (dict(motor_slew_V_s=60.0, joint_friction=(0.01, 0.01, 0.01)), ("motor_slew_V_s",), 0.15),
    ],
    ids=["stiction", "thrust_gain", "slew"],
)
def test_closed_loop_fit_of_a_quarc_folder_brings_the_hidden_key_back(tmp_path, truth, keys, max_relative):
    folder, config = rig_log(tmp_path / "quarc", truth)
    base = base_config()
    given = {k: v for k, v in truth.items() if k not in keys}  # the keys not fitted at their truth
    ident = identify_plant(folder, dataclasses.replace(base, plant=dataclasses.replace(base.plant, **given)), keys)
    r = ident.result
    assert r.method == "closed-loop"
    lo, hi = r.interval
    for name, t, e, a, b in zip(r.names, r.parameterization.values(config.plant), r.estimate, lo, hi):
        assert a <= t <= b, f"{name}: truth {t:.6g} outside the 95 % interval [{a:.6g}, {b:.6g}]"
        assert abs(e - t) <= max_relative * abs(t), f"{name}: estimate {e:.6g}, truth {t:.6g}"
    assert r.rms_deg < r.rms_base_deg


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--fit", "thrust_coef,drag_coef,thrust_gain"], "thrust_gain with both thrust_coef and drag_coef"),
    ],
)
def test_identify_refuses_what_it_cannot_fit_in_one_line(tmp_path, capsys, extra, words):
    from hover_twin.cli import main

    folder, _ = rig_log(tmp_path / "quarc", {}, duration=2.0)
    assert main(["identify", str(folder), *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("hover-twin: error: ") and words in err, err

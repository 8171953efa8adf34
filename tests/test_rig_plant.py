"""A real rig's own plant keys (CONVENTIONS.md, "A real rig's own effects"), each against an
independent computation that does not use MuJoCo: joint friction (a stiction band per body axis),
viscous joint damping (exp(-c t / J)), a centre-of-mass offset (gravity torque r x m g_B, the inertia
about the pivot, a free swing against scipy's rigid-body integration), and the thrust curve
F = b Kv^2 s (s + c), s = max(V - V0, 0). The defaults (all zero) leave the twin as it was, and
every driver (single run, batch) sees the keys alike.

Each bound below was broken once on purpose (a sign or a factor in the test's reference) and failed.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from hover_twin.config import build_config
from hover_twin.core import binding, loop
from hover_twin.core.actuator import effective_voltage
from hover_twin.core.batch import group_key, run_batch
from hover_twin.inertia import mass_matrix_inertia
from hover_twin.params import IDEAL_OVERRIDES, ParameterError, PlantParams, RateParams, RunConfig, ScenarioParams
from hover_twin.plant import build_plant
from hover_twin.core.simulation import simulate

RATES = RateParams()
DT = RATES.physics_dt
FREE = dict(rotor_inertia=0.0, tilt_limit_deg=math.inf)  # no rotor bodies, no tilt limit: the bare frame
MASS_KG, G = 2.85, 9.81

# CONVENTIONS.md rotor table, written out here (not taken from hover_twin.plant): position / l, yaw sign
ROTOR_POS = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
ROTOR_YAW = (+1.0, -1.0, +1.0, -1.0)


# --------------------------------------------------------------------------------------- helpers


def free_plant(**kw):
    return build_plant(PlantParams(**{**FREE, **kw}), RATES)


def quat_zyx(roll_deg, pitch_deg, yaw_deg) -> np.ndarray:
    """q = q_z(yaw) q_y(pitch) q_x(roll), wxyz (scipy, not hover_twin.quat)."""
    return Rotation.from_euler("ZYX", [yaw_deg, pitch_deg, roll_deg], degrees=True).as_quat(scalar_first=True)


def rotation_angle_deg(q) -> float:
    return math.degrees(2.0 * math.acos(min(1.0, abs(q[0]))))


def spin(plant, torque_B=(0.0, 0.0, 0.0), omega0=(0.0, 0.0, 0.0), seconds=1.0, every=None):
    """Step the frame from identity with a constant body torque (qfrc_applied) and ctrl 0.

    Returns (quat, omega) at the end, and the rates every ``every`` steps if asked."""
    model = plant.model
    data = plant.new_data()
    data.qvel[0:3] = omega0
    data.ctrl[:] = 0.0
    trace = []
    for k in range(int(round(seconds / DT))):
        data.qfrc_applied[0:3] = torque_B  # body axes: the ball dofs act in the child frame
        mujoco.mj_step(model, data)
        if every and (k + 1) % every == 0:
            trace.append((data.time, *data.qvel[0:3]))
    assert not any(w.number for w in data.warning), "MuJoCo warned"
    return data.qpos[0:4].copy(), data.qvel[0:3].copy(), np.array(trace)


# -------------------------------------------------------------------------- 1. friction: a stiction band

FRICTION = (0.012, 0.02, 0.035)  # N m, different per axis


@pytest.mark.parametrize("axis", [0, 1, 2], ids="xyz")
@pytest.mark.parametrize("rotors", [False, True], ids=["no-rotors", "default-rotors"])
def test_a_torque_inside_the_friction_band_holds_the_frame_one_above_turns_it(axis, rotors):
    params = PlantParams(joint_friction=FRICTION, tilt_limit_deg=math.inf, **({} if rotors else {"rotor_inertia": 0.0}))
    plant = build_plant(params, RATES)
    j = params.inertia[axis]  # independent of MuJoCo: the inertia the motion sees (the servos hold the rotors' spin)
    f = FRICTION[axis]

    torque = np.zeros(3)
    torque[axis] = 0.6 * f
    for sign in (1.0, -1.0):
        q, w, _ = spin(plant, sign * torque, seconds=1.0)
        assert rotation_angle_deg(q) < 0.01, f"60 % of the band moved the frame {rotation_angle_deg(q):.4f} deg"

    torque[axis] = 1.5 * f
    seconds = 0.5
    q, w, trace = spin(plant, -torque, seconds=seconds, every=50)
    alpha = -(1.5 * f - f) / j  # (tau - f) / J, the friction opposing the motion
    # the rate grows linearly (after the first steps that leave the band): fit its slope
    t, rate = trace[:, 0], trace[:, 1 + axis]
    slope = np.polyfit(t, rate, 1)[0]
    # measured: exact to 1e-14 once sliding; 5e-4 still sees the rotors' 4 J_r (0.1 %) in the wrong place
    assert slope == pytest.approx(alpha, rel=5e-4)
    assert rate[-1] == pytest.approx(alpha * seconds, rel=5e-4)
    others = [i for i in range(3) if i != axis]
    assert np.max(np.abs(w[others])) < 1e-6 * abs(w[axis])


def test_friction_on_one_axis_leaves_the_others_free():
    """Friction only about x: a torque at 60 % of the x band holds x and turns y and z with tau / J."""
    f = 0.02
    params = PlantParams(joint_friction=(f, 0.0, 0.0), **FREE)
    plant = build_plant(params, RATES)
    j = np.array(params.inertia)
    tau = 0.6 * f
    for axis in range(3):
        torque = np.zeros(3)
        torque[axis] = tau
        q, w, _ = spin(plant, torque, seconds=0.5)
        if axis == 0:
            assert rotation_angle_deg(q) < 0.01
        else:
            assert w[axis] == pytest.approx(tau / j[axis] * 0.5, rel=1e-3)


# ------------------------------------------------------------------------------ 2. viscous damping

DAMPING = (0.02, 0.035, 0.06)  # N m s/rad, different per axis


@pytest.mark.parametrize("axis", [0, 1, 2], ids="xyz")
def test_free_spin_down_decays_as_exp_of_minus_c_t_over_j(axis):
    params = PlantParams(joint_damping=DAMPING, **FREE)
    plant = build_plant(params, RATES)
    j = params.inertia[axis]
    c = DAMPING[axis]
    omega0 = np.zeros(3)
    omega0[axis] = 1.5
    _, w, trace = spin(plant, omega0=omega0, seconds=2.0, every=100)
    t, rate = trace[:, 0], trace[:, 1 + axis]
    expected = 1.5 * np.exp(-c * t / j)
    assert expected[-1] < 0.5 * 1.5  # the decay is well visible: a wrong c cannot pass
    np.testing.assert_allclose(rate, expected, rtol=0.01)
    others = [i for i in range(3) if i != axis]
    assert np.max(np.abs(w[others])) < 1e-9


def test_damping_on_one_axis_leaves_the_others_undamped():
    params = PlantParams(joint_damping=(0.05, 0.0, 0.0), **FREE)
    plant = build_plant(params, RATES)
    for axis, decays in ((0, True), (1, False), (2, False)):
        omega0 = np.zeros(3)
        omega0[axis] = 1.0
        _, w, _ = spin(plant, omega0=omega0, seconds=1.0)
        if decays:
            assert w[axis] == pytest.approx(math.exp(-0.05 / params.inertia[0]), rel=0.01)
        else:
            assert w[axis] == pytest.approx(1.0, abs=1e-9)


# ----------------------------------------------------------------------- 3. centre-of-mass offset

OFFSET = (0.004, -0.003, 0.002)  # m, body axes


def gravity_torque_B(r, quat_wxyz) -> np.ndarray:
    """r x (m g_B), g_B = R^T (0, 0, -g), R rotating B into W (scipy, scalar first)."""
    rot = Rotation.from_quat(quat_wxyz, scalar_first=True).as_matrix()
    g_b = rot.T @ np.array([0.0, 0.0, -G])
    return np.cross(np.asarray(r), MASS_KG * g_b)


@pytest.mark.parametrize("offset", [OFFSET, (0.0, 0.0, -0.005), (0.01, 0.0, 0.0)], ids=["xyz", "below", "x"])
def test_gravity_torque_of_an_offset_centre_is_r_cross_m_g_body(offset):
    plant = free_plant(com_offset=offset)
    model, data = plant.model, plant.new_data()
    for attitude in [(10.0, -7.0, 40.0), (-20.0, 15.0, -120.0), (0.0, 0.0, 0.0), (5.0, 0.0, 0.0)]:
        q = quat_zyx(*attitude)
        data.qpos[0:4] = q
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        # M qacc + qfrc_bias = qfrc_applied + ...: the gravity torque is minus the bias at rest
        np.testing.assert_allclose(-data.qfrc_bias[0:3], gravity_torque_B(offset, q), rtol=1e-9, atol=1e-12)
    # the sign, once more by hand: a centre below the pivot, rolled +10 deg, is pulled back (tau_x < 0)
    if offset == (0.0, 0.0, -0.005):
        data.qpos[0:4] = quat_zyx(10.0, 0.0, 0.0)
        mujoco.mj_forward(model, data)
        expected = -MASS_KG * G * 0.005 * math.sin(math.radians(10.0))
        assert -data.qfrc_bias[0] == pytest.approx(expected, rel=1e-9)
        assert data.qacc[0] < 0


@pytest.mark.parametrize("rotors", [False, True], ids=["no-rotors", "default-rotors"])
def test_inertia_about_the_pivot_stays_inertia_with_an_offset(rotors):
    params = PlantParams(com_offset=OFFSET, **({"rotor_inertia": 0.0} if not rotors else {}))
    plant = build_plant(params, RATES)
    model, data = plant.model, plant.new_data()
    data.qpos[0:4] = quat_zyx(10.0, -7.0, 40.0)
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    np.testing.assert_allclose(full[0:3, 0:3], np.diag(mass_matrix_inertia(params)), rtol=0, atol=1e-9)
    # the whole moving mass sits at the offset (rotors included)
    assert model.body_subtreemass[plant.frame_body] == pytest.approx(MASS_KG, rel=1e-12)
    com_b = data.xmat[plant.frame_body].reshape(3, 3).T @ (data.subtree_com[plant.frame_body] - data.xpos[plant.frame_body])
    np.testing.assert_allclose(com_b, OFFSET, atol=1e-12)


def rigid_body_swing(j, r, q0, seconds, t_eval):
    """J w_dot = r x m g_B - w x J w, q_dot = 1/2 q (x) [0, w]; J diagonal about the pivot."""
    j = np.asarray(j)

    def rhs(_, y):
        q, w = y[:4], y[4:]
        qn = q / np.linalg.norm(q)
        torque = gravity_torque_B(r, qn)
        w_dot = (torque - np.cross(w, j * w)) / j
        qw, qx, qy, qz = q
        wx, wy, wz = w
        q_dot = 0.5 * np.array(
            [-qx * wx - qy * wy - qz * wz, qw * wx + qy * wz - qz * wy, qw * wy - qx * wz + qz * wx, qw * wz + qx * wy - qy * wx]
        )
        return np.concatenate([q_dot, w_dot])

    y0 = np.concatenate([q0, np.zeros(3)])
    sol = solve_ivp(rhs, (0.0, seconds), y0, t_eval=t_eval, method="DOP853", rtol=1e-11, atol=1e-12)
    assert sol.success
    q = sol.y[:4].T
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_free_swing_with_an_offset_matches_a_rigid_body_integration():
    offset = (0.003, -0.002, -0.005)  # below the pivot: a pendulum, period ~4 s about x and y
    params = PlantParams(com_offset=offset, **FREE)
    plant = build_plant(params, RATES)
    model, data = plant.model, plant.new_data()
    q0 = quat_zyx(5.0, 0.0, 0.0)
    data.qpos[0:4] = q0
    data.ctrl[:] = 0.0
    n = int(round(2.0 / DT))
    every = 50
    t_eval, mj = [], []
    for k in range(1, n + 1):
        mujoco.mj_step(model, data)
        if k % every == 0:
            t_eval.append(data.time)
            mj.append(data.qpos[0:4].copy())
    mj = np.array(mj)
    ref = rigid_body_swing(params.inertia, offset, q0, 2.0, np.array(t_eval))
    diff_deg = np.degrees(2.0 * np.arccos(np.clip(np.abs(np.sum(mj * ref, axis=1)), 0.0, 1.0)))
    moved_deg = np.degrees(2.0 * np.arccos(np.clip(np.abs(ref @ q0), 0.0, 1.0)))
    assert moved_deg.max() > 5.0  # it really swings (to about -5 deg roll)
    assert diff_deg.max() < 0.1, f"max {diff_deg.max():.4f} deg"


def test_a_physically_impossible_offset_is_refused():
    with pytest.raises(ParameterError, match=r"plant\.com_offset") as exc:
        PlantParams(com_offset=(0.0, 0.0, 0.02))  # a flat frame: J_x + J_y - J_z leaves no room for 2 cm in z
    assert exc.value.key == "plant.com_offset"
    with pytest.raises(ParameterError, match=r"plant\.com_offset"):
        PlantParams(com_offset=(0.06, 0.0, 0.0))  # beyond the rig
    with pytest.raises(ParameterError, match=r"plant\.com_offset"):
        PlantParams(com_offset=(0.0, math.nan, 0.0))
    PlantParams(com_offset=(0.0, 0.0, 0.005))  # a small one is fine


# --------------------------------------------------------------------------------- 4. thrust curve

V0, C = 0.8, 3.0  # dead zone and linear term, V


def curve(v, v0, c):
    s = np.maximum(np.asarray(v, dtype=float) - v0, 0.0)
    return s * (s + c)  # the square of the effective voltage


def test_effective_voltage_is_sqrt_of_s_times_s_plus_c():
    volts = np.concatenate([[0.0, 0.5, 0.8, 0.80001, 1.0], np.linspace(0.0, 24.0, 97), [2.0 / 3.0, 23.999]])
    for v0, c in [(V0, C), (0.0, C), (V0, 0.0), (1.7, 0.3)]:
        got = np.array([effective_voltage(v, v0, c) for v in volts])
        np.testing.assert_allclose(got, np.sqrt(curve(volts, v0, c)), rtol=1e-14, atol=0)
    # eq. (2): V itself, bit for bit
    for v in volts:
        assert effective_voltage(v, 0.0, 0.0) == v


@pytest.mark.parametrize("rotors", [False, True], ids=["no-rotors", "default-rotors"])
def test_apply_drives_thrust_and_yaw_torque_along_the_curve(rotors):
    plant_params = PlantParams(thrust_deadzone_V=V0, thrust_linear_V=C, **({"rotor_inertia": 0.0} if not rotors else {}))
    config = RunConfig(plant=plant_params)
    plant = build_plant(plant_params, config.rates)
    model = plant.model
    run_params = binding.run_params(config)
    b, d, kv, l = plant_params.thrust_coef, plant_params.drag_coef, plant_params.voltage_const, plant_params.arm_length

    volts = np.array([0.5, 3.0, 7.5, 12.0])  # the first inside the dead zone
    data = plant.new_data()
    assert loop.apply(data.ctrl, volts, 0, run_params, binding.initial_run_state(RunConfig(), np.zeros(3))) == 0
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.actuator_force[list(plant.thrust_actuators)], b * kv**2 * curve(volts, V0, C), rtol=1e-12)
    assert data.actuator_force[plant.thrust_actuators[0]] == 0.0
    if rotors:  # the spin servos are set to Kv times the effective voltage
        np.testing.assert_allclose(data.ctrl[4:8], np.sqrt(curve(volts, V0, C)), rtol=1e-14)

    if rotors:
        return  # the frame's torque below without the spin servos' share (test_physics separates them)
    for i in range(4):
        one = np.zeros(4)
        one[i] = volts[2]
        data = plant.new_data()
        loop.apply(data.ctrl, one, 0, run_params, binding.initial_run_state(config, np.zeros(3)))
        mujoco.mj_forward(model, data)
        force = b * kv**2 * curve(one[i], V0, C)
        torque = np.cross(l * np.array(ROTOR_POS[i]), [0.0, 0.0, force])
        torque[2] = ROTOR_YAW[i] * d * kv**2 * curve(one[i], V0, C)
        np.testing.assert_allclose(data.qfrc_actuator[0:3], torque, rtol=1e-12, atol=1e-15)


# -------------------------------------------------------------------------------- 5. the defaults

NEW_KEYS = ("joint_damping", "joint_friction", "com_offset", "thrust_deadzone_V", "thrust_linear_V")
RIG = dict(joint_damping=(0.01, 0.02, 0.03), joint_friction=(0.012, 0.015, 0.02), com_offset=(0.001, -0.002, -0.001),
           thrust_deadzone_V=0.3, thrust_linear_V=2.0)  # fmt: skip


def short(plant: PlantParams | None = None, duration: float = 2.0, **scenario) -> RunConfig:
    return RunConfig(plant=plant or PlantParams(), scenario=ScenarioParams.preset("pitch", duration=duration, **scenario))


def test_default_plant_is_the_ideal_rig():
    params = PlantParams()
    for key in NEW_KEYS:
        assert not np.any(getattr(params, key)), key
    assert params.ideal_thrust_curve
    plant = build_plant(params, RATES)
    model = plant.model
    np.testing.assert_array_equal(model.dof_damping[0:3], 0.0)
    np.testing.assert_array_equal(model.dof_frictionloss[0:3], 0.0)
    np.testing.assert_array_equal(model.body("hover").ipos, 0.0)
    np.testing.assert_array_equal(binding.run_params(RunConfig())[[loop.R_DEADZONE, loop.R_LINEAR]], 0.0)


def test_explicit_zeros_give_the_default_rows_bit_for_bit(default_run):
    """The default run (conftest: RunConfig(), 20 s, the paper's noise) against the same with the new keys
    written as zeros in a config document, on a model compiled for it (not the cached one)."""
    doc = {
        "plant": {"joint_damping": [0.0, 0.0, 0.0], "joint_friction": [0, 0, 0], "com_offset": [0.0, -0.0, 0.0],
                  "thrust_deadzone_V": 0.0, "thrust_linear_V": 0},
    }  # fmt: skip
    explicit = build_config(doc)
    assert all(not np.any(getattr(explicit.plant, k)) for k in NEW_KEYS)
    assert default_run.config == RunConfig() and default_run.n == 10_000
    b = simulate(explicit, plant=build_plant(explicit.plant, explicit.rates))
    np.testing.assert_array_equal(default_run.raw, b.raw)


def test_ideal_leaves_the_rig_keys_as_configured():
    config = short(PlantParams(**RIG))
    ideal = config.ideal()
    for key in NEW_KEYS:
        assert getattr(ideal.plant, key) == getattr(config.plant, key), key
    assert ideal.plant.rotor_inertia == 0.0 and ideal.sensor.noise == 0.0  # ideal() did run
    # the command line applies the same overrides before validation
    via_cli = build_config({"plant": {k: (list(v) if isinstance(v, tuple) else v) for k, v in RIG.items()}}, IDEAL_OVERRIDES)
    for key in NEW_KEYS:
        assert getattr(via_cli.plant, key) == RIG[key], key
    for key in NEW_KEYS:
        assert key not in IDEAL_OVERRIDES["plant"]


# --------------------------------------------------------------------- 6. every driver sees the keys


def test_single_and_batch_runs_see_the_rig_keys_alike():
    rig = short(PlantParams(joint_friction=(0.012, 0.015, 0.02), thrust_deadzone_V=0.3, thrust_linear_V=2.0), duration=1.0)
    default = short(duration=1.0)
    other = short(PlantParams(joint_damping=(0.02, 0.02, 0.05), com_offset=(0.002, 0.0, -0.002)), duration=1.0,
                  initial_euler_deg=(5.0, -5.0, 20.0))  # fmt: skip
    assert len({group_key(c) for c in (default, rig, other)}) == 1  # one batch, not three
    batch = run_batch([default, rig, other], nthread=2)
    for config, result in zip((default, rig, other), batch):
        alone = simulate(config)
        assert result.status.ok and alone.status.ok
        np.testing.assert_array_equal(result.raw, alone.raw)
    # and the keys do change the run
    assert not np.array_equal(batch[0].raw, batch[1].raw)
    assert np.max(np.abs(batch[0].euler_deg - batch[1].euler_deg)) > 0.05
    assert not np.array_equal(batch[0].raw, batch[2].raw)

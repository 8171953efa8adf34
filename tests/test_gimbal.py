"""The rig's gimbal (``[plant] joint = "gimbal"``): three hinges, yaw about the world's vertical, then
pitch, then roll, beside the default ball joint.

- Kinematics against MuJoCo's own: the frame's attitude and omega_B the compiled core reads from the
  hinges (``loop.pivot_state``) are MuJoCo's body orientation and body-frame angular velocity.
- The two joints against each other: with no friction the massless gimbal is the same rigid body, so
  the same rotor voltages give the same trajectories (small angles, with and without rotors).
- Against an independent computation at 30 deg: a hand-written Lagrangian of the frame on Z-Y-X
  hinges (numpy/scipy, no MuJoCo), with damping and Coulomb friction on the hinge coordinates and the
  gimbal's own inertia (``gimbal_inertia``: per-hinge terms of the kinetic energy); the
  ball joint's body-axis damping and friction (the same keys) give a trajectory that differs by far
  more than the tolerance, and matches the Lagrangian with the damping on omega_B instead.
- The encoders read the hinge angles, quantised (yaw beyond 180 deg too: the slip ring).
- Closed loop (the paper's controller and the LQR): deterministic, the batch's rows the single run's,
  and tracking like the ball joint's; the open-loop replay of ``identify`` from a gimbal run's state.
- Refusals in one line; with the default joint nothing changes (the rest of the suite pins that).

Breakages tried (each failed a test here): the hinge order in plant.GIMBAL_HINGES reversed (x, y, z),
a sign flipped in loop.gimbal_omega, joint_friction mapped to the hinges without reversing the
components, the encoders reading hinges as (yaw, pitch, roll) = (roll, pitch, yaw), the spin joints'
qpos read at 4 on the gimbal, gimbal_inertia's components not reversed onto the dofs.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from hover_twin import quat
from hover_twin.config import ConfigError, build_config, to_toml
from hover_twin.core import binding, loop
from hover_twin.core.batch import run_batch
from hover_twin.params import DisturbanceParams, ParameterError, PlantParams, RateParams, RunConfig, ScenarioParams, SensorParams
from hover_twin.plant import build_plant, gimbal_state
from hover_twin.result import COL_QUAT, COL_VOLTAGE
from hover_twin.core.simulation import simulate

FREE = dict(rotor_inertia=0.0, tilt_limit_deg=math.inf)  # the bare frame, no tilt limit
INERTIA = np.array([0.0552, 0.0552, 0.110])  # kg m^2, PlantParams' default, written out
# eq. (2) written out (CONVENTIONS.md), not taken from the code: body torque of V_i^2
B_KV2, D_KV2, ARM = 3.935e-6 * 54.945**2, 1.193e-7 * 54.945**2, 0.197


def body_torque(v_sq):
    v1, v2, v3, v4 = v_sq
    return np.array([B_KV2 * ARM * (v4 - v2), B_KV2 * ARM * (v3 - v1), D_KV2 * (v1 - v2 + v3 - v4)])


def zyx_quat(roll, pitch, yaw):
    """q = q_z(yaw) q_y(pitch) q_x(roll), wxyz, by scipy."""
    return Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat(scalar_first=True)


def angle_deg(a, b) -> float:
    """The angle of the rotation between two quat_wxyz (scipy's, accurate near 0)."""
    r = Rotation.from_quat(a, scalar_first=True).inv() * Rotation.from_quat(b, scalar_first=True)
    return math.degrees(r.magnitude())


def hinge_jacobian(q):
    """omega_B = J(q) q_dot for q = (yaw, pitch, roll), derived by hand: omega_B = e_x roll_dot +
    R_x(roll)^T (e_y pitch_dot + R_y(pitch)^T e_z yaw_dot)."""
    _, pitch, roll = q
    sp, cp, sr, cr = math.sin(pitch), math.cos(pitch), math.sin(roll), math.cos(roll)
    return np.array([[-sp, 0.0, 1.0], [sr * cp, cr, 0.0], [cr * cp, -sr, 0.0]])


# ------------------------------------------------------------------------------- layout, keys, refusals


def test_the_gimbal_plant_has_three_hinges_then_the_rotors_and_its_keys_per_hinge():
    damping, friction = (0.01, 0.02, 0.03), (0.004, 0.005, 0.006)  # roll, pitch, yaw hinge
    p = build_plant(PlantParams(joint="gimbal", joint_damping=damping, joint_friction=friction), RateParams())
    m = p.model
    assert (m.nq, m.nv, m.njnt) == (7, 7, 7) and p.gimbal and p.pivot_nq == 3
    assert [int(t) for t in m.jnt_type[:3]] == [mujoco.mjtJoint.mjJNT_HINGE] * 3
    np.testing.assert_array_equal(m.jnt_axis[:3], [[0, 0, 1], [0, 1, 0], [1, 0, 0]])  # yaw, pitch, roll
    assert p.spin_qpos == (3, 4, 5, 6) and p.spin_dof == (3, 4, 5, 6)
    np.testing.assert_array_equal(m.dof_damping[:3], damping[::-1])  # dofs yaw, pitch, roll
    np.testing.assert_array_equal(m.dof_frictionloss[:3], friction[::-1])
    bare = build_plant(PlantParams(joint="gimbal", **FREE), RateParams()).model
    assert (bare.nq, bare.nv) == (3, 3)


def test_the_joint_key_in_a_config_file_and_its_refusals():
    assert "\njoint =" not in to_toml(RunConfig(), later_at_default=False)  # the default leaves plan hashes as they were
    config = build_config(overrides={"plant": {"joint": "gimbal"}})
    assert config.plant.joint == "gimbal" and 'joint = "gimbal"' in to_toml(config)
    with pytest.raises((ParameterError, ConfigError), match=r"plant.joint: expected one of ball, gimbal"):
        build_config(overrides={"plant": {"joint": "hinge"}})
    with pytest.raises(ParameterError, match=r'^disturbance: .*gimbal'):
        RunConfig(plant=PlantParams(joint="gimbal"), disturbance=DisturbanceParams(torque_body=(0.01, 0.0, 0.0)))


def test_a_bad_joint_on_the_command_line_exits_2_with_one_line(tmp_path, capsys):
    from hover_twin.cli import main

    path = tmp_path / "bad.toml"
    path.write_text('[plant]\njoint = "cardan"\n')
    out = tmp_path / "out.csv"
    assert main(["run", "--config", str(path), "--csv", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "plant.joint" in err and not out.exists()


# ------------------------------------------------------------------------------------------ kinematics


def test_the_attitude_and_omega_read_from_the_hinges_are_mujocos_own():
    p = build_plant(PlantParams(joint="gimbal"), RateParams())
    d = p.new_data()
    rng = np.random.default_rng(3)
    res = np.zeros(6)
    for _ in range(20):
        yaw, pitch, roll = rng.uniform(-3.0, 3.0), rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2)
        d.qpos[:3] = (yaw, pitch, roll)
        d.qvel[:] = rng.normal(0.0, 2.0, 7)
        mujoco.mj_forward(p.model, d)
        q, w = np.empty(4), np.empty(3)
        loop.pivot_state(d.qpos, d.qvel, True, q, w)
        assert angle_deg(q, d.xquat[p.frame_body]) < 1e-9 and angle_deg(q, zyx_quat(roll, pitch, yaw)) < 1e-9
        mujoco.mj_objectVelocity(p.model, d, mujoco.mjtObj.mjOBJ_BODY, p.frame_body, res, 1)  # local frame
        np.testing.assert_allclose(w, res[:3], rtol=0, atol=1e-12)
        hinges, rates = gimbal_state(np.array([roll, pitch, yaw]), w)  # and back
        np.testing.assert_allclose(hinges, d.qpos[:3], rtol=0, atol=0)
        np.testing.assert_allclose(rates, d.qvel[:3], rtol=0, atol=1e-12)


def test_the_encoders_read_the_hinge_angles_quantised():
    config = RunConfig(plant=PlantParams(joint="gimbal"), sensor=SensorParams(noise=0.0))
    rp = binding.run_params(config)
    assert rp[loop.R_GIMBAL] == 1.0 and binding.run_params(RunConfig())[loop.R_GIMBAL] == 0.0
    res = 2.0 * math.pi / 8192
    rng = np.random.default_rng(5)
    qvel = np.zeros(7)
    for _ in range(200):
        yaw, pitch, roll = rng.uniform(-9.0, 9.0), rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6)  # yaw: the slip ring
        qpos = np.array([yaw, pitch, roll, 0.0, 0.0, 0.0, 0.0])
        rs = binding.initial_run_state(config, np.zeros(3))
        loop.sense(0, qpos, np.ones(4), np.zeros(0), rp, rs)
        counts = [round(a / res) for a in (roll, pitch, yaw)]
        expected = zyx_quat(*(c * res for c in counts))
        assert angle_deg(rs[loop.S_SAMPLE : loop.S_SAMPLE + 4], expected) < 1e-7
        r, pt, y = quat.to_euler(*rs[loop.S_SAMPLE : loop.S_SAMPLE + 4])
        assert [round(r / res), round(pt / res)] == counts[:2] and (round(y / res) - counts[2]) % 8192 == 0


# ---------------------------------------------------------------------- dynamics: the joints against each other


def free_run(joint, rpy0, rate0_hinge, v_sq, seconds, physics_hz=1000.0, **plant):
    """Step a plant with constant thrust ctrl = V_i^2 (and spin servos at V_i) from Z-Y-X angles rpy0 and
    hinge rates rate0_hinge (yaw, pitch, roll rates); returns the frame's quat_wxyz and omega_B per step."""
    rates = RateParams(physics_hz=physics_hz, control_hz=physics_hz)
    p = build_plant(PlantParams(joint=joint, **plant), rates)
    d = p.new_data()
    roll, pitch, yaw = rpy0
    jac = hinge_jacobian((yaw, pitch, roll))
    if joint == "gimbal":
        d.qpos[:3], d.qvel[:3] = (yaw, pitch, roll), rate0_hinge
    else:
        d.qpos[:4], d.qvel[:3] = zyx_quat(roll, pitch, yaw), jac @ rate0_hinge
    for j, dof in enumerate(p.spin_dof):  # rotors at their servo's speed from the start
        d.qvel[dof] = (-1.0 if j % 2 == 0 else 1.0) * 54.945 * math.sqrt(v_sq[j]) - (jac @ rate0_hinge)[2]
    d.ctrl[:4] = v_sq
    if p.spin_actuators:
        d.ctrl[4:8] = np.sqrt(v_sq)
    quats, omegas = [], []
    q, w = np.empty(4), np.empty(3)
    for _ in range(int(round(seconds * physics_hz))):
        mujoco.mj_step(p.model, d)
        loop.pivot_state(d.qpos, d.qvel, joint == "gimbal", q, w)
        quats.append(q.copy())
        omegas.append(w.copy())
    assert not any(x.number for x in d.warning), "MuJoCo warned"
    return np.array(quats), np.array(omegas)


V_SQ = np.array([60.0, 40.0, 90.0, 20.0])  # V^2: a torque on every axis


@pytest.mark.parametrize("rotors", [False, True], ids=["bare-frame", "default-rotors"])
def test_at_small_angles_the_massless_gimbal_moves_as_the_ball_joint(rotors):
    """No friction: one rigid body in two sets of coordinates; the same voltages, the same motion to
    the integrators' error in either coordinates (first order in the step: 3.1e-4 deg after 0.3 s at
    1 kHz, 7.7e-5 deg at 4 kHz), while the frame turns by 4 deg."""
    plant = dict(tilt_limit_deg=math.inf) if rotors else FREE
    rpy0 = np.radians([2.0, -1.5, 3.0])
    qb, wb = free_run("ball", rpy0, np.zeros(3), V_SQ, 0.3, **plant)
    qg, wg = free_run("gimbal", rpy0, np.zeros(3), V_SQ, 0.3, **plant)
    assert angle_deg(qb[-1], zyx_quat(*rpy0)) > 3.5
    errors = [angle_deg(a, b) for a, b in zip(qb, qg)]
    assert max(errors) < 1e-3, max(errors)
    np.testing.assert_allclose(wg, wb, rtol=0, atol=3e-4)


def lagrangian(q0, qd0, tau_B, seconds, hinge_damping=None, hinge_friction=None, body_damping=None, hinge_inertia=None):
    """The frame on Z-Y-X hinges, q = (yaw, pitch, roll): L = 1/2 qd^T M(q) qd, M = J^T I J + diag(J_h);
    M qdd + Mdot qd - 1/2 d(qd^T M qd)/dq = J^T (tau_B - D_B omega_B) - D_h qd - F_h sign(qd)."""
    zero = np.zeros(3)
    hinge_damping = zero if hinge_damping is None else hinge_damping
    hinge_friction = zero if hinge_friction is None else hinge_friction
    body_damping = zero if body_damping is None else body_damping
    hinge_inertia = zero if hinge_inertia is None else hinge_inertia

    def mass(q):
        jac = hinge_jacobian(q)
        return jac.T @ np.diag(INERTIA) @ jac + np.diag(hinge_inertia)

    def rhs(_t, s):
        q, qd = s[:3], s[3:]
        h = 1e-6  # central differences of M: error ~1e-12, far below the tolerances
        dm = [(mass(q + h * e) - mass(q - h * e)) / (2 * h) for e in np.eye(3)]
        mdot = sum(dm[k] * qd[k] for k in range(3))
        dt_dq = np.array([0.5 * qd @ dm[k] @ qd for k in range(3)])
        jac = hinge_jacobian(q)
        force = jac.T @ (tau_B - body_damping * (jac @ qd)) - hinge_damping * qd - hinge_friction * np.sign(qd)
        return np.concatenate([qd, np.linalg.solve(mass(q), force - mdot @ qd + dt_dq)])

    sol = solve_ivp(rhs, (0.0, seconds), np.concatenate([q0, qd0]), method="DOP853", rtol=1e-11, atol=1e-12, dense_output=True)
    assert sol.success
    return sol


DAMPING = np.array([0.02, 0.03, 0.05])  # N m s/rad, components roll, pitch, yaw (x, y, z)
FRICTION = np.array([0.004, 0.006, 0.003])  # N m
HZ, T = 4000.0, 0.5  # MuJoCo's error is first order in the step: 0.018 deg at 1 kHz, 0.0044 deg at 4 kHz


def test_at_30_deg_the_gimbal_is_the_hand_written_lagrangian_with_hinge_damping_and_friction():
    rpy0 = np.radians([30.0, 30.0, 30.0])
    q0, qd0 = rpy0[::-1], np.array([0.8, -0.6, 0.9])  # yaw, pitch, roll and their rates (rad/s)
    tau = body_torque(V_SQ)
    ref = lagrangian(q0, qd0, tau, T, hinge_damping=DAMPING[::-1], hinge_friction=FRICTION[::-1])
    ts = np.linspace(0.0, T, 501)
    assert (np.sign(ref.sol(ts)[3:]) == np.sign(qd0)[:, None]).all()  # sliding all along: sign(qd) is the friction's
    qg, wg = free_run("gimbal", rpy0, qd0, V_SQ, T, HZ, joint_damping=tuple(DAMPING), joint_friction=tuple(FRICTION), **FREE)
    end = ref.y[:, -1]
    q_end = zyx_quat(end[2], end[1], end[0])
    assert angle_deg(q_end, zyx_quat(*rpy0)) > 10.0  # it moved
    assert angle_deg(qg[-1], q_end) < 0.01
    np.testing.assert_allclose(wg[-1], hinge_jacobian(end[:3]) @ end[3:], rtol=0, atol=3e-4)
    # the ball joint with the same keys damps and brakes omega_B's components instead: a real difference
    qb, _ = free_run("ball", rpy0, qd0, V_SQ, T, HZ, joint_damping=tuple(DAMPING), joint_friction=tuple(FRICTION), **FREE)
    assert angle_deg(qb[-1], qg[-1]) > 1.0  # measured 1.89 deg, 100 times the gimbal's error


def test_at_30_deg_the_ball_joints_damping_is_the_lagrangian_with_damping_on_omega_B():
    rpy0 = np.radians([30.0, 30.0, 30.0])
    q0, qd0 = rpy0[::-1], np.array([0.8, -0.6, 0.9])
    ref = lagrangian(q0, qd0, body_torque(V_SQ), T, body_damping=DAMPING)
    qb, _ = free_run("ball", rpy0, qd0, V_SQ, T, HZ, joint_damping=tuple(DAMPING), **FREE)
    end = ref.y[:, -1]
    assert angle_deg(qb[-1], zyx_quat(end[2], end[1], end[0])) < 0.01
    hinge = lagrangian(q0, qd0, body_torque(V_SQ), T, hinge_damping=DAMPING[::-1]).y[:, -1]
    assert angle_deg(zyx_quat(hinge[2], hinge[1], hinge[0]), zyx_quat(end[2], end[1], end[0])) > 0.5


# ---------------------------------------------------------------------------------------- closed loop


def gimbal_config(controller: str, **kw) -> RunConfig:
    base = RunConfig(scenario=ScenarioParams.preset("pitch", duration=6.0), **kw)
    base = dataclasses.replace(base, controller=dataclasses.replace(base.controller, name=controller))
    return dataclasses.replace(base, plant=dataclasses.replace(base.plant, joint="gimbal"))


@pytest.mark.parametrize("controller", ["paper", "lqr"])
def test_closed_loop_on_the_gimbal_is_deterministic_and_tracks_like_the_ball_joint(controller):
    config = gimbal_config(controller)
    a, b = simulate(config), simulate(config)
    assert a.status.ok and a.n == config.n_periods
    np.testing.assert_array_equal(a.raw, b.raw)
    [c] = run_batch([config])  # the batch's rows are the single run's
    np.testing.assert_array_equal(c.raw, a.raw)
    ball = simulate(dataclasses.replace(config, plant=dataclasses.replace(config.plant, joint="ball")))
    late = slice(config.n_periods // 2, None)  # after the start-up transient
    rms_g = np.sqrt(np.mean(a.euler_error_deg[late] ** 2, axis=0))
    rms_b = np.sqrt(np.mean(ball.euler_error_deg[late] ** 2, axis=0))
    np.testing.assert_allclose(rms_g, rms_b, rtol=0.1, atol=0.02)
    assert np.abs(a.euler_deg - ball.euler_deg).max() < 0.5  # deg: the same motion, sensor noise apart


def test_without_noise_the_closed_loop_on_the_gimbal_follows_the_ball_joints_run():
    config = gimbal_config("paper", sensor=SensorParams(noise=0.0, counts_per_rev=0))
    g = simulate(config)
    ball = simulate(dataclasses.replace(config, plant=dataclasses.replace(config.plant, joint="ball")))
    err = quat.angle_deg_array(quat.error_array(g.quat_wxyz, ball.quat_wxyz))
    assert g.status.ok and err.max() < 0.01, err.max()
    np.testing.assert_allclose(g.rotor_speed_rad_s, ball.rotor_speed_rad_s, rtol=0, atol=0.5)
    np.testing.assert_allclose(g.rotor_angle_rad[-1], ball.rotor_angle_rad[-1], rtol=0, atol=0.05)


def test_the_replay_of_identify_from_a_gimbal_runs_state_gives_its_rows():
    from pathlib import Path

    from hover_twin.core import open_loop
    from hover_twin.identify.rollout import Windows
    from hover_twin.logs import FlightLog

    config = gimbal_config("paper", sensor=SensorParams(noise=0.1))
    config = dataclasses.replace(config, scenario=dataclasses.replace(config.scenario, duration=3.0))
    res = simulate(config)
    log = FlightLog(Path("run"), res.time_s, res.voltage_V, res.euler_meas_deg)
    w = Windows(log, config, 250, lead_in=100)
    local = np.column_stack([quat.to_euler_array(res.quat_wxyz[w.starts]), res.omega_B[w.starts]])
    rows, done = w.simulate(config.plant, local)
    assert (done == w.length).all() and rows.shape[2] == open_loop.ROW_WIDTH
    err = quat.angle_deg_array(quat.error_array(rows[:, :, COL_QUAT].reshape(-1, 4), res.quat_wxyz[w.lead_in : w.end]))
    assert err.max() < 1e-5
    np.testing.assert_array_equal(rows[:, :, COL_VOLTAGE].reshape(-1, 4), res.voltage_V[w.lead_in : w.end])


def test_the_environment_on_the_gimbal_reproduces_the_gimbal_run_bit_for_bit():
    from test_env import assert_same_as_run, drive, paper_virtual

    from hover_twin.env import HoverEnv

    config = dataclasses.replace(gimbal_config("paper"), scenario=ScenarioParams.preset("roll", duration=1.0, initial_euler_deg=(5.0, -8.0, 20.0)))
    result = simulate(config)
    infos, obs, *_ = drive(HoverEnv(config, action="virtual"), paper_virtual(config), seed=0)
    assert_same_as_run(infos, obs, result)
    np.testing.assert_array_equal(np.array([i["omega_B"] for i in infos[: result.n]]), result.omega_B)


GIMBAL_INERTIA = np.array([0.0, 0.006, 0.015])  # kg m^2 on the roll, pitch, yaw hinges: a yoke and a yaw shaft


def test_at_30_deg_the_gimbals_own_inertia_is_the_lagrangians_per_hinge_inertia():
    """The yaw shaft turns at yaw_dot about the vertical only, a yoke whose x and z inertia are equal
    adds yaw_dot^2 and pitch_dot^2 terms only: T = 1/2 omega_B^T I omega_B + 1/2 sum J_i q_dot_i^2."""
    rpy0 = np.radians([30.0, 30.0, 30.0])
    q0, qd0 = rpy0[::-1], np.array([0.8, -0.6, 0.9])
    ref = lagrangian(q0, qd0, body_torque(V_SQ), T, hinge_inertia=GIMBAL_INERTIA[::-1]).y[:, -1]
    q_end = zyx_quat(ref[2], ref[1], ref[0])
    qg, _ = free_run("gimbal", rpy0, qd0, V_SQ, T, HZ, gimbal_inertia=tuple(GIMBAL_INERTIA), **FREE)
    assert angle_deg(qg[-1], q_end) < 0.01
    massless, _ = free_run("gimbal", rpy0, qd0, V_SQ, T, HZ, **FREE)
    assert angle_deg(massless[-1], q_end) > 0.5  # the inertia is felt: 50 times the tolerance


def test_the_gimbal_inertia_key_is_the_hinges_armature_and_needs_the_gimbal():
    p = build_plant(PlantParams(joint="gimbal", gimbal_inertia=(0.001, 0.006, 0.015)), RateParams())
    np.testing.assert_array_equal(p.model.dof_armature[:3], (0.015, 0.006, 0.001))  # dofs yaw, pitch, roll
    np.testing.assert_array_equal(p.model.dof_armature[3:], 0.0)
    with pytest.raises(ParameterError, match=r'^plant.gimbal_inertia: .*joint = "gimbal"'):
        PlantParams(gimbal_inertia=(0.0, 0.006, 0.0))
    with pytest.raises(ParameterError, match=r"^plant.gimbal_inertia: expected numbers >= 0"):
        PlantParams(joint="gimbal", gimbal_inertia=(0.0, -0.006, 0.0))
    assert "gimbal_inertia" not in to_toml(RunConfig(plant=PlantParams(joint="gimbal")), later_at_default=False)

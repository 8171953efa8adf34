"""Physics of the MuJoCo test bed against the paper's model, eq. (1), (2) and (25), and CONVENTIONS.md.

What is measured and how (numbers measured with mujoco 4.0.1, dt = 1 ms, implicitfast):

* Torque on the frame. ``data.actuator_moment`` is sparse in MuJoCo 4 (``moment_rownnz``,
  ``moment_rowadr``, ``moment_colind``); :func:`dense_moment` expands it with
  ``mujoco.mju_sparse2dense`` and checks ``moment.T @ actuator_force == qfrc_actuator``. The torque on
  the frame is then the thrust actuators' rows on the ball dofs times their force, minus the
  non-rigid-body part of the bias force, ``qfrc_bias[ball] - omega x (J omega)``, which is exactly the
  gyroscopic torque ``omega x h`` of the spinning rotors (``h`` = rotor angular momentum relative to
  the frame, from the hinge velocities). The spin servos are left out on purpose: their rows also
  contain the ball z dof (a hub-site actuator is a torque on the rotor from outside, which in
  generalised coordinates shows up on the ball and the hinge alike) and their force is only zero
  once the rotor runs at its set speed; they are not part of eq. (2).
* Dynamics, not just forces: with ``rotor_inertia=0`` the same torque is recovered from
  ``J qacc + omega x J omega`` (eq. 1), and the signs of the rotor table are checked on ``qacc`` too.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hover_twin.inertia import mass_matrix_inertia
from hover_twin.params import PlantParams, RateParams
from hover_twin.plant import (
    DEFAULT_MODEL,
    MODELS_DIR,
    ROTOR_SPIN_SIGNS,
    build_plant,
)

RATES = RateParams()
IDEAL = dict(rotor_inertia=0.0, tilt_limit_deg=math.inf)
LAG_REACTION = dict(motor_time_constant=0.05, rotor_reaction=True)


# --------------------------------------------------------------------------------------- helpers


def plant_of(**kw):
    return build_plant(PlantParams(**kw), RATES)


def composite_inertia(plant, data=None):
    """3x3 pivot block of MuJoCo's mass matrix (frame plus rotors, about the pivot, in B; of the
    gimbal: in hinge coordinates, which depend on the attitude)."""
    model = plant.model
    d = data if data is not None else mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, d, full)
    i = plant.pivot_dof
    return full[i : i + 3, i : i + 3].copy()


def ball(plant):
    return slice(plant.pivot_dof, plant.pivot_dof + 3)


def quat_of(plant):
    return slice(plant.pivot_qpos, plant.pivot_qpos + 4)


def random_quat(rng) -> np.ndarray:
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def tilt_deg(quat_wxyz) -> float:
    """Angle between body z and world z: cos(tilt) = R_zz = 1 - 2 (x^2 + y^2)."""
    w, x, y, z = quat_wxyz
    return math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y)))))


def rot_wb(quat_wxyz) -> np.ndarray:
    r = np.zeros(9)
    mujoco.mju_quat2Mat(r, np.asarray(quat_wxyz, dtype=float))
    return r.reshape(3, 3)


def eq2_torque(params: PlantParams, v, omega) -> np.ndarray:
    """Eq. (2) of the paper, chi(omega) of eq. (25) included."""
    b, d, kv, l, jr = params.thrust_coef, params.drag_coef, params.voltage_const, params.arm_length, params.rotor_inertia
    v1, v2, v3, v4 = v
    omega_r = kv * (v1 - v2 + v3 - v4)
    return np.array(
        [
            b * l * kv**2 * (v4**2 - v2**2) + jr * omega[1] * omega_r,
            b * l * kv**2 * (v3**2 - v1**2) - jr * omega[0] * omega_r,
            d * kv**2 * (v1**2 - v2**2 + v3**2 - v4**2),
        ]
    )


def chi(params: PlantParams, v, omega) -> np.ndarray:
    kv, jr = params.voltage_const, params.rotor_inertia
    omega_r = kv * (v[0] - v[1] + v[2] - v[3])
    return np.array([jr * omega[1] * omega_r, -jr * omega[0] * omega_r, 0.0])


def set_state(plant, data, quat_wxyz, omega, v) -> None:
    """Attitude, body rates, rotors at their servo's steady state for voltages v, ctrl = v^2 / v.

    The default (hub-site) servos hold the rotor's absolute spin about z_B at +/-Kv V, i.e. the
    hinge turns at +/-Kv V - omega_z; with rotor_reaction the hinge itself turns at +/-Kv V.
    """
    mujoco.mj_resetData(plant.model, data)
    v = np.asarray(v, dtype=float)
    data.qpos[quat_of(plant)] = quat_wxyz
    data.qvel[ball(plant)] = omega
    kv = plant.params.voltage_const
    for i, (dof, act) in enumerate(zip(plant.spin_dof, plant.spin_actuators)):
        data.qvel[dof] = ROTOR_SPIN_SIGNS[i] * kv * v[i] - (0.0 if plant.params.rotor_reaction else omega[2])
        data.ctrl[act] = v[i]
    for i, act in enumerate(plant.thrust_actuators):
        data.ctrl[act] = v[i] ** 2
        if plant.model.actuator_dyntype[act] != mujoco.mjtDyn.mjDYN_NONE:
            data.act[plant.model.actuator_actadr[act]] = v[i] ** 2  # thrust lag at steady state


def dense_moment(model, data) -> np.ndarray:
    """actuator_moment (sparse in MuJoCo 4) as a dense nu x nv matrix, checked against qfrc_actuator."""
    moment = np.zeros((model.nu, model.nv))
    mujoco.mju_sparse2dense(moment, data.actuator_moment, data.moment_rownnz, data.moment_rowadr, data.moment_colind)
    np.testing.assert_allclose(moment.T @ data.actuator_force, data.qfrc_actuator, rtol=1e-12, atol=1e-12)
    return moment


def frame_torque(plant, data) -> np.ndarray:
    """Torque on the frame in B: thrust actuators on the ball dofs + gyroscopic part of qfrc_bias."""
    model = plant.model
    mujoco.mj_forward(model, data)
    moment = dense_moment(model, data)
    thrust = list(plant.thrust_actuators)
    tau_act = moment[thrust][:, ball(plant)].T @ data.actuator_force[thrust]
    omega = data.qvel[ball(plant)].copy()
    j = np.array(plant.params.inertia)
    gyro = data.qfrc_bias[ball(plant)] - np.cross(omega, j * omega)
    return tau_act - gyro


def run_warning_count(data) -> int:
    return int(sum(data.warning[i].number for i in range(len(data.warning))))


# ---------------------------------------------------------------------- 1. every scene steps cleanly

SCENES = {
    "hover.xml": lambda: mujoco.MjModel.from_xml_path(str(DEFAULT_MODEL)),
    "scene.xml": lambda: mujoco.MjModel.from_xml_path(str(MODELS_DIR / "scene.xml")),
    "plant-default": lambda: plant_of().model,
    "plant-ideal": lambda: plant_of(**IDEAL).model,
    "plant-lag-reaction": lambda: plant_of(**LAG_REACTION).model,
}


@pytest.mark.parametrize("scene", list(SCENES))
def test_every_scene_steps_one_second_without_warning(scene):
    model = SCENES[scene]()
    data = mujoco.MjData(model)
    names = [model.actuator(i).name for i in range(model.nu)]
    thrust = [i for i, n in enumerate(names) if n.startswith("rotor")]
    spin = [i for i, n in enumerate(names) if n.startswith("spin")]
    assert len(thrust) == 4 and len(spin) in (0, 4)
    rng = np.random.default_rng(12345)
    n_chunks, chunk = 500, 2  # new random voltages every 2 ms for 1 s
    for _ in range(n_chunks):
        data.ctrl[thrust] = rng.uniform(4.0, 576.0, size=4)  # V^2
        if spin:  # drawn on their own: the servos must also cope with speeds that do not match thrust
            data.ctrl[spin] = rng.uniform(2.0, 24.0, size=4)  # V
        mujoco.mj_step(model, data, nstep=chunk)
        assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    assert data.time == pytest.approx(n_chunks * chunk * model.opt.timestep)  # no silent reset
    assert run_warning_count(data) == 0, [(i, data.warning[i].number) for i in range(len(data.warning))]
    assert np.all(np.isfinite(data.act)) and np.all(np.isfinite(data.qacc))
    if spin:  # no rotor runs away (explicit Euler with these stiff servos does; implicitfast must not)
        kv = 54.945
        dofs = [model.jnt_dofadr[model.actuator_trnid[a, 0]] if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
                else model.body_dofadr[model.site_bodyid[model.actuator_trnid[a, 0]]] for a in spin]
        speeds = np.abs(data.qvel[dofs])
        assert np.all(speeds < 1.2 * kv * 24.0)


# --------------------------------------------------------------------- 2. eq. (2) with chi(omega)


@pytest.mark.parametrize("kw", [{}, dict(rotor_reaction=True), dict(inertia=(0.05, 0.07, 0.11), rotor_inertia=1e-4)],
                         ids=["default", "reaction", "custom"])
def test_frame_torque_is_eq2_with_chi(kw):
    """tau on the frame == eq. (2) incl. chi of eq. (25) for random V, omega and attitude.

    Measured worst relative errors over 200 samples: 5e-12 for the total torque and 8e-9 for the
    gyroscopic part alone (|chi| up to 0.12 N m; 0.41 N m with J_r = 1e-4): exact up to rounding.
    """
    plant = plant_of(**kw)
    data = plant.new_data()
    rng = np.random.default_rng(2)
    worst_total = worst_chi = 0.0
    for _ in range(200):
        v = rng.uniform(2.0, 24.0, size=4)
        omega = rng.uniform(-3.0, 3.0, size=3) * rng.uniform(0.0, 1.0)
        q = random_quat(rng)
        set_state(plant, data, q, omega, v)
        tau = frame_torque(plant, data)
        expected = eq2_torque(plant.params, v, omega)
        worst_total = max(worst_total, np.linalg.norm(tau - expected) / np.linalg.norm(expected))
        # the gyroscopic part is small next to the thrust torques: check it on its own
        chi_mj = tau - eq2_torque(dataclasses.replace(plant.params, rotor_inertia=0.0), v, omega)
        chi_eq = chi(plant.params, v, omega)
        if np.linalg.norm(chi_eq) > 1e-6:
            worst_chi = max(worst_chi, np.linalg.norm(chi_mj - chi_eq) / np.linalg.norm(chi_eq))
        else:
            assert np.linalg.norm(chi_mj) < 1e-9
    assert worst_total < 1e-3
    assert worst_chi < 1e-3


def test_eq1_acceleration_without_rotors():
    """rotor_inertia = 0: J qacc + omega x J omega == eq. (2); measured worst rel. error 6e-15."""
    plant = plant_of(**IDEAL)
    assert plant.model.nv == 3 and plant.spin_actuators == ()
    data = plant.new_data()
    j = np.array(plant.params.inertia)
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(200):
        v = rng.uniform(2.0, 24.0, size=4)
        omega = rng.uniform(-3.0, 3.0, size=3)
        set_state(plant, data, random_quat(rng), omega, v)
        mujoco.mj_forward(plant.model, data)
        lhs = j * data.qacc[ball(plant)] + np.cross(omega, j * omega)
        expected = eq2_torque(plant.params, v, omega)
        worst = max(worst, np.linalg.norm(lhs - expected) / np.linalg.norm(expected))
    assert worst < 1e-6


# -------------------------------------------------------------------- 3. every sign of the table

# rotor i alone above the others: sign of (tau_x, tau_y, tau_z) on the frame (CONVENTIONS.md)
ROTOR_TABLE = {0: (0, -1, +1), 1: (-1, 0, -1), 2: (0, +1, +1), 3: (+1, 0, -1)}


@pytest.mark.parametrize("rotor", range(4), ids=[f"rotor{i + 1}" for i in range(4)])
@pytest.mark.parametrize("kw", [{}, IDEAL], ids=["default", "ideal"])
def test_one_motor_above_the_others_gives_the_table_signs(rotor, kw):
    plant = plant_of(**kw)
    data = plant.new_data()
    p = plant.params
    vb, vi = 2.0, 12.0
    v = np.full(4, vb)
    v[rotor] = vi
    set_state(plant, data, [1.0, 0.0, 0.0, 0.0], np.zeros(3), v)
    tau = frame_torque(plant, data)
    mag = (p.input_gain[0] * (vi**2 - vb**2),) * 2 + (p.input_gain[2] * (vi**2 - vb**2),)
    for axis, sign in enumerate(ROTOR_TABLE[rotor]):
        if sign == 0:
            assert abs(tau[axis]) < 1e-12
        else:
            assert tau[axis] == pytest.approx(sign * mag[axis], rel=1e-9)
    # and the frame accelerates that way (dynamics, not only the force bookkeeping). Roll and pitch
    # are exact (measured 1e-15); yaw is 0.109 % fast with hub-site servos (effective yaw inertia
    # J_z - 4 J_r, see test_yaw_inertia_and_relative_rotor_speed), hence 2e-3 on yaw.
    acc = data.qacc[ball(plant)]
    for axis, sign in enumerate(ROTOR_TABLE[rotor]):
        if sign == 0:
            assert abs(acc[axis]) < 1e-9
        else:
            assert np.sign(acc[axis]) == sign
            rel = 2e-3 if axis == 2 else 1e-9
            assert acc[axis] == pytest.approx(sign * mag[axis] / p.inertia[axis], rel=rel)


@pytest.mark.parametrize("kw", [{}, LAG_REACTION], ids=["default", "lag-reaction"])
def test_rotor_spin_directions(kw):
    """Rotors 1, 3 spin about -z_B and 2, 4 about +z_B, driven there by the servo from rest.

    Checked on the hinge velocity and on the rotor body's angular velocity relative to the frame,
    expressed in B (frame tilted, so world and body axes differ). Each rotor is run alone at 10 V
    on top of 2 V: after 0.6 s its speed is Kv V within 1e-4 (measured: default 2e-15, with the
    50 ms lag 7e-6).
    """
    plant = plant_of(tilt_limit_deg=math.inf, **kw)
    model = plant.model
    kv = plant.params.voltage_const
    for i in range(4):
        data = plant.new_data()
        q = np.array([math.cos(0.2), math.sin(0.2), 0.0, 0.0])  # 23 deg roll
        data.qpos[quat_of(plant)] = q
        v = np.full(4, 2.0)
        v[i] = 10.0
        data.ctrl[list(plant.spin_actuators)] = v
        data.ctrl[list(plant.thrust_actuators)] = 0.0  # no thrust: the frame stays (nearly) still
        mujoco.mj_step(model, data, nstep=600)
        mujoco.mj_forward(model, data)
        hinge = data.qvel[plant.spin_dof[i]]
        assert np.sign(hinge) == ROTOR_SPIN_SIGNS[i] == (-1.0 if i in (0, 2) else 1.0)
        assert abs(hinge) == pytest.approx(kv * v[i], rel=1e-4)
        # rotor angular velocity minus frame angular velocity, in B
        w_rot, w_frame = np.zeros(6), np.zeros(6)
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, model.body(f"rotor{i + 1}").id, w_rot, 0)
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, plant.frame_body, w_frame, 0)
        rel_b = data.xmat[plant.frame_body].reshape(3, 3).T @ (w_rot[:3] - w_frame[:3])
        assert rel_b[2] == pytest.approx(ROTOR_SPIN_SIGNS[i] * kv * v[i], rel=1e-4)
        assert np.linalg.norm(rel_b[:2]) < 1e-9 * kv * v[i]


@pytest.mark.parametrize("kw", [{}, dict(rotor_reaction=True)], ids=["default", "reaction"])
def test_gyroscopic_sign(kw):
    """Omega_r > 0 (V1 = V3 = 20 V, V2 = V4 = 2 V) with omega_y > 0 gives +J_r omega_y Omega_r on x;
    with omega_x > 0 it gives -J_r omega_x Omega_r on y. Thrust ctrl is 0 so only chi remains."""
    plant = plant_of(**kw)
    data = plant.new_data()
    p = plant.params
    v = np.array([20.0, 2.0, 20.0, 2.0])
    omega_r = p.voltage_const * (v[0] - v[1] + v[2] - v[3])
    assert omega_r > 0
    for axis, omega in ((0, [0.0, 1.5, 0.0]), (1, [1.5, 0.0, 0.0])):
        set_state(plant, data, [1.0, 0.0, 0.0, 0.0], omega, v)
        data.ctrl[list(plant.thrust_actuators)] = 0.0
        tau = frame_torque(plant, data)
        expected = (+1 if axis == 0 else -1) * p.rotor_inertia * 1.5 * omega_r
        assert tau[axis] == pytest.approx(expected, rel=1e-9)
        assert abs(tau[1 - axis]) < 1e-12 and abs(tau[2]) < 1e-12
        # omega along a principal axis: omega x J omega = 0, so qacc is chi / J alone
        assert data.qacc[plant.pivot_dof + axis] == pytest.approx(expected / p.inertia[axis], rel=1e-9)


# ------------------------------------------------------------------ 4. inertia and centre of mass


@pytest.mark.parametrize("kw", [{}, dict(inertia=(0.07, 0.05, 0.1), rotor_inertia=5e-5), IDEAL],
                         ids=["default", "custom", "ideal"])
def test_composite_inertia_and_centre_of_mass_at_pivot(kw):
    plant = plant_of(**kw)
    model = plant.model
    np.testing.assert_allclose(composite_inertia(plant), np.diag(mass_matrix_inertia(plant.params)), rtol=0, atol=1e-9)
    # independently, from the bodies: parallel-axis sum of every body below the frame
    data = plant.new_data()
    mujoco.mj_forward(model, data)
    total = np.zeros((3, 3))
    for body in range(plant.frame_body, model.nbody):
        r = model.body_pos[body] if body != plant.frame_body else np.zeros(3)
        c = r + model.body_ipos[body]
        inertia = np.diag(model.body_inertia[body])  # body_iquat is identity here (checked)
        np.testing.assert_allclose(np.abs(model.body_iquat[body]), [1, 0, 0, 0], atol=1e-12)
        total += inertia + model.body_mass[body] * (c @ c * np.eye(3) - np.outer(c, c))
    np.testing.assert_allclose(total, np.diag(mass_matrix_inertia(plant.params)), rtol=0, atol=1e-9)
    assert model.body_subtreemass[plant.frame_body] == pytest.approx(2.85, rel=1e-12)
    # centre of mass at the pivot: no gravity torque at any attitude
    rng = np.random.default_rng(4)
    for _ in range(10):
        q = random_quat(rng)
        set_state(plant, data, q, np.zeros(3), np.zeros(4))
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(data.subtree_com[plant.frame_body], data.xpos[plant.frame_body], atol=1e-12)
        assert np.max(np.abs(data.qfrc_bias[ball(plant)])) < 1e-12  # vs m g l ~ 5 N m for 0.2 m off


# ----------------------------------------------------------------------------- 5. torque-free motion


def torque_free(plant, omega0, duration, integrator=None):
    model = plant.model
    if integrator is not None:
        model.opt.integrator = integrator  # the caller's own fresh plant
    data = plant.new_data()
    data.qpos[quat_of(plant)] = random_quat(np.random.default_rng(5))
    data.qvel[ball(plant)] = omega0
    data.ctrl[:] = 0.0
    j = np.array(plant.params.inertia)
    n = int(round(duration / model.opt.timestep))
    t, w, mom, ke = np.zeros(n + 1), np.zeros((n + 1, 3)), np.zeros((n + 1, 3)), np.zeros(n + 1)
    for k in range(n + 1):
        if k:
            mujoco.mj_step(model, data)
        wk = data.qvel[ball(plant)]
        t[k], w[k] = data.time, wk
        mom[k] = rot_wb(data.qpos[quat_of(plant)]) @ (j * wk)
        ke[k] = 0.5 * wk @ (j * wk)
    assert run_warning_count(data) == 0
    drift_l = np.max(np.linalg.norm(mom - mom[0], axis=1)) / np.linalg.norm(mom[0])
    drift_e = np.max(np.abs(ke - ke[0])) / ke[0]
    return t, w, drift_l, drift_e


def euler_eq1(j, omega0, t):
    j = np.asarray(j)
    sol = solve_ivp(lambda _, w: -np.cross(w, j * w) / j, (0.0, t[-1]), omega0, t_eval=t,
                    method="DOP853", rtol=1e-12, atol=1e-12)
    assert sol.success
    return sol.y.T


@pytest.mark.parametrize("inertia", [(0.0552, 0.0552, 0.110), (0.05, 0.07, 0.11)], ids=["default", "asymmetric"])
def test_torque_free_motion_conserves_momentum_and_energy(inertia):
    """Torque-free motion for 5 s (ctrl 0, no rotors, no tilt limit, gravity on) from a random omega.

    Measured with the twin's implicitfast at 1 ms (default J / asymmetric J), relative to the
    initial value, worst over 5 s:

    ==========  ==================  ==================  ===============================
    |omega0|    world momentum      kinetic energy      omega vs solve_ivp of eq. (1)
    ==========  ==================  ==================  ===============================
    0.2 rad/s   6.2e-5 / 5.1e-5     3.0e-5 / 2.3e-5     3.8e-5 / 2.7e-5
    0.3 rad/s   1.2e-4 / 9.9e-5     6.6e-5 / 5.5e-5     8.4e-5 / 6.1e-5
    1.0 rad/s   4.2e-4 / 3.5e-4     7.4e-4 / 5.5e-4     9.4e-4 / 6.7e-4
    2.7 rad/s   1.9e-3 / 1.7e-3     5.4e-3 / 4.1e-3     6.9e-3 / 5.0e-3
    ==========  ==================  ==================  ===============================

    The energy only grows: implicitfast treats omega x J omega explicitly, so the error is first
    order in dt (halving dt halves both drifts, checked below); the momentum error grows ~|omega|,
    the energy error ~|omega|^2. So the requested 1e-4 holds for |omega| <= ~0.25 rad/s only,
    which covers the paper's scenarios (10 deg at 0.5 rad/s: 0.09 rad/s). The model itself is
    torque-free to rounding: with RK4 on the same model both drift < 2e-13 and omega(t) agrees with
    solve_ivp to 6e-12 rad/s.
    """
    rng = np.random.default_rng(6)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    kw = dict(inertia=inertia, **IDEAL)

    # the twin's integrator at the twin's step, operating range of rates: 1e-4
    plant = plant_of(**kw)
    assert plant.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST and plant.model.opt.timestep == 1e-3
    t, w, drift_l, drift_e = torque_free(plant, 0.2 * direction, 5.0)
    assert drift_l < 1e-4 and drift_e < 1e-4
    np.testing.assert_allclose(w, euler_eq1(inertia, 0.2 * direction, t), rtol=0, atol=1e-4 * 0.2)

    # fast rates: first-order drift, bounded at the measured value with ~50 % margin
    omega0 = 2.7 * direction
    t, w, drift_l, drift_e = torque_free(plant, omega0, 5.0)
    assert drift_l < 3e-3 and drift_e < 8e-3
    err = np.max(np.linalg.norm(w - euler_eq1(inertia, omega0, t), axis=1)) / 2.7
    assert err < 1e-2
    fine = build_plant(PlantParams(**kw), RateParams(physics_hz=2000.0, control_hz=500.0))
    _, _, drift_l2, drift_e2 = torque_free(fine, omega0, 5.0)
    assert 0.4 < drift_l2 / drift_l < 0.6 and 0.4 < drift_e2 / drift_e < 0.6

    # the model, not the integrator: RK4 on the same model conserves both to rounding
    exact = plant_of(**kw)
    t, w, drift_l, drift_e = torque_free(exact, omega0, 5.0, integrator=mujoco.mjtIntegrator.mjINT_RK4)
    assert drift_l < 1e-10 and drift_e < 1e-10
    np.testing.assert_allclose(w, euler_eq1(inertia, omega0, t), rtol=0, atol=1e-9)


def test_torque_free_with_rotors_locked_by_reaction_servo():
    """Rotors present but not driven (ctrl 0) with rotor_reaction: the servos hold the rotors at rest
    relative to the frame with internal torques, so frame + rotors is one rigid body of inertia J.
    Measured over 5 s at |omega0| = 2.7 rad/s: momentum drift 1.9e-3 and energy 5.4e-3, the same
    first-order integrator drift as without rotors; bounded here at the same margins."""
    plant = plant_of(rotor_reaction=True, tilt_limit_deg=math.inf)
    rng = np.random.default_rng(6)
    direction = rng.normal(size=3)
    omega0 = 2.7 * direction / np.linalg.norm(direction)
    _, _, drift_l, drift_e = torque_free(plant, omega0, 5.0)
    assert drift_l < 3e-3 and drift_e < 8e-3


# ------------------------------------------------------------------------------------ 6. tilt limit


def constant_torque_run(plant, v, duration):
    model = plant.model
    data = plant.new_data()
    set_state(plant, data, [1.0, 0.0, 0.0, 0.0], np.zeros(3), v)
    n = int(round(duration / model.opt.timestep))
    tilts, yaw, yaw_unwrapped, prev = np.zeros(n), 0.0, 0.0, 0.0
    for k in range(n):
        mujoco.mj_step(model, data)
        q = data.qpos[quat_of(plant)]
        tilts[k] = tilt_deg(q)
        yaw = 2.0 * math.atan2(q[3], q[0])  # exact when tilt = 0
        yaw_unwrapped += (yaw - prev + math.pi) % (2 * math.pi) - math.pi
        prev = yaw
    assert run_warning_count(data) == 0
    return tilts, yaw_unwrapped, data


def roll_torque_voltages(params, tau_x=1.0):
    """tau_x = 1 N m, tau_y = tau_z = 0: V2 = 2 V, V4^2 = V2^2 + tau_x / (b l Kv^2), V1^2 = V3^2 = mean."""
    v2sq = 4.0
    v4sq = v2sq + tau_x / params.input_gain[0]
    v13sq = 0.5 * (v2sq + v4sq)
    return np.sqrt([v13sq, v2sq, v13sq, v4sq])


@pytest.mark.parametrize("limit", [37.5, 20.0])
def test_tilt_limit_holds_under_constant_torque(limit):
    """Measured with tau_x = 1 N m for 1.5 s: the soft tendon limit lets the tilt overshoot to
    37.5 + 0.44 deg (20 + 0.25 deg) at t = 0.27 s (0.20 s) and it then rests on the limit (+6e-6
    deg); without a limit the frame passes 60 deg at 0.34 s."""
    p = PlantParams(tilt_limit_deg=limit)
    v = roll_torque_voltages(p)
    np.testing.assert_allclose(eq2_torque(p, v, np.zeros(3)), [1.0, 0.0, 0.0], atol=1e-12)
    tilts, _, data = constant_torque_run(build_plant(p, RATES), v, 1.5)
    assert tilts.max() < limit + 1.0  # soft limit: overshoot margin
    assert tilts.max() > limit  # it was pushed into the limit, and the limit is not early
    assert abs(tilts[-1] - limit) < 0.05  # comes to rest on the limit
    free, _, _ = constant_torque_run(build_plant(dataclasses.replace(p, tilt_limit_deg=math.inf), RATES), v, 0.6)
    assert free.max() > 60.0


def test_yaw_is_not_limited():
    """Pure yaw torque (V1 = V3 = 24 V, V2 = V4 = 2 V: tau_z = 0.41 N m) from level: after 2 s the
    frame has yawed 7.503 rad (measured; 1/2 tau_z/J_z t^2 = 7.491, +1.6e-3 of which 1.1e-3 is the
    hub-servo yaw inertia, 5e-4 the integrator) > pi, tilt stays 0 and the limit never engages."""
    plant = plant_of()
    v = np.array([24.0, 2.0, 24.0, 2.0])
    tau = eq2_torque(plant.params, v, np.zeros(3))
    assert tau[0] == 0 and tau[1] == 0 and tau[2] > 0.4
    tilts, yaw, data = constant_torque_run(plant, v, 2.0)
    assert yaw > math.pi
    assert yaw == pytest.approx(0.5 * tau[2] / plant.params.inertia[2] * 2.0**2, rel=3e-3)
    assert tilts.max() < 1e-6
    assert data.nefc == 0  # no active limit constraint


def test_tilt_limit_depends_on_tilt_only():
    """Kinematics of the limit tendon: for any yaw and any tilt direction its length is
    tilt_tendon_length(tilt), so the limit is the same cone in every direction and never limits yaw.
    Inside the cone (limit - 0.5 deg) no constraint is active; outside (limit + 0.5 deg) one is."""
    from hover_twin.plant import tilt_tendon_length

    plant = plant_of()
    model, data = plant.model, plant.new_data()
    limit = plant.params.tilt_limit_deg
    for tilt in (0.0, 15.0, limit - 0.5, limit + 0.5):
        for heading in np.linspace(0.0, 2 * math.pi, 7, endpoint=False):  # direction the frame leans to
            for yaw in np.linspace(-math.pi, math.pi, 9):
                half = math.radians(tilt) / 2
                lean = np.array([math.cos(half), -math.sin(heading) * math.sin(half), math.cos(heading) * math.sin(half), 0.0])
                q = np.zeros(4)
                mujoco.mju_mulQuat(q, lean, np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]))
                set_state(plant, data, q, np.zeros(3), np.zeros(4))
                mujoco.mj_forward(model, data)
                assert tilt_deg(q) == pytest.approx(tilt, abs=1e-9)
                assert data.ten_length[0] == pytest.approx(tilt_tendon_length(math.radians(tilt)), abs=1e-12)
                assert (data.nefc > 0) == (tilt > limit)


# ------------------------------------------------------------------------- 7. file vs parameters


def test_model_file_defaults_agree_with_python_parameters():
    raw = mujoco.MjModel.from_xml_path(str(DEFAULT_MODEL))
    built = plant_of().model
    assert raw.nbody == built.nbody and raw.nu == built.nu and raw.nsite == built.nsite
    for field in ("body_mass", "body_inertia", "body_pos", "site_pos", "actuator_gear", "tendon_range"):
        np.testing.assert_allclose(getattr(raw, field), getattr(built, field), rtol=1e-6, atol=1e-12, err_msg=field)
    np.testing.assert_allclose(raw.actuator_gainprm[:, 0], built.actuator_gainprm[:, 0], rtol=1e-6, err_msg="gainprm")
    np.testing.assert_allclose(raw.actuator_biasprm[:, :3], built.actuator_biasprm[:, :3], rtol=1e-6, err_msg="biasprm")
    np.testing.assert_array_equal(raw.actuator_trntype, built.actuator_trntype)
    assert raw.opt.timestep == built.opt.timestep and raw.opt.integrator == built.opt.integrator
    assert raw.tendon_limited[0] == built.tendon_limited[0] == 1


# ---------------------------------------------------------------------------------- 8. rotor reaction


def step_response(kw, v0, v1, duration):
    """Rotors at steady state for v0, then voltages v1; returns frame omega_z and hinge speeds after."""
    plant = plant_of(tilt_limit_deg=math.inf, **kw)
    data = plant.new_data()
    set_state(plant, data, [1.0, 0.0, 0.0, 0.0], np.zeros(3), v0)
    s0 = data.qvel[list(plant.spin_dof)].copy()
    data.ctrl[list(plant.thrust_actuators)] = np.asarray(v1) ** 2
    data.ctrl[list(plant.spin_actuators)] = v1
    wz = []
    for _ in range(int(round(duration / plant.model.opt.timestep))):
        mujoco.mj_step(plant.model, data)
        wz.append(data.qvel[plant.pivot_dof + 2])
    assert run_warning_count(data) == 0
    return plant, np.array(wz), data.qvel[list(plant.spin_dof)] - s0


def test_rotor_reaction_on_yaw_with_balanced_drag():
    """V1: 10 -> 14 V, V3: 10 -> 2 V, V2 = V4 = 10 V keeps V1^2 - V2^2 + V3^2 - V4^2 = 0 (no yaw drag
    torque) while the rotors' net speed about z_B rises by 4 Kv. With rotor_reaction the frame
    answers with omega_z = -4 Kv J_r / J_z = -0.0599 rad/s (measured within 1e-14 relative, also with
    the 50 ms motor lag); without it omega_z stays 0 (measured |omega_z| < 1e-15)."""
    v0, v1 = np.full(4, 10.0), np.array([14.0, 10.0, 2.0, 10.0])
    assert v1[0] ** 2 - v1[1] ** 2 + v1[2] ** 2 - v1[3] ** 2 == 0
    for kw in ({}, dict(motor_time_constant=0.05)):
        plant, wz, ds = step_response(dict(rotor_reaction=True, **kw), v0, v1, 0.6)
        p = plant.params
        net_rotor = ds.sum()  # change of the rotors' relative speed about z_B
        assert net_rotor == pytest.approx(4 * p.voltage_const, rel=1e-3)
        expected = -p.rotor_inertia * net_rotor / p.inertia[2]
        assert np.sign(wz[-1]) == -np.sign(net_rotor)
        assert wz[-1] == pytest.approx(expected, rel=1e-3)
        _, wz_free, ds_free = step_response(dict(rotor_reaction=False, **kw), v0, v1, 0.6)
        assert ds_free.sum() == pytest.approx(4 * p.voltage_const, rel=1e-3)  # rotors change speed alike
        assert np.max(np.abs(wz_free)) < 1e-12


def test_rotor_reaction_single_motor_step():
    """V1: 10 -> 14 V alone. Yaw drag then also acts; the difference of omega_z between
    rotor_reaction on and off after 50 ms is the reaction, -J_r dOmega_1 / J_z with dOmega_1 = -4 Kv
    (rotor 1 spins about -z_B): +0.0599 rad/s, measured within 3e-4 relative (on: 0.0757 rad/s,
    off: 0.0157 rad/s from the drag torque alone)."""
    v0, v1 = np.full(4, 10.0), np.array([14.0, 10.0, 10.0, 10.0])
    plant, wz_on, ds = step_response(dict(rotor_reaction=True), v0, v1, 0.05)
    _, wz_off, _ = step_response(dict(rotor_reaction=False), v0, v1, 0.05)
    p = plant.params
    assert ds[0] == pytest.approx(-4 * p.voltage_const, rel=1e-3)  # rotor 1 accelerates about -z_B
    reaction = wz_on[-1] - wz_off[-1]
    assert reaction > 0  # the frame turns opposite to the rotor's acceleration
    assert reaction == pytest.approx(-p.rotor_inertia * ds[0] / p.inertia[2], rel=5e-3)


# ------------------------------------------------------------- yaw inertia with either servo kind


@pytest.mark.parametrize("kw", [pytest.param({}, id="hub-servo"), pytest.param(dict(rotor_reaction=True), id="reaction")])
def test_yaw_inertia_and_relative_rotor_speed(kw):
    """Constant yaw torque for 1 s (V = 10, 2, 10, 2 V): eq. (1) says omega_z = tau_z t / J_z.

    The default hub-site servos hold each rotor's absolute spin about z_B, so the rotors' own J_r
    does not take part in yaw; the frame body carries that 4 J_r instead (inertia.frame_inertia),
    which keeps the yaw inertia at J_z. Without that the yaw rate came out 1.092e-3 too fast
    (4 J_r / (J_z - 4 J_r)). With rotor_reaction the hinge servos hold the relative speed.
    """
    plant = plant_of(tilt_limit_deg=math.inf, **kw)
    data = plant.new_data()
    v = np.array([10.0, 2.0, 10.0, 2.0])
    set_state(plant, data, [1.0, 0.0, 0.0, 0.0], np.zeros(3), v)
    mujoco.mj_step(plant.model, data, nstep=1000)
    p = plant.params
    tau_z = eq2_torque(p, v, np.zeros(3))[2]
    assert data.qvel[plant.pivot_dof + 2] == pytest.approx(tau_z * data.time / p.inertia[2], rel=1e-5)
    speeds = data.qvel[list(plant.spin_dof)]
    if not p.rotor_reaction:
        speeds = speeds + data.qvel[plant.pivot_dof + 2]  # absolute spin about z_B
    np.testing.assert_allclose(speeds, np.array(ROTOR_SPIN_SIGNS) * p.voltage_const * v, rtol=1e-6)

"""Compile the MJCF test bed with every physical number written from :class:`PlantParams`.

``models/hover.xml`` holds the structure (and the default numbers, for the viewer); this module
rewrites the numbers through ``mujoco.MjSpec`` so that the Python parameters are the one source of
truth. Indices into qpos/qvel/ctrl are resolved once here and never looked up in the loop.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np

from .errors import HoverTwinError
from .inertia import MOVING_MASS_KG, ROTOR_MASS_KG, frame_central_inertia, frame_inertia, rotor_body_inertia
from .params import SPIN_SERVO_STEPS, PlantParams, RateParams

# installed: hover_twin/models (mapped from the repository's models/); from a checkout: ../models
_PACKAGED_MODELS = Path(__file__).resolve().parent / "models"
MODELS_DIR = _PACKAGED_MODELS if (_PACKAGED_MODELS / "hover.xml").is_file() else Path(__file__).resolve().parent.parent / "models"
DEFAULT_MODEL = MODELS_DIR / "hover.xml"

# Rotor table of CONVENTIONS.md: position unit vector in B, spin direction about z_B, yaw sign.
ROTOR_DIRECTIONS = ((1.0, 0.0), (0.0, -1.0), (-1.0, 0.0), (0.0, 1.0))
ROTOR_SPIN_SIGNS = (-1.0, 1.0, -1.0, 1.0)  # rotor i spins about ROTOR_SPIN_SIGNS[i] * z_B
ROTOR_YAW_SIGNS = (1.0, -1.0, 1.0, -1.0)  # yaw torque on the frame: sign * d (Kv V_i)^2

# the gimbal's hinges in the mechanism's (and qpos') order: yaw about world z, then pitch, then roll; each
# hinge's axis is in the frame turned by the hinges before it (MuJoCo composes a body's joints in order), so
# the frame's attitude is q_z(yaw) q_y(pitch) q_x(roll): the Z-Y-X angles of CONVENTIONS.md, the encoders'
GIMBAL_HINGES = (("pivot_yaw", (0.0, 0.0, 1.0)), ("pivot_pitch", (0.0, 1.0, 0.0)), ("pivot_roll", (1.0, 0.0, 0.0)))
# the body axis (x, y, z: the components of joint_damping/joint_friction) of each hinge dof 0, 1, 2
GIMBAL_AXIS_OF_DOF = (2, 1, 0)


def pivot_axes(params: PlantParams) -> tuple[int, int, int]:
    """The component (body axis x, y, z) of a per-axis key for each of the pivot's three dofs."""
    return GIMBAL_AXIS_OF_DOF if params.joint == "gimbal" else (0, 1, 2)

TILT_PROBE_HEIGHT = 0.3  # m, site on body z above the pivot
TILT_ANCHOR_HEIGHT = 0.5  # m, fixed site above the pivot (unequal heights keep the tendon length > 0)


class ModelError(HoverTwinError, RuntimeError):
    """The model file (argument ``model_path``, the config's model) is missing, does not parse or compile, or is
    not the test bed; the message starts ``model:``, MuJoCo's own message is in it and chained."""

    argument = "model"


def _mujoco_message(exc: BaseException) -> str:
    """MuJoCo's error text on one line: its lines (the error, then the element and line) joined."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return "; ".join(lines) if lines else type(exc).__name__


def tilt_tendon_length(tilt_rad: float) -> float:
    """Distance between the probe on body z and the fixed anchor for a given tilt angle."""
    a, h = TILT_PROBE_HEIGHT, TILT_ANCHOR_HEIGHT
    return math.sqrt(a * a + h * h - 2.0 * a * h * math.cos(tilt_rad))


@dataclass(frozen=True)
class Plant:
    """A compiled model and the indices the loop needs."""

    model: mujoco.MjModel
    params: PlantParams
    thrust_actuators: tuple[int, int, int, int]  # ctrl = V_i^2
    spin_actuators: tuple[int, ...]  # ctrl = V_i; empty without rotors
    spin_qpos: tuple[int, ...]
    spin_dof: tuple[int, ...]
    pivot_qpos: int  # first of 4 (quat_wxyz); of the gimbal: first of 3 (hinge angles yaw, pitch, roll)
    pivot_dof: int  # first of 3 (omega_B); of the gimbal: the hinge rates yaw, pitch, roll
    frame_body: int

    @property
    def gimbal(self) -> bool:
        return self.params.joint == "gimbal"

    @property
    def pivot_nq(self) -> int:
        return 3 if self.gimbal else 4

    def new_data(self) -> mujoco.MjData:
        return mujoco.MjData(self.model)


def build_spec(params: PlantParams, rates: RateParams, model_path: Path = DEFAULT_MODEL) -> mujoco.MjSpec:
    path = Path(model_path)
    if path.is_dir():
        raise ModelError(f"model: {path} is a directory, not an MJCF file")
    if not path.exists():
        raise ModelError(f"model: model file not found: {path}")
    # MuJoCo's warnings while parsing (e.g. no decoder for a file without an .xml extension) would
    # otherwise go to stderr and to MUJOCO_LOG.TXT in the working folder: bad input writes nothing
    parse_warnings: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(parse_warnings.append)
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # MuJoCo raises ValueError with the parser's message
        raise ModelError(f"model: cannot parse {path}: {_mujoco_message(exc)}") from exc
    finally:
        mujoco.set_mju_user_warning(previous)
    for text in parse_warnings:  # a model that parsed: its warnings are still said
        warnings.warn(f"MuJoCo, parsing {path}: {text}", stacklevel=2)

    def need(kind: str, name: str):
        element = getattr(spec, kind)(name)
        if element is None:
            raise ModelError(f"model: {path} is not the hover test bed: no {kind} named {name!r}")
        return element

    spec.option.timestep = rates.physics_dt
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST

    b, d, kv, l = params.thrust_coef, params.drag_coef, params.voltage_const, params.arm_length
    frame = need("body", "hover")
    if params.joint == "gimbal":  # massless hinges at the pivot in place of the ball joint
        spec.delete(need("joint", "pivot"))
        for name, axis in GIMBAL_HINGES:
            frame.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=list(axis))
    frame.mass = MOVING_MASS_KG - 4 * ROTOR_MASS_KG
    frame.inertia = list(frame_inertia(params))
    frame.ipos = [0.0, 0.0, 0.0]
    frame.explicitinertial = True
    if any(params.com_offset):
        frame.ipos, frame.inertia, frame.iquat = frame_inertial(params)

    tau = params.motor_time_constant
    jr = params.rotor_inertia
    # kv of the spin servo: J_r / tau gives the first-order lag exactly; tau = 0 a stiff servo
    spin_kv = jr / tau if tau > 0 else SPIN_SERVO_STEPS * jr / rates.physics_dt

    for i, ((ux, uy), spin, yaw) in enumerate(zip(ROTOR_DIRECTIONS, ROTOR_SPIN_SIGNS, ROTOR_YAW_SIGNS), start=1):
        pos = [ux * l, uy * l, 0.0]
        need("site", f"thrust{i}").pos = pos
        rotor = need("body", f"rotor{i}")
        rotor.pos = pos
        rotor.mass = ROTOR_MASS_KG
        rotor.inertia = list(rotor_body_inertia(params))
        rotor.explicitinertial = True
        need("geom", f"housing{i}").pos = [ux * l, uy * l, 0.02]

        thrust = need("actuator", f"rotor{i}")
        # thrust_gain scales the actuator's force: the thrust and, through the gear, its drag torque
        thrust.gainprm[0] = b * kv * kv * params.thrust_gain[i - 1]
        thrust.gear = [0.0, 0.0, 1.0, 0.0, 0.0, yaw * d / b]
        if tau > 0:
            thrust.dyntype = mujoco.mjtDyn.mjDYN_FILTEREXACT
            thrust.dynprm[0] = tau

        servo = need("actuator", f"spin{i}")
        joint = need("joint", f"spin{i}")
        if jr > 0:
            servo.gainprm[0] = spin * kv * spin_kv
            servo.biasprm[:3] = [0.0, 0.0, -spin_kv]
            if params.rotor_reaction:
                # a motor between frame and rotor: its torque reacts on the frame
                servo.trntype = mujoco.mjtTrn.mjTRN_JOINT
                servo.target = f"spin{i}"
                servo.gear = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        else:
            spec.delete(servo)
            spec.delete(joint)

    arms = {"arm_x": [l, 0.012, 0.012], "arm_y": [0.012, l, 0.012]}
    for name, size in arms.items():
        need("geom", name).size = size

    tendon = need("tendon", "tilt_limit")
    if params.tilt_limited:
        tendon.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        tendon.range = [0.0, tilt_tendon_length(math.radians(params.tilt_limit_deg))]
    else:
        tendon.limited = mujoco.mjtLimited.mjLIMITED_FALSE
    return spec


def frame_inertial(params: PlantParams) -> tuple[list[float], list[float], list[float]]:
    """The frame body's centre, principal inertia there and its axes (iquat, wxyz) for ``com_offset``."""
    c, about_centre = frame_central_inertia(params)
    lam, axes = np.linalg.eigh(about_centre)
    if np.linalg.det(axes) < 0:
        axes[:, 0] = -axes[:, 0]
    iquat = np.zeros(4)
    mujoco.mju_mat2Quat(iquat, np.ascontiguousarray(axes).ravel())
    return [float(x) for x in c], [float(x) for x in lam], [float(x) for x in iquat]


def build_plant(params: PlantParams, rates: RateParams, model_path: Path = DEFAULT_MODEL) -> Plant:
    spec = build_spec(params, rates, model_path)
    try:
        model = spec.compile()
    except Exception as exc:
        raise ModelError(f"model: {model_path} does not compile: {_mujoco_message(exc)}") from exc

    def actuator_id(name: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)

    gimbal = params.joint == "gimbal"
    pivot = model.joint(GIMBAL_HINGES[0][0] if gimbal else "pivot")
    # per-axis values: MJCF's damping/frictionloss on a ball joint would set all three dofs alike;
    # the gimbal's dofs are its hinges yaw, pitch, roll, the keys' components roll, pitch, yaw (x, y, z)
    dof = slice(int(pivot.dofadr[0]), int(pivot.dofadr[0]) + 3)
    axes = list(pivot_axes(params))
    model.dof_damping[dof] = np.asarray(params.joint_damping)[axes]
    # the constraint holds up to the breakaway level; while sliding, loop.physics gives back the excess
    # the Stribeck curve has lost at that speed, so that the net friction is F(v)
    model.dof_frictionloss[dof] = (np.asarray(params.joint_friction) + np.asarray(params.joint_breakaway))[axes]
    if gimbal:  # the yaw shaft and pitch yoke: kinetic energy 1/2 J theta_dot^2 per hinge, exactly a dof's armature
        model.dof_armature[dof] = np.asarray(params.gimbal_inertia)[axes]
    # MuJoCo's friction is a soft constraint: its defaults let a torque at 60 % of the band creep at
    # 2e-4 rad/s; the stiffest stable time constant (2 steps) and impedance 0.99 bring it to 2e-6
    model.dof_solref[dof] = (2.0 * rates.physics_dt, 1.0)
    model.dof_solimp[dof, :2] = (0.99, 0.99)
    spin_joints = [model.joint(f"spin{i}") for i in range(1, 5)] if params.has_rotors else []
    plant = Plant(
        model=model,
        params=params,
        thrust_actuators=tuple(actuator_id(f"rotor{i}") for i in range(1, 5)),  # type: ignore[arg-type]
        spin_actuators=tuple(actuator_id(f"spin{i}") for i in range(1, 5)) if params.has_rotors else (),
        spin_qpos=tuple(int(j.qposadr[0]) for j in spin_joints),
        spin_dof=tuple(int(j.dofadr[0]) for j in spin_joints),
        pivot_qpos=int(pivot.qposadr[0]),
        pivot_dof=int(pivot.dofadr[0]),
        frame_body=int(model.body("hover").id),
    )
    _check_layout(plant, model_path)
    return plant


def _check_layout(plant: Plant, model_path: Path) -> None:
    """The loop writes ctrl as (V1^2..V4^2, V1..V4) and reads quat_wxyz, omega_B (or the gimbal's
    hinges) and the rotors by position: a model with other actuators, joints or order would run silently wrong."""
    model = plant.model
    expected_nu = 8 if plant.spin_actuators else 4
    order = plant.thrust_actuators + plant.spin_actuators
    n_pivot = 3 if plant.gimbal else 1  # joints
    hinges = tuple(int(model.joint(name).qposadr[0]) for name, _ in GIMBAL_HINGES) if plant.gimbal else (0, 1, 2)
    nq = plant.pivot_nq
    problems = []
    if model.nu != expected_nu or order != tuple(range(expected_nu)):
        problems.append(f"actuators must be rotor1..4 then spin1..4 and nothing else (found {model.nu})")
    if model.njnt != n_pivot + len(plant.spin_qpos) or plant.pivot_qpos != 0 or plant.pivot_dof != 0 or hinges != (0, 1, 2):
        problems.append("joints must be the pivot (a ball joint, or the gimbal's yaw, pitch, roll hinges) first, then spin1..4 and nothing else")
    if plant.spin_qpos and (plant.spin_qpos != tuple(range(nq, nq + 4)) or plant.spin_dof != (3, 4, 5, 6)):
        problems.append("spin1..4 must follow the pivot in order")
    if problems:
        raise ModelError(f"model: {model_path} is not laid out as models/hover.xml: {problems[0]}")


def gimbal_state(euler_rad: np.ndarray, omega_B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The gimbal's hinge angles and rates (yaw, pitch, roll; (..., 3) each) of Z-Y-X angles (roll,
    pitch, yaw, rad) and body rates omega_B: the inverse of :func:`hover_twin.core.loop.gimbal_omega`
    (|pitch| < 90 deg)."""
    euler, w = np.asarray(euler_rad, dtype=float), np.asarray(omega_B, dtype=float)
    roll, pitch = euler[..., 0], euler[..., 1]
    sr, cr, sp, cp = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
    yaw_dot = (sr * w[..., 1] + cr * w[..., 2]) / cp
    rates = np.stack([yaw_dot, cr * w[..., 1] - sr * w[..., 2], w[..., 0] + sp * yaw_dot], axis=-1)
    return euler[..., ::-1].copy(), rates


@lru_cache(maxsize=16)
def cached_plant(plant: PlantParams, rates: RateParams, model_path: Path = DEFAULT_MODEL) -> Plant:
    """Compiled plants are immutable in use (each run gets its own MjData): every driver shares them."""
    return build_plant(plant, rates, model_path)

"""Parameters of the twin: plant truth, controller estimates, gains, actuator, sensor, rates, scenario.

Defaults are those of CONVENTIONS.md (paper Table 1 and Quanser's data). Every dataclass is frozen;
make variations with ``dataclasses.replace``. Each one checks its own values on construction and
raises :class:`ParameterError` naming the offending key, so that a bad value never reaches MuJoCo.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from . import controllers

MOVING_MASS_KG = 2.85  # Quanser user manual; centred on the pivot (unless plant.com_offset says otherwise)
MAX_COM_OFFSET_M = 0.05  # a centre of mass further off the pivot than this is no longer this rig
ROTOR_MASS_KG = 0.05  # rotating mass per rotor; only its share of the inertia about the pivot matters
# a thrust curve's linear share c: identify fits up to 200 V; at 1000 V the curve is linear within 2.4 % up to 24 V
# (only b c matters beyond), and a c near the float range made the thrust inf (MuJoCo's BADCTRL)
MAX_THRUST_LINEAR_V = 1000.0
# the longest run: 1e6 s (11.6 days) at 500 Hz is 5e8 periods, and the CSV's 10 digits still tell its times
# apart; a longer --duration or reference is refused up front instead of running until killed
MAX_DURATION_S = 1e6
SPIN_SERVO_STEPS = 50.0  # ideal motor: spin servo gain kv = 50 J_r / dt (implicit, settles in ~1 step)

SCENARIOS = ("pitch", "roll", "pitch-experiment", "roll-experiment", "custom", "square", "file")
# the paper's family of runs (its simulations, the sweep's and check-gains' defaults): roll = pitch = yaw
# initial angles in deg, each tracking pitch and roll
PAPER_ANGLES = (5.0, 10.0, 15.0, 20.0, 25.0)
PAPER_SCENARIOS = ("pitch", "roll")
AXES = ("roll", "pitch", "yaw")
# the pivot: one ball joint (the paper's rigid body) or the rig's gimbal, hinges yaw (world z), then pitch, then roll
JOINTS = ("ball", "gimbal")
FILTER_INITS = ("zero", "bumpless")


class ParameterError(ValueError):
    """A parameter has a value the twin cannot use; ``key`` names it as in the config file."""

    def __init__(self, key: str, message: str):
        super().__init__(f"{key}: {message}")
        self.key = key


def tilt_deg(roll_deg, pitch_deg):
    """The angle between body z and world z of Z-Y-X Euler angles, deg: acos(cos roll cos pitch) (arrays too)."""
    import numpy as np

    cos_tilt = np.clip(np.cos(np.radians(roll_deg)) * np.cos(np.radians(pitch_deg)), -1.0, 1.0)
    return np.degrees(np.arccos(cos_tilt))


def _finite_positive(key: str, value: float) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise ParameterError(key, f"expected a number, got {value!r}")
    if not math.isfinite(value) or value <= 0:
        raise ParameterError(key, f"expected a finite number > 0, got {value!r}")


def _finite_nonneg(key: str, value: float) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise ParameterError(key, f"expected a number, got {value!r}")
    if not math.isfinite(value) or value < 0:
        raise ParameterError(key, f"expected a finite number >= 0, got {value!r}")


def _vector(key: str, value, n: int, *, positive: bool) -> tuple[float, ...]:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != n:
        raise ParameterError(key, f"expected a list of {n} numbers, got {value!r}")
    out = []
    for i, v in enumerate(value):
        if positive:
            _finite_positive(f"{key}[{i}]", v)
        elif not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise ParameterError(f"{key}[{i}]", f"expected a finite number, got {v!r}")
        out.append(float(v))
    return tuple(out)


def _vector3(key: str, value, *, positive: bool) -> tuple[float, float, float]:
    return _vector(key, value, 3, positive=positive)  # type: ignore[return-value]


@dataclass(frozen=True)
class PlantParams:
    """The simulated test bed's true parameters (what the controller does not know).

    A real rig's own physics beyond the ideal rig (docs/rig-physics.md), each off at its default:

    - ``joint_breakaway`` F_b, N m about body x, y, z (the ball joint's dofs, like ``qfrc_applied``):
      stiction. An axis at rest holds up to F_c + F_b (F_c = ``joint_friction``); sliding at omega it
      feels F(omega) = F_c + F_b exp(-(omega / v_s)^2), v_s = ``stribeck_speed`` in rad/s. 0: Coulomb only.
    - ``thrust_gain`` g_i, 1, per rotor 1..4 (CONVENTIONS.md's numbering): F_i = g_i b (Kv V_i)^2 and the
      drag torque alike, so tau_y = b l Kv^2 (g3 V3^2 - g1 V1^2) etc. 1: eq. (2).
    - ``motor_slew_V_s`` S, V/s: the effective voltage W_i (the rotor turns at Kv W_i) moves at most S
      per second, from rest at the run's start (an amplifier's current limit: Kt I_max / (J_r Kv)). 0: none.
    """

    inertia: tuple[float, float, float] = (0.0552, 0.0552, 0.110)  # kg m^2 about body x, y, z at the pivot
    thrust_coef: float = 3.935e-6  # b, N/(rad/s)^2
    drag_coef: float = 1.193e-7  # d, N m/(rad/s)^2
    voltage_const: float = 54.945  # Kv, rad/(s V)
    arm_length: float = 0.197  # l, m
    rotor_inertia: float = 3.0e-5  # J_r, kg m^2 (estimate; 0 removes the spinning rotors)
    motor_time_constant: float = 0.0  # s, first-order lag of thrust and rotor speed (0 = ideal)
    tilt_limit_deg: float = 37.5  # angle between body z and world z; inf = no limit
    rotor_reaction: bool = False  # apply -J_r dOmega/dt of the motors to the frame (not in eq. 2)
    # a real rig's own effects (CONVENTIONS.md, "A real rig's own effects"); zero is the ideal rig of the paper
    joint_damping: tuple[float, float, float] = (0.0, 0.0, 0.0)  # viscous, N m s/rad about body x, y, z
    joint_friction: tuple[float, float, float] = (0.0, 0.0, 0.0)  # Coulomb (a stiction band), N m about body x, y, z
    com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # centre of the whole moving mass from the pivot, m, body axes
    # thrust curve: F = b Kv^2 s (s + c), s = max(V - V0, 0), and the drag torque alike; c = V0 = 0 is eq. (2)
    thrust_deadzone_V: float = 0.0  # V0, V: below it the motor does not turn
    thrust_linear_V: float = 0.0  # c, V: the linear share of the curve (c >> V: F ~ b Kv^2 c V, Quanser's F = Kf V)
    # stiction and the Stribeck effect (docs/rig-physics.md): the friction about body axis i falls from the
    # breakaway level F_c + joint_breakaway[i] at rest to joint_friction's F_c, F(v) = F_c + F_b exp(-(v / v_s)^2)
    joint_breakaway: tuple[float, float, float] = (0.0, 0.0, 0.0)  # F_b, N m above the Coulomb level, body x, y, z; 0 = off
    stribeck_speed: float = 0.05  # v_s, rad/s: the speed over which the breakaway excess falls off
    # per-rotor thrust gain: rotor i's thrust and drag torque times thrust_gain[i] (1 = eq. 2's rotor)
    thrust_gain: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    # the motors' speed, as the voltage W of eq. 2 that would hold it, moves at most this fast (an amplifier's
    # current limit: Kt I_max / (J_r Kv)), V/s; 0 = no limit
    motor_slew_V_s: float = 0.0
    # "gimbal": three hinges (intrinsic Z-Y-X, the encoders' angles); joint_damping/joint_friction then act on the
    # roll, pitch and yaw hinges (components x, y, z as above)
    joint: str = "ball"
    # the gimbal's moving parts besides the frame, kg m^2, as inertia on the roll, pitch, yaw hinges (MuJoCo's
    # per-dof armature): pitch the yoke's about the pitch axis, yaw the yaw shaft's and the yoke's about the vertical
    gimbal_inertia: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self):
        object.__setattr__(self, "inertia", _vector3("plant.inertia", self.inertia, positive=True))
        for key in ("joint_damping", "joint_friction"):
            value = _vector3(f"plant.{key}", getattr(self, key), positive=False)
            if min(value) < 0:
                raise ParameterError(f"plant.{key}", f"expected numbers >= 0, got {list(value)}")
            object.__setattr__(self, key, value)
        object.__setattr__(self, "com_offset", _vector3("plant.com_offset", self.com_offset, positive=False))
        if max(abs(c) for c in self.com_offset) > MAX_COM_OFFSET_M:
            raise ParameterError("plant.com_offset", f"expected offsets within +/-{MAX_COM_OFFSET_M} m of the pivot, got {list(self.com_offset)}")
        _finite_nonneg("plant.thrust_deadzone_V", self.thrust_deadzone_V)
        _finite_nonneg("plant.thrust_linear_V", self.thrust_linear_V)
        if self.thrust_linear_V > MAX_THRUST_LINEAR_V:
            raise ParameterError(
                "plant.thrust_linear_V", f"expected at most {MAX_THRUST_LINEAR_V:g} V (linear enough: scale thrust_coef), got {self.thrust_linear_V!r}"
            )
        breakaway = _vector3("plant.joint_breakaway", self.joint_breakaway, positive=False)
        if min(breakaway) < 0:
            raise ParameterError("plant.joint_breakaway", f"expected numbers >= 0 (the excess over joint_friction), got {list(breakaway)}")
        object.__setattr__(self, "joint_breakaway", breakaway)
        _finite_positive("plant.stribeck_speed", self.stribeck_speed)
        object.__setattr__(self, "thrust_gain", _vector("plant.thrust_gain", self.thrust_gain, 4, positive=True))
        _finite_nonneg("plant.motor_slew_V_s", self.motor_slew_V_s)
        jx, jy, jz = self.inertia
        if jx + jy < jz * (1 - 1e-9) or jx + jz < jy * (1 - 1e-9) or jy + jz < jx * (1 - 1e-9):
            raise ParameterError("plant.inertia", f"not physical: {self.inertia} violates the triangle inequality")
        for key in ("thrust_coef", "drag_coef", "voltage_const", "arm_length"):
            _finite_positive(f"plant.{key}", getattr(self, key))
        _finite_nonneg("plant.rotor_inertia", self.rotor_inertia)
        _finite_nonneg("plant.motor_time_constant", self.motor_time_constant)
        t = self.tilt_limit_deg
        if not isinstance(t, (int, float)) or isinstance(t, bool) or math.isnan(t) or not (0 < t < 90 or t == math.inf):
            raise ParameterError("plant.tilt_limit_deg", f"expected a number in (0, 90) or inf, got {t!r}")
        if self.joint not in JOINTS:
            raise ParameterError("plant.joint", f"expected one of {', '.join(JOINTS)}, got {self.joint!r}")
        gimbal_inertia = _vector3("plant.gimbal_inertia", self.gimbal_inertia, positive=False)
        if min(gimbal_inertia) < 0:
            raise ParameterError("plant.gimbal_inertia", f"expected numbers >= 0, got {list(gimbal_inertia)}")
        if any(gimbal_inertia) and self.joint != "gimbal":
            raise ParameterError("plant.gimbal_inertia", 'the inertia of the gimbal\'s hinges needs plant.joint = "gimbal"')
        object.__setattr__(self, "gimbal_inertia", gimbal_inertia)
        if not isinstance(self.rotor_reaction, bool):
            raise ParameterError("plant.rotor_reaction", f"expected true or false, got {self.rotor_reaction!r}")
        self.frame_inertia()  # raises if the rotors alone outweigh the given inertia
        self.frame_central_inertia()  # raises if com_offset leaves the frame no physical inertia

    @property
    def input_gain(self) -> tuple[float, float, float]:
        """Diagonal of B (eq. 4), N m / V^2."""
        kv2 = self.voltage_const**2
        return (self.thrust_coef * self.arm_length * kv2,) * 2 + (self.drag_coef * kv2,)

    @property
    def ideal_thrust_curve(self) -> bool:
        """F = b (Kv V)^2 of eq. (2)."""
        return self.thrust_deadzone_V == 0.0 and self.thrust_linear_V == 0.0

    @property
    def has_stiction(self) -> bool:
        """A breakaway torque above the Coulomb level on some axis."""
        return any(self.joint_breakaway)

    @property
    def has_rotors(self) -> bool:
        return self.rotor_inertia > 0

    @property
    def tilt_limited(self) -> bool:
        return math.isfinite(self.tilt_limit_deg)

    def rotor_body_inertia(self) -> tuple[float, float, float]:
        """Principal inertia of one rotor about its own centre: a thin disc spinning about z."""
        jr = self.rotor_inertia
        return (jr / 2, jr / 2, jr)

    def frame_inertia(self) -> tuple[float, float, float]:
        """Inertia of the frame body alone, so that the frame with its four rotors has ``inertia``.

        Two rotors on the x arm add m l^2 about y and z, two on the y arm about x and z, and each
        adds its own J_r / 2 about x and y. About z each rotor's own J_r takes part in the yaw
        motion only if its motor holds the speed relative to the frame (``rotor_reaction``): the
        default servos hold the rotor's absolute spin, so the frame itself carries that 4 J_r.
        """
        m_l2 = ROTOR_MASS_KG * self.arm_length**2
        jp, _, jr = self.rotor_body_inertia()
        spin_share = 4 * jr if self.rotor_reaction else 0.0
        share = (4 * jp + 2 * m_l2, 4 * jp + 2 * m_l2, 4 * m_l2 + spin_share)
        frame = tuple(j - s for j, s in zip(self.inertia, share))
        fx, fy, fz = frame
        if min(frame) <= 0 or fx + fy < fz * (1 - 1e-9):
            raise ParameterError(
                "plant.inertia",
                f"{self.inertia} is too small for four rotors of {ROTOR_MASS_KG} kg at "
                f"l = {self.arm_length} m with J_r = {self.rotor_inertia}",
            )
        return frame  # type: ignore[return-value]

    def frame_central_inertia(self):
        """(centre of the frame body in B, m; its 3x3 inertia about that centre, kg m^2) for ``com_offset``.

        The rotors sit symmetrically about the pivot, so the frame alone carries the whole moving
        mass's first moment; its inertia about the pivot stays :meth:`frame_inertia`, so the
        parallel-axis term comes off about its own centre."""
        import numpy as np

        frame_mass = MOVING_MASS_KG - 4 * ROTOR_MASS_KG
        c = np.asarray(self.com_offset) * (MOVING_MASS_KG / frame_mass)
        about_centre = np.diag(self.frame_inertia()) - frame_mass * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
        lam = np.linalg.eigvalsh(about_centre)
        if lam[0] <= 0 or lam[0] + lam[1] < lam[2] * (1 + 1e-9):  # MuJoCo refuses A + B < C
            raise ParameterError(
                "plant.com_offset",
                f"{list(self.com_offset)} m leaves the frame no physical inertia about its centre "
                "(a flat frame: its z offset is limited by J_x + J_y - J_z)",
            )
        return c, about_centre

    def mass_matrix_inertia(self) -> tuple[float, float, float]:
        """The pivot block of MuJoCo's mass matrix: ``inertia`` plus, with the default servos, the
        rotors' 4 J_r about z that the servos keep out of the yaw motion (see frame_inertia)."""
        extra = 0.0 if self.rotor_reaction or not self.has_rotors else 4 * self.rotor_inertia
        return (self.inertia[0], self.inertia[1], self.inertia[2] + extra)


@dataclass(frozen=True)
class EstimateParams:
    """The controller's constant best guesses of b, d, Kv, l (paper Table 1)."""

    thrust_coef: float = 4.317e-5
    drag_coef: float = 3.054e-6
    voltage_const: float = 34.341
    arm_length: float = 0.276

    def __post_init__(self):
        for key in ("thrust_coef", "drag_coef", "voltage_const", "arm_length"):
            _finite_positive(f"estimates.{key}", getattr(self, key))

    @property
    def input_gain(self) -> tuple[float, float, float]:
        """Diagonal of B_hat (eq. 31), N m / V^2."""
        kv2 = self.voltage_const**2
        return (self.thrust_coef * self.arm_length * kv2,) * 2 + (self.drag_coef * kv2,)


@dataclass(frozen=True)
class Gains:
    alpha: tuple[float, float, float] = (2.7, 3.0, 3.0)
    k: tuple[float, float, float] = (4.2, 0.7, 0.7)
    filter_init: str = "zero"  # "zero" (the paper's) or "bumpless" (p(0) = 2(k+alpha) e_v(0))

    def __post_init__(self):
        object.__setattr__(self, "alpha", _vector3("gains.alpha", self.alpha, positive=True))
        object.__setattr__(self, "k", _vector3("gains.k", self.k, positive=True))
        if self.filter_init not in FILTER_INITS:
            raise ParameterError("gains.filter_init", f"expected one of {FILTER_INITS}, got {self.filter_init!r}")


@dataclass(frozen=True)
class ActuatorParams:
    bias_voltage: float = 2.0  # V_b, V
    max_voltage: float = 24.0  # V_max, V; inf = no limit

    def __post_init__(self):
        _finite_nonneg("actuator.bias_voltage", self.bias_voltage)
        v = self.max_voltage
        if not isinstance(v, (int, float)) or isinstance(v, bool) or math.isnan(v):
            raise ParameterError("actuator.max_voltage", f"expected a number or inf, got {v!r}")
        if v <= self.bias_voltage:
            raise ParameterError("actuator.max_voltage", f"must exceed bias_voltage {self.bias_voltage}, got {v!r}")


@dataclass(frozen=True)
class SensorParams:
    counts_per_rev: int = 8192  # encoder counts per revolution; 0 = no quantisation
    noise: float = 0.10  # relative quaternion noise sigma (0.10 = the paper's "10 percent")
    seed: int = 0

    def __post_init__(self):
        c = self.counts_per_rev
        if not isinstance(c, int) or isinstance(c, bool) or c < 0:
            raise ParameterError("sensor.counts_per_rev", f"expected a whole number >= 0, got {c!r}")
        _finite_nonneg("sensor.noise", self.noise)
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ParameterError("sensor.seed", f"expected a whole number >= 0, got {self.seed!r}")


@dataclass(frozen=True)
class RateParams:
    """The ``[rates]`` table, and the one place that computes with its two rates: the periods of a
    duration, one second of periods, physics steps per period, the lengths of a period and of a
    physics step are the properties and methods below (tests/test_rates.py scans every other
    module for arithmetic on control_hz or physics_hz, or an inverted period)."""

    physics_hz: float = 1000.0
    control_hz: float = 500.0

    def __post_init__(self):
        _finite_positive("rates.physics_hz", self.physics_hz)
        _finite_positive("rates.control_hz", self.control_hz)
        ratio = self.physics_hz / self.control_hz
        if ratio < 1 - 1e-12 or abs(ratio - round(ratio)) > 1e-9:
            raise ParameterError(
                "rates.control_hz",
                f"physics_hz / control_hz must be a whole number >= 1, got {self.physics_hz:g} / {self.control_hz:g} = {ratio:g}",
            )

    @property
    def physics_dt(self) -> float:
        """s per physics step (MuJoCo's timestep)."""
        return 1.0 / self.physics_hz

    @property
    def control_dt(self) -> float:
        """s per control period."""
        return 1.0 / self.control_hz

    @property
    def substeps(self) -> int:
        """Physics steps per control period."""
        return int(round(self.physics_hz / self.control_hz))

    def period_count(self, duration_s: float) -> float:
        """``duration_s`` in control periods, not rounded."""
        return duration_s * self.control_hz

    def periods(self, duration_s: float) -> int:
        """The whole number of control periods nearest to ``duration_s``."""
        return int(round(self.period_count(duration_s)))

    def duration_s(self, periods):
        """How long ``periods`` control periods last, s (a number or an array). A run's clock is
        ``k * control_dt`` instead, which can differ from this in the last bit."""
        return periods / self.control_hz

    @property
    def periods_per_second(self) -> int:
        """One second of control periods (at least one): the chunk in which the drivers draw a run's
        inputs and hand over its rows."""
        return max(1, self.periods(1.0))

    def first_period_at(self, time_s: float) -> int:
        """The first control period that starts at or after ``time_s`` (within 1e-9 of a period)."""
        return math.ceil(self.period_count(time_s) - 1e-9)


SCENARIO_PRESETS: dict[str, dict] = {
    # the paper's simulation study (eq. 46) and experiment (Figs. 6-9: a 10 deg step on the other axis, from rest)
    "pitch": dict(track_axis="pitch", step_deg=(0.0, 0.0, 0.0), initial_euler_deg=(10.0, 10.0, 10.0)),
    "roll": dict(track_axis="roll", step_deg=(0.0, 0.0, 0.0), initial_euler_deg=(10.0, 10.0, 10.0)),
    "pitch-experiment": dict(track_axis="pitch", step_deg=(10.0, 0.0, 0.0), initial_euler_deg=(0.0, 0.0, 0.0)),
    "roll-experiment": dict(track_axis="roll", step_deg=(0.0, 10.0, 0.0), initial_euler_deg=(0.0, 0.0, 0.0)),
    "custom": dict(),
    # Quanser's lab: square waves per axis (the first switches of their sample log: pitch at 5 s, roll at 6.25 s)
    "square": dict(track_axis="none", step_deg=(0.0, 0.0, 0.0), initial_euler_deg=(0.0, 0.0, 0.0)),
    # a recorded reference (scenario.reference: a QUARC folder or a CSV of time_s, roll/pitch/yaw_des_deg)
    "file": dict(track_axis="none", step_deg=(0.0, 0.0, 0.0), initial_euler_deg=(0.0, 0.0, 0.0)),
}


@dataclass(frozen=True)
class ScenarioParams:
    """Reference trajectory and initial attitude. Presets fill track_axis and steps."""

    name: str = "pitch"
    initial_euler_deg: tuple[float, float, float] = (10.0, 10.0, 10.0)  # roll, pitch, yaw at t = 0
    duration: float = 20.0  # s
    amplitude_deg: float = 10.0  # eq. (46)
    frequency: float = 0.5  # rad/s, eq. (46)
    track_axis: str = "pitch"  # roll | pitch | yaw | none
    step_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)  # constant offsets on roll, pitch, yaw from t = 0
    # name = "square": A on roll, pitch, yaw for the first half of each period after the phase delay, -A
    # for the second half (before the delay: -A)
    square_amplitude_deg: tuple[float, float, float] = (4.0, 4.0, 5.0)
    square_period_s: tuple[float, float, float] = (12.5, 10.0, 40.0)
    square_phase_s: tuple[float, float, float] = (6.25, 5.0, 20.0)
    reference: str = ""  # name = "file": the path of the reference log

    def __post_init__(self):
        if self.name not in SCENARIOS:
            raise ParameterError("scenario.name", f"expected one of {', '.join(SCENARIOS)}, got {self.name!r}")
        object.__setattr__(
            self, "initial_euler_deg", _vector3("scenario.initial_euler_deg", self.initial_euler_deg, positive=False)
        )
        object.__setattr__(self, "step_deg", _vector3("scenario.step_deg", self.step_deg, positive=False))
        _finite_positive("scenario.duration", self.duration)
        if self.duration > MAX_DURATION_S:
            raise ParameterError("scenario.duration", f"{self.duration:g} s is longer than the longest run, {MAX_DURATION_S:g} s")
        _finite_nonneg("scenario.amplitude_deg", self.amplitude_deg)
        _finite_nonneg("scenario.frequency", self.frequency)
        if self.track_axis not in AXES + ("none",):
            raise ParameterError("scenario.track_axis", f"expected roll, pitch, yaw or none, got {self.track_axis!r}")
        object.__setattr__(self, "square_amplitude_deg", _vector3("scenario.square_amplitude_deg", self.square_amplitude_deg, positive=False))
        object.__setattr__(self, "square_period_s", _vector3("scenario.square_period_s", self.square_period_s, positive=True))
        object.__setattr__(self, "square_phase_s", _vector3("scenario.square_phase_s", self.square_phase_s, positive=False))
        if not isinstance(self.reference, str):
            raise ParameterError("scenario.reference", f"expected a path, got {self.reference!r}")
        if (self.name == "file") != bool(self.reference):
            raise ParameterError(
                "scenario.reference",
                "a file scenario needs reference = PATH (a QUARC folder or a CSV)" if self.name == "file"
                else f"only for scenario.name = \"file\", not {self.name!r}",
            )
        if abs(self.initial_euler_deg[1]) >= 89.0:
            raise ParameterError("scenario.initial_euler_deg", "pitch must lie inside (-89, 89) deg (gimbal lock)")
        preset = SCENARIO_PRESETS.get(self.name)
        if self.name != "custom" and (self.track_axis, self.step_deg) != (preset["track_axis"], preset["step_deg"]):
            raise ParameterError(
                "scenario.name",
                f"{self.name!r} tracks {preset['track_axis']} with steps {preset['step_deg']}; use ScenarioParams.preset() "
                "or name = \"custom\" for another axis or steps",
            )

    @classmethod
    def preset(cls, name: str, **overrides) -> "ScenarioParams":
        """A named scenario of the paper; ``overrides`` replace its fields (e.g. initial_euler_deg)."""
        presets = SCENARIO_PRESETS
        if name not in presets:
            raise ParameterError("scenario.name", f"expected one of {', '.join(SCENARIOS)}, got {name!r}")
        return cls(name=name, **{**presets[name], **overrides})


@dataclass(frozen=True)
class LqrParams:
    """Quanser's model constants, weights and rate filter (setup_lab_hover.m defaults)."""

    kf: float = 0.1188  # thrust per motor voltage, N/V
    kt: float = 0.0036  # reaction torque per motor voltage, N m/V
    arm_length: float = 7.75 * 0.0254  # L, pivot to motor, m
    jm: float = 1.91e-6  # motor rotor inertia, kg m^2
    mass: float = 2.85  # moving mass, kg (four equal shares at the motors)
    # yaw, pitch, roll, rates; >= 0 (Q positive semi-definite; the LQR design checks (A, Q^1/2) detectable)
    q_diag: tuple[float, ...] = (150.0, 100.0, 100.0, 0.0, 20.0, 20.0)
    r_diag: tuple[float, ...] = (0.01, 0.01, 0.01, 0.01)  # front, back, left, right; > 0
    bias_voltage: float = 2.0  # V_bias, V (Quanser's lab script)
    filter_cutoff_hz: float = 20.0
    filter_damping: float = 0.6
    command_rate_limit_deg_s: float = 60.0  # the reference angles move at most this fast (inf: no limit)

    def __post_init__(self):
        for key in ("kf", "kt", "arm_length", "mass", "filter_cutoff_hz", "filter_damping"):
            _finite_positive(f"lqr.{key}", getattr(self, key))
        limit = self.command_rate_limit_deg_s
        if isinstance(limit, bool) or not isinstance(limit, (int, float)) or math.isnan(limit) or limit <= 0:
            raise ParameterError("lqr.command_rate_limit_deg_s", f"expected a number > 0 (inf: no limit), got {limit!r}")
        for key in ("jm", "bias_voltage"):
            _finite_nonneg(f"lqr.{key}", getattr(self, key))
        # tuples of floats also keep the dataclass hashable for the gain cache
        q_diag = _vector("lqr.q_diag", self.q_diag, 6, positive=False)
        for i, v in enumerate(q_diag):
            if v < 0:
                raise ParameterError(f"lqr.q_diag[{i}]", f"expected a finite number >= 0, got {v!r}")
        object.__setattr__(self, "q_diag", tuple(v + 0.0 for v in q_diag))  # -0.0 as 0.0
        object.__setattr__(self, "r_diag", _vector("lqr.r_diag", self.r_diag, 4, positive=True))

    @property
    def jeq(self) -> float:
        """Inertia of one motor's share about the pivot, kg m^2."""
        return self.jm + self.mass / 4 * self.arm_length**2

    @property
    def inertia(self) -> tuple[float, float, float]:
        """(J_yaw, J_pitch, J_roll), kg m^2."""
        return (4 * self.jeq, 2 * self.jeq, 2 * self.jeq)


@dataclass(frozen=True)
class PolicyParams:
    """A learned policy's file (``hover_twin.controllers.mlp``; ``scripts/train_policy.py`` writes one)."""

    weights: str = ""  # path of the .npz; a relative path is taken from the working directory, as scenario.reference

    def __post_init__(self):
        if not isinstance(self.weights, str):
            raise ParameterError("policy.weights", f"expected a path, got {self.weights!r}")
        if self.weights:
            from .controllers.mlp import read_policy

            read_policy(self.weights)  # a missing or malformed file is refused with the config, before any run


@dataclass(frozen=True)
class DisturbanceParams:
    """External torques on the frame in body axes (they turn with the frame), applied every physics step."""

    torque_body: tuple[float, float, float] = (0.0, 0.0, 0.0)  # N m, constant, for torque_start <= t < torque_end
    torque_start: float = 0.0  # s
    torque_end: float = math.inf  # s
    sinusoid_amplitude: tuple[float, float, float] = (0.0, 0.0, 0.0)  # N m: a sin(w t + phase) per axis
    sinusoid_frequency: float = 0.0  # w, rad/s
    sinusoid_phase: float = 0.0  # rad
    gust_std: tuple[float, float, float] = (0.0, 0.0, 0.0)  # N m, stationary std of an Ornstein-Uhlenbeck torque
    gust_time_constant: float = 1.0  # s, its correlation time

    def __post_init__(self):
        for key in ("torque_body", "sinusoid_amplitude"):
            object.__setattr__(self, key, _vector3(f"disturbance.{key}", getattr(self, key), positive=False))
        object.__setattr__(self, "gust_std", _vector("disturbance.gust_std", self.gust_std, 3, positive=False))
        if min(self.gust_std) < 0:
            raise ParameterError("disturbance.gust_std", f"expected standard deviations >= 0, got {self.gust_std!r}")
        _finite_nonneg("disturbance.torque_start", self.torque_start)
        end = self.torque_end
        if not isinstance(end, (int, float)) or isinstance(end, bool) or math.isnan(end) or end < self.torque_start:
            raise ParameterError("disturbance.torque_end", f"expected a number >= torque_start ({self.torque_start:g}) or inf, got {end!r}")
        _finite_nonneg("disturbance.sinusoid_frequency", self.sinusoid_frequency)
        if not isinstance(self.sinusoid_phase, (int, float)) or isinstance(self.sinusoid_phase, bool) or not math.isfinite(self.sinusoid_phase):
            raise ParameterError("disturbance.sinusoid_phase", f"expected a finite number, got {self.sinusoid_phase!r}")
        _finite_positive("disturbance.gust_time_constant", self.gust_time_constant)

    @property
    def active(self) -> bool:
        return any(self.torque_body) or any(self.sinusoid_amplitude) or self.has_gust

    @property
    def has_gust(self) -> bool:
        return any(self.gust_std)


@dataclass(frozen=True)
class FaultParams:
    """Injected faults: a weak motor, measurement latency, encoder dropouts."""

    motor: int = 0  # 1..4: that motor's thrust and drag torque scaled by motor_efficiency; 0 = none
    motor_efficiency: float = 1.0  # 0..1
    motor_fault_time: float = 0.0  # s, from when
    sensor_delay_periods: int = 0  # the controller gets the measurement of that many control periods ago
    encoder_dropout_probability: float = 0.0  # per sample after the first: the reading repeats the previous one

    def __post_init__(self):
        if not isinstance(self.motor, int) or isinstance(self.motor, bool) or not 0 <= self.motor <= 4:
            raise ParameterError("faults.motor", f"expected 1..4 (or 0 for none), got {self.motor!r}")
        e = self.motor_efficiency
        if not isinstance(e, (int, float)) or isinstance(e, bool) or not 0.0 <= e <= 1.0:
            raise ParameterError("faults.motor_efficiency", f"expected a number in [0, 1], got {e!r}")
        _finite_nonneg("faults.motor_fault_time", self.motor_fault_time)
        d = self.sensor_delay_periods
        if not isinstance(d, int) or isinstance(d, bool) or not 0 <= d <= MAX_SENSOR_DELAY_PERIODS:
            raise ParameterError("faults.sensor_delay_periods", f"expected a whole number in [0, {MAX_SENSOR_DELAY_PERIODS}], got {d!r}")
        p = self.encoder_dropout_probability
        if not isinstance(p, (int, float)) or isinstance(p, bool) or not 0.0 <= p < 1.0:
            raise ParameterError("faults.encoder_dropout_probability", f"expected a probability in [0, 1), got {p!r}")

    @property
    def active(self) -> bool:
        return (self.motor and self.motor_efficiency != 1.0) or self.sensor_delay_periods > 0 or self.encoder_dropout_probability > 0


MAX_SENSOR_DELAY_PERIODS = 10_000

@dataclass(frozen=True)
class ControllerParams:
    """Which controller runs: a name of :data:`hover_twin.controllers.REGISTRY` (its parameters in its own tables)."""

    name: str = controllers.DEFAULT

    def __post_init__(self):
        if self.name not in controllers.NAMES:
            raise ParameterError("controller.name", f"expected one of {', '.join(controllers.NAMES)}, got {self.name!r}")


@dataclass(frozen=True)
class RunConfig:
    """Everything one closed-loop run needs."""

    plant: PlantParams = field(default_factory=PlantParams)
    estimates: EstimateParams = field(default_factory=EstimateParams)
    gains: Gains = field(default_factory=Gains)
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    sensor: SensorParams = field(default_factory=SensorParams)
    rates: RateParams = field(default_factory=RateParams)
    scenario: ScenarioParams = field(default_factory=ScenarioParams)
    controller: ControllerParams = field(default_factory=ControllerParams)
    lqr: LqrParams = field(default_factory=LqrParams)
    disturbance: DisturbanceParams = field(default_factory=DisturbanceParams)
    faults: FaultParams = field(default_factory=FaultParams)
    policy: PolicyParams = field(default_factory=PolicyParams)

    def __post_init__(self):
        if self.plant.joint == "gimbal" and self.disturbance.active:
            # the compiled loop writes the disturbance as the ball joint's body-axis generalised forces
            raise ParameterError("disturbance", 'external torques are not modelled on plant.joint = "gimbal" (use "ball")')
        if self.plant.tilt_limited:
            roll, pitch, _ = self.scenario.initial_euler_deg
            tilt = float(tilt_deg(roll, pitch))
            if tilt > self.plant.tilt_limit_deg:
                raise ParameterError(
                    "scenario.initial_euler_deg",
                    f"initial tilt {tilt:.2f} deg is beyond plant.tilt_limit_deg = {self.plant.tilt_limit_deg:g}",
                )
        if self.plant.thrust_deadzone_V >= self.actuator.max_voltage:
            raise ParameterError(
                "plant.thrust_deadzone_V",
                f"{self.plant.thrust_deadzone_V:g} V is not below actuator.max_voltage = {self.actuator.max_voltage:g} V "
                "(no motor would turn)",
            )
        duration_periods = self.rates.period_count(self.scenario.duration)
        if duration_periods < 1 - 1e-9:
            raise ParameterError("scenario.duration", f"shorter than one control period ({self.rates.control_dt:g} s)")
        if abs(duration_periods - round(duration_periods)) > 1e-6 * max(1.0, duration_periods):
            raise ParameterError(
                "scenario.duration",
                f"{self.scenario.duration:g} s is not a whole number of control periods of {self.rates.control_dt:g} s",
            )

    @property
    def input_gain_mismatch(self) -> tuple[float, float, float]:
        """Diagonal of Lambda = B B_hat^-1 (eq. 33)."""
        return tuple(b / bh for b, bh in zip(self.plant.input_gain, self.estimates.input_gain))  # type: ignore[return-value]

    @property
    def n_periods(self) -> int:
        return self.rates.periods(self.scenario.duration)

    def ideal(self) -> "RunConfig":
        """The paper's idealised plant: no quantisation, no noise, V_max = inf, J_r = 0, no lag, no tilt limit."""
        return dataclasses.replace(
            self, **{table: dataclasses.replace(getattr(self, table), **fields) for table, fields in IDEAL_OVERRIDES.items()}
        )


# what --ideal changes, by config table; applied before validation by the command line
IDEAL_OVERRIDES: dict[str, dict] = {
    "plant": {"rotor_inertia": 0.0, "motor_time_constant": 0.0, "tilt_limit_deg": math.inf, "rotor_reaction": False},
    "actuator": {"max_voltage": math.inf},
    "sensor": {"counts_per_rev": 0, "noise": 0.0},
}

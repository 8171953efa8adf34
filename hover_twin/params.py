"""Parameters of the twin: the tables every run reads (plant truth, actuator, sensor, rates, scenario,
controller, disturbance, faults) and :class:`RunConfig`, which adds each registered controller's own.

A controller's tables (the paper's estimates and gains, the LQR's, the policy's) live with that
controller (``hover_twin.controllers.*_params``); :class:`RunConfig` gets a field per table from the
registry (:mod:`hover_twin.controllers`). Defaults are those of CONVENTIONS.md (paper Table 1 and
Quanser's data). Every dataclass is frozen; make variations with ``dataclasses.replace``. Each one
checks its own values on construction and raises :class:`~hover_twin.param_checks.ParameterError`
naming the offending key, so that a bad value never reaches MuJoCo. Light: no numpy at import.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from . import controllers
from .inertia import frame_central_inertia
from .param_checks import ParameterError, finite_nonneg, finite_positive, vector, vector3

MAX_COM_OFFSET_M = 0.05  # a centre of mass further off the pivot than this is no longer this rig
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


def tilt_deg(roll_deg, pitch_deg):
    """The angle between body z and world z of Z-Y-X Euler angles, deg: acos(cos roll cos pitch) (arrays too)."""
    import numpy as np

    cos_tilt = np.clip(np.cos(np.radians(roll_deg)) * np.cos(np.radians(pitch_deg)), -1.0, 1.0)
    return np.degrees(np.arccos(cos_tilt))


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

    Attributes:
        inertia: J_x, J_y, J_z of frame and rotors about the pivot, kg m^2, body axes (triangle inequality).
        thrust_coef: b of eq. (2), N/(rad/s)^2.
        drag_coef: d of eq. (2), N m/(rad/s)^2.
        voltage_const: Kv of eq. (2), rad/(s V).
        arm_length: l of eq. (2), m.
        rotor_inertia: J_r, kg m^2 (0: no spinning rotors).
        motor_time_constant: first-order lag of thrust and rotor speed, s (0: ideal).
        tilt_limit_deg: the rig's stop on the angle between body z and world z (inf: none).
        rotor_reaction: the motors' reaction torque -J_r dOmega/dt on the frame (not in eq. 2).
        joint_damping: viscous friction per body axis, N m s/rad.
        joint_friction: Coulomb friction (a stiction band) per body axis, N m.
        com_offset: the moving mass's centre from the pivot, m, body axes (within ``MAX_COM_OFFSET_M``).
        thrust_deadzone_V: V0 of the thrust curve F = b Kv^2 s (s + c), s = max(V - V0, 0), V.
        thrust_linear_V: c of that curve, V (0 with V0 = 0: eq. 2).
        joint_breakaway: F_b of the stiction above, N m over the Coulomb level per body axis (0: off).
        stribeck_speed: v_s of the stiction above, rad/s.
        thrust_gain: g_1..g_4 above.
        motor_slew_V_s: S above.
        joint: ``"ball"`` (the paper's rigid body on a ball joint) or ``"gimbal"`` (the rig's three hinges).
        gimbal_inertia: the gimbal's moving parts on the roll, pitch, yaw hinges, kg m^2 (``joint = "gimbal"`` only).

    Raises:
        ParameterError: on construction, naming the key (``plant.<field>``), also for an inertia the
            rotors outweigh or a ``com_offset`` that leaves the frame no physical inertia
            (:mod:`hover_twin.inertia`).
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
        object.__setattr__(self, "inertia", vector3("plant.inertia", self.inertia, positive=True))
        for key in ("joint_damping", "joint_friction"):
            value = vector3(f"plant.{key}", getattr(self, key), positive=False)
            if min(value) < 0:
                raise ParameterError(f"plant.{key}", f"expected numbers >= 0, got {list(value)}")
            object.__setattr__(self, key, value)
        object.__setattr__(self, "com_offset", vector3("plant.com_offset", self.com_offset, positive=False))
        if max(abs(c) for c in self.com_offset) > MAX_COM_OFFSET_M:
            raise ParameterError("plant.com_offset", f"expected offsets within +/-{MAX_COM_OFFSET_M} m of the pivot, got {list(self.com_offset)}")
        finite_nonneg("plant.thrust_deadzone_V", self.thrust_deadzone_V)
        finite_nonneg("plant.thrust_linear_V", self.thrust_linear_V)
        if self.thrust_linear_V > MAX_THRUST_LINEAR_V:
            raise ParameterError(
                "plant.thrust_linear_V", f"expected at most {MAX_THRUST_LINEAR_V:g} V (linear enough: scale thrust_coef), got {self.thrust_linear_V!r}"
            )
        breakaway = vector3("plant.joint_breakaway", self.joint_breakaway, positive=False)
        if min(breakaway) < 0:
            raise ParameterError("plant.joint_breakaway", f"expected numbers >= 0 (the excess over joint_friction), got {list(breakaway)}")
        object.__setattr__(self, "joint_breakaway", breakaway)
        finite_positive("plant.stribeck_speed", self.stribeck_speed)
        object.__setattr__(self, "thrust_gain", vector("plant.thrust_gain", self.thrust_gain, 4, positive=True))
        finite_nonneg("plant.motor_slew_V_s", self.motor_slew_V_s)
        jx, jy, jz = self.inertia
        if jx + jy < jz * (1 - 1e-9) or jx + jz < jy * (1 - 1e-9) or jy + jz < jx * (1 - 1e-9):
            raise ParameterError("plant.inertia", f"not physical: {self.inertia} violates the triangle inequality")
        for key in ("thrust_coef", "drag_coef", "voltage_const", "arm_length"):
            finite_positive(f"plant.{key}", getattr(self, key))
        finite_nonneg("plant.rotor_inertia", self.rotor_inertia)
        finite_nonneg("plant.motor_time_constant", self.motor_time_constant)
        t = self.tilt_limit_deg
        if not isinstance(t, (int, float)) or isinstance(t, bool) or math.isnan(t) or not (0 < t < 90 or t == math.inf):
            raise ParameterError("plant.tilt_limit_deg", f"expected a number in (0, 90) or inf, got {t!r}")
        if self.joint not in JOINTS:
            raise ParameterError("plant.joint", f"expected one of {', '.join(JOINTS)}, got {self.joint!r}")
        gimbal_inertia = vector3("plant.gimbal_inertia", self.gimbal_inertia, positive=False)
        if min(gimbal_inertia) < 0:
            raise ParameterError("plant.gimbal_inertia", f"expected numbers >= 0, got {list(gimbal_inertia)}")
        if any(gimbal_inertia) and self.joint != "gimbal":
            raise ParameterError("plant.gimbal_inertia", 'the inertia of the gimbal\'s hinges needs plant.joint = "gimbal"')
        object.__setattr__(self, "gimbal_inertia", gimbal_inertia)
        if not isinstance(self.rotor_reaction, bool):
            raise ParameterError("plant.rotor_reaction", f"expected true or false, got {self.rotor_reaction!r}")
        # raises if the rotors alone outweigh the given inertia, or com_offset leaves the frame none about its centre
        frame_central_inertia(self)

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
        """Whether the model has spinning rotor bodies (``rotor_inertia > 0``)."""
        return self.rotor_inertia > 0

    @property
    def tilt_limited(self) -> bool:
        """Whether the rig's stop on the tilt is modelled (``tilt_limit_deg`` finite)."""
        return math.isfinite(self.tilt_limit_deg)

@dataclass(frozen=True)
class ActuatorParams:
    """The motors' amplifier, config table ``[actuator]``.

    Attributes:
        bias_voltage: V_b of eq. (6), V, >= 0.
        max_voltage: V_max, V, above ``bias_voltage`` (inf: no limit).

    Raises:
        ParameterError: on construction, naming the key.
    """

    bias_voltage: float = 2.0  # V_b, V
    max_voltage: float = 24.0  # V_max, V; inf = no limit

    def __post_init__(self):
        finite_nonneg("actuator.bias_voltage", self.bias_voltage)
        v = self.max_voltage
        if not isinstance(v, (int, float)) or isinstance(v, bool) or math.isnan(v):
            raise ParameterError("actuator.max_voltage", f"expected a number or inf, got {v!r}")
        if v <= self.bias_voltage:
            raise ParameterError("actuator.max_voltage", f"must exceed bias_voltage {self.bias_voltage}, got {v!r}")


@dataclass(frozen=True)
class SensorParams:
    """The encoders and the measurement noise, config table ``[sensor]``.

    Attributes:
        counts_per_rev: encoder counts per revolution (0: no quantisation).
        noise: relative quaternion noise sigma (0.10: the paper's "10 percent").
        seed: the noise's seed, >= 0.

    Raises:
        ParameterError: on construction, naming the key.
    """

    counts_per_rev: int = 8192  # encoder counts per revolution; 0 = no quantisation
    noise: float = 0.10  # relative quaternion noise sigma (0.10 = the paper's "10 percent")
    seed: int = 0

    def __post_init__(self):
        c = self.counts_per_rev
        if not isinstance(c, int) or isinstance(c, bool) or c < 0:
            raise ParameterError("sensor.counts_per_rev", f"expected a whole number >= 0, got {c!r}")
        finite_nonneg("sensor.noise", self.noise)
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ParameterError("sensor.seed", f"expected a whole number >= 0, got {self.seed!r}")


@dataclass(frozen=True)
class RateParams:
    """Physics and control rate, config table ``[rates]``, and the one place that computes with its
    two rates: the periods of a duration, one second of periods, physics steps per period, the
    lengths of a period and of a physics step are the properties and methods below
    (tests/test_rates.py scans every other module for arithmetic on control_hz or physics_hz, or an
    inverted period).

    Attributes:
        physics_hz: MuJoCo's step rate, Hz.
        control_hz: the controller's rate, Hz; ``physics_hz / control_hz`` a whole number >= 1.

    Raises:
        ParameterError: on construction, naming the key.
    """

    physics_hz: float = 1000.0
    control_hz: float = 500.0

    def __post_init__(self):
        finite_positive("rates.physics_hz", self.physics_hz)
        finite_positive("rates.control_hz", self.control_hz)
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
        """``duration_s`` in control periods, not rounded.

        Args:
            duration_s: A duration, s.

        Returns:
            ``duration_s * control_hz``.
        """
        return duration_s * self.control_hz

    def periods(self, duration_s: float) -> int:
        """The whole number of control periods nearest to a duration.

        Args:
            duration_s: A duration, s.

        Returns:
            ``round(duration_s * control_hz)``.
        """
        return int(round(self.period_count(duration_s)))

    def duration_s(self, periods):
        """How long a number of control periods lasts. A run's clock is ``k * control_dt`` instead,
        which can differ from this in the last bit.

        Args:
            periods: A number of control periods (a number or an array).

        Returns:
            ``periods / control_hz``, s, of the same shape.
        """
        return periods / self.control_hz

    @property
    def periods_per_second(self) -> int:
        """One second of control periods (at least one): the chunk in which the drivers draw a run's
        inputs and hand over its rows."""
        return max(1, self.periods(1.0))

    def first_period_at(self, time_s: float) -> int:
        """The first control period that starts at or after a time (within 1e-9 of a period).

        Args:
            time_s: A time from the run's start, s.

        Returns:
            The period's index.
        """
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
    """Reference trajectory and initial attitude, config table ``[scenario]``. Presets fill track_axis and steps.

    Attributes:
        name: one of :data:`SCENARIOS` (``"custom"`` for another ``track_axis`` or ``step_deg``).
        initial_euler_deg: roll, pitch, yaw at t = 0, deg (pitch inside (-89, 89)).
        duration: simulated time, s, a whole number of control periods.
        amplitude_deg: A of the sine of eq. (46), deg.
        frequency: w of the sine of eq. (46), rad/s.
        track_axis: the axis the sine drives: roll, pitch, yaw or none.
        step_deg: constant offsets on roll, pitch, yaw from t = 0, deg.
        square_amplitude_deg: ``name = "square"``: A per axis, deg (+A for the first half of each period
            after the phase delay, -A for the second half and before the delay).
        square_period_s: the square waves' periods per axis, s.
        square_phase_s: the square waves' phase delays per axis, s.
        reference: ``name = "file"``: a QUARC folder or a CSV of the reference.

    Raises:
        ParameterError: on construction, naming the key.
    """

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
            self, "initial_euler_deg", vector3("scenario.initial_euler_deg", self.initial_euler_deg, positive=False)
        )
        object.__setattr__(self, "step_deg", vector3("scenario.step_deg", self.step_deg, positive=False))
        finite_positive("scenario.duration", self.duration)
        if self.duration > MAX_DURATION_S:
            raise ParameterError("scenario.duration", f"{self.duration:g} s is longer than the longest run, {MAX_DURATION_S:g} s")
        finite_nonneg("scenario.amplitude_deg", self.amplitude_deg)
        finite_nonneg("scenario.frequency", self.frequency)
        if self.track_axis not in AXES + ("none",):
            raise ParameterError("scenario.track_axis", f"expected roll, pitch, yaw or none, got {self.track_axis!r}")
        object.__setattr__(self, "square_amplitude_deg", vector3("scenario.square_amplitude_deg", self.square_amplitude_deg, positive=False))
        object.__setattr__(self, "square_period_s", vector3("scenario.square_period_s", self.square_period_s, positive=True))
        object.__setattr__(self, "square_phase_s", vector3("scenario.square_phase_s", self.square_phase_s, positive=False))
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
class DisturbanceParams:
    """External torques on the frame in body axes (they turn with the frame), applied every physics step,
    config table ``[disturbance]``.

    Attributes:
        torque_body: a constant torque, N m, for ``torque_start <= t < torque_end``.
        torque_start: when the constant torque starts, s.
        torque_end: when it ends, s.
        sinusoid_amplitude: a of a sin(w t + phase) per axis, N m.
        sinusoid_frequency: w of the sinusoid per axis, rad/s.
        sinusoid_phase: its phase per axis, rad.
        gust_std: an Ornstein-Uhlenbeck torque's stationary std per axis, N m.
        gust_time_constant: its correlation time, s.

    Raises:
        ParameterError: on construction, naming the key.
    """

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
            object.__setattr__(self, key, vector3(f"disturbance.{key}", getattr(self, key), positive=False))
        object.__setattr__(self, "gust_std", vector("disturbance.gust_std", self.gust_std, 3, positive=False))
        if min(self.gust_std) < 0:
            raise ParameterError("disturbance.gust_std", f"expected standard deviations >= 0, got {self.gust_std!r}")
        finite_nonneg("disturbance.torque_start", self.torque_start)
        end = self.torque_end
        if not isinstance(end, (int, float)) or isinstance(end, bool) or math.isnan(end) or end < self.torque_start:
            raise ParameterError("disturbance.torque_end", f"expected a number >= torque_start ({self.torque_start:g}) or inf, got {end!r}")
        finite_nonneg("disturbance.sinusoid_frequency", self.sinusoid_frequency)
        if not isinstance(self.sinusoid_phase, (int, float)) or isinstance(self.sinusoid_phase, bool) or not math.isfinite(self.sinusoid_phase):
            raise ParameterError("disturbance.sinusoid_phase", f"expected a finite number, got {self.sinusoid_phase!r}")
        finite_positive("disturbance.gust_time_constant", self.gust_time_constant)

    @property
    def active(self) -> bool:
        """Whether any torque is on (a constant, a sinusoid or gusts)."""
        return any(self.torque_body) or any(self.sinusoid_amplitude) or self.has_gust

    @property
    def has_gust(self) -> bool:
        """Whether the gusts are on (any ``gust_std`` above 0)."""
        return any(self.gust_std)


@dataclass(frozen=True)
class FaultParams:
    """Injected faults: a weak motor, measurement latency, encoder dropouts, config table ``[faults]``.

    Attributes:
        motor: 1..4, the weak motor (0: none).
        motor_efficiency: 0..1, the weak motor's thrust and drag torque scale.
        motor_fault_time: when the motor weakens, s.
        sensor_delay_periods: the controller gets the measurement of that many control periods ago.
        encoder_dropout_probability: per sample after the first, in [0, 1): the reading repeats the previous one.

    Raises:
        ParameterError: on construction, naming the key.
    """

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
        finite_nonneg("faults.motor_fault_time", self.motor_fault_time)
        d = self.sensor_delay_periods
        if not isinstance(d, int) or isinstance(d, bool) or not 0 <= d <= MAX_SENSOR_DELAY_PERIODS:
            raise ParameterError("faults.sensor_delay_periods", f"expected a whole number in [0, {MAX_SENSOR_DELAY_PERIODS}], got {d!r}")
        p = self.encoder_dropout_probability
        if not isinstance(p, (int, float)) or isinstance(p, bool) or not 0.0 <= p < 1.0:
            raise ParameterError("faults.encoder_dropout_probability", f"expected a probability in [0, 1), got {p!r}")

    @property
    def active(self) -> bool:
        """Whether any fault is on (a weak motor, a delay or dropouts)."""
        return (self.motor and self.motor_efficiency != 1.0) or self.sensor_delay_periods > 0 or self.encoder_dropout_probability > 0


MAX_SENSOR_DELAY_PERIODS = 10_000

@dataclass(frozen=True)
class ControllerParams:
    """Which controller runs, config table ``[controller]`` (its parameters are in its own tables).

    Attributes:
        name: a name of :data:`hover_twin.controllers.REGISTRY`.

    Raises:
        ParameterError: on construction, ``controller.name``, for a name not registered.
    """

    name: str = controllers.DEFAULT

    def __post_init__(self):
        if self.name not in controllers.NAMES:
            raise ParameterError("controller.name", f"expected one of {', '.join(controllers.NAMES)}, got {self.name!r}")


# the tables every run reads, whichever controller runs, in the order a config's TOML text writes them
SHARED_TABLES: dict[str, type] = {
    "plant": PlantParams,
    "actuator": ActuatorParams,
    "sensor": SensorParams,
    "rates": RateParams,
    "scenario": ScenarioParams,
    "controller": ControllerParams,
    "disturbance": DisturbanceParams,
    "faults": FaultParams,
}
# ... and with every registered controller's own tables (hover_twin.controllers): the fields of a RunConfig
TABLE_TYPES: dict[str, type] = controllers.config_tables(SHARED_TABLES)


def _with_tables(cls: type) -> type:
    """``cls`` as a frozen dataclass with a field per table of :data:`TABLE_TYPES`, each at its default."""
    cls.__annotations__ = dict(TABLE_TYPES)
    for name, table in TABLE_TYPES.items():
        setattr(cls, name, field(default_factory=table))
    return dataclass(frozen=True)(cls)


@_with_tables
class RunConfig:
    """Everything one closed-loop run needs: one frozen dataclass per table of the config file.

    Its fields are :data:`TABLE_TYPES`, each defaulting to its dataclass's defaults: the shared
    tables (:data:`SHARED_TABLES`) and each registered controller's own (``hover_twin.controllers``;
    the paper's ``estimates`` and ``gains``, the LQR's ``lqr``, the policy's ``policy``).

    Attributes:
        plant: :class:`PlantParams`, the simulated rig's true parameters.
        actuator: :class:`ActuatorParams`, bias and saturation voltage.
        sensor: :class:`SensorParams`, encoders and measurement noise.
        rates: :class:`RateParams`, physics and control rate.
        scenario: :class:`ScenarioParams`, the reference and the initial attitude.
        controller: :class:`ControllerParams`, which controller runs.
        disturbance: :class:`DisturbanceParams`, external torques.
        faults: :class:`FaultParams`, injected faults.
        estimates: ``hover_twin.controllers.paper_params.EstimateParams``, the paper's B_hat.
        gains: ``hover_twin.controllers.paper_params.Gains``, the paper's alpha and k.
        lqr: ``hover_twin.controllers.lqr_params.LqrParams``, Quanser's LQR.
        policy: ``hover_twin.controllers.policy_params.PolicyParams``, a learned policy's file.

    Raises:
        ParameterError: on construction, if the tables do not fit together (a start beyond the tilt
            limit, a duration that is not a whole number of control periods, ...), naming the key.
    """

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
    def n_periods(self) -> int:
        """Control periods of the run: ``scenario.duration`` at ``rates.control_hz``."""
        return self.rates.periods(self.scenario.duration)

    def ideal(self) -> "RunConfig":
        """The paper's idealised plant: no quantisation, no noise, V_max = inf, J_r = 0, no lag, no tilt limit.

        Returns:
            This config with those tables' fields replaced (``IDEAL_OVERRIDES``).
        """
        return dataclasses.replace(
            self, **{table: dataclasses.replace(getattr(self, table), **fields) for table, fields in IDEAL_OVERRIDES.items()}
        )


# what --ideal changes, by config table; applied before validation by the command line
IDEAL_OVERRIDES: dict[str, dict] = {
    "plant": {"rotor_inertia": 0.0, "motor_time_constant": 0.0, "tilt_limit_deg": math.inf, "rotor_reaction": False},
    "actuator": {"max_voltage": math.inf},
    "sensor": {"counts_per_rev": 0, "noise": 0.0},
}

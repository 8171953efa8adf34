"""The plant keys a log can be fitted for, their scaling, and the combinations it cannot separate.

From attitude and voltages alone the dynamics see the input gain only through J^-1 B, i.e.
b l Kv^2 / J_x, b l Kv^2 / J_y and d Kv^2 / J_z (eqs. 1-4): scaling J and B together leaves every
trajectory unchanged. So thrust_coef and inertia cannot both be fitted, nor drag_coef and
inertia, and voltage_const and arm_length never enter except through b l Kv^2 and d Kv^2 (with the
base config's J they would just be thrust_coef and drag_coef by another name); these are refused
with one line naming the identifiable combination.

Each fitted number is a component of the optimiser's vector in units of a reference scale (the
base value, or a typical value where the base is 0), so that every component is of order 1.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import HoverTwinError
from ..params import ParameterError, PlantParams

DEFAULT_KEYS = ("thrust_coef", "drag_coef")
# a real rig's log (a QUARC folder), fitted in closed loop: the input gain, the motors' lag and the stiction band
# per axis (on Quanser's sample log these predicted the held-out half best; more keys fitted closer and predicted worse)
RIG_KEYS = ("thrust_coef", "motor_time_constant", "joint_friction")
FITTABLE = (
    "thrust_coef", "drag_coef", "inertia", "rotor_inertia", "motor_time_constant",
    "joint_friction", "joint_damping", "com_offset", "thrust_linear_V", "thrust_deadzone_V",
    "joint_breakaway", "stribeck_speed", "thrust_gain", "motor_slew_V_s",
)  # fmt: skip
# one component per body axis x, y, z (thrust_gain: per rotor 1..4)
VECTOR_KEYS = {"inertia": 3, "joint_friction": 3, "joint_damping": 3, "com_offset": 3, "joint_breakaway": 3, "thrust_gain": 4}
# keys whose scale is their base value per component (not one typical value)
PER_COMPONENT = ("inertia", "thrust_gain")
# reference scales where the base value may be 0; these keys' intervals are judged against the scale, not the estimate
TYPICAL = {
    "rotor_inertia": 3.0e-5,
    "motor_time_constant": 0.02,
    "joint_friction": 0.01,
    "joint_damping": 0.02,
    "com_offset": 0.001,
    "thrust_linear_V": 5.0,
    "thrust_deadzone_V": 0.5,
    "joint_breakaway": 0.01,
    "motor_slew_V_s": 50.0,
}
ADDITIVE = ("joint_friction", "joint_damping", "com_offset", "thrust_linear_V", "thrust_deadzone_V", "joint_breakaway")  # 0: the ideal rig
START = {"com_offset": 0.0}  # the first guess (as a factor) of a key whose base is 0; 1 (its scale) otherwise
# bounds of the factor x = value / scale
BOUNDS = {
    "thrust_coef": (0.05, 20.0),
    "drag_coef": (0.05, 20.0),
    "inertia": (0.2, 5.0),
    "rotor_inertia": (1e-6, 100.0),  # > 0: J_r = 0 is another model (no rotor bodies)
    "motor_time_constant": (0.0, 25.0),  # times 20 ms: up to 0.5 s
    "joint_friction": (0.0, 20.0),  # up to 0.2 N m
    "joint_damping": (0.0, 20.0),  # up to 0.4 N m s/rad
    "com_offset": (-20.0, 20.0),  # +/- 2 cm
    "thrust_linear_V": (0.0, 40.0),  # up to 200 V: a nearly linear curve
    "thrust_deadzone_V": (0.0, 8.0),  # up to 4 V
    "joint_breakaway": (0.0, 20.0),  # up to 0.2 N m above the Coulomb level
    "stribeck_speed": (0.05, 20.0),  # times the base (0.05 rad/s by default): 2.5 mrad/s to 1 rad/s
    "thrust_gain": (0.5, 1.5),
    "motor_slew_V_s": (0.05, 100.0),  # > 0 (0 = no limit is the other end); times 50 V/s: 2.5 V/s to 5000 V/s (10 V a period at 500 Hz)
}
UNITS = {
    "thrust_coef": "N/(rad/s)^2",
    "drag_coef": "N m/(rad/s)^2",
    "inertia": "kg m^2",
    "rotor_inertia": "kg m^2",
    "motor_time_constant": "s",
    "joint_friction": "N m",
    "joint_damping": "N m s/rad",
    "com_offset": "m",
    "thrust_linear_V": "V",
    "thrust_deadzone_V": "V",
    "joint_breakaway": "N m",
    "stribeck_speed": "rad/s",
    "thrust_gain": "1",
    "motor_slew_V_s": "V/s",
}
ROLL_PITCH_KEYS = (
    "thrust_coef", "inertia", "rotor_inertia", "motor_time_constant", "thrust_linear_V", "thrust_deadzone_V",
    "thrust_gain", "motor_slew_V_s",
)  # fmt: skip
YAW_KEYS = ("drag_coef", "inertia", "thrust_gain")

J_INV_B = "J^-1 B = diag(b l Kv^2 / J_x, b l Kv^2 / J_y, d Kv^2 / J_z)"


class FitKeyError(HoverTwinError, ValueError):
    """A list of fit keys the identification cannot do, as one line (``fit keys: ...``)."""

    argument = "fit keys"


def parse_keys(text: str | None, default: tuple[str, ...] = DEFAULT_KEYS) -> tuple[str, ...]:
    """The keys of a ``--fit`` list (``default`` without one), in FITTABLE order."""
    if text is None:
        return default
    keys = [k.strip().removeprefix("plant.") for k in text.split(",") if k.strip()]
    if not keys:
        raise FitKeyError("fit keys: expected a comma-separated list of plant keys, got nothing")
    for key in keys:
        if key in ("voltage_const", "arm_length"):
            raise FitKeyError(
                f"fit keys: {key} enters the dynamics only through b l Kv^2 and d Kv^2 "
                f"(identifiable: {J_INV_B}); fit thrust_coef and drag_coef instead"
            )
        if key not in FITTABLE:
            raise FitKeyError(f"fit keys: unknown or unfittable key {key!r}; expected some of {', '.join(FITTABLE)}")
    if len(set(keys)) != len(keys):
        raise FitKeyError(f"fit keys: a key is listed twice: {text}")
    if "thrust_gain" in keys and "thrust_coef" in keys and "drag_coef" in keys:
        raise FitKeyError(
            "fit keys: thrust_gain with both thrust_coef and drag_coef: a common factor on the four gains is b and d "
            "together; fit thrust_gain with one of them"
        )
    if "inertia" in keys:
        for gain in ("thrust_coef", "drag_coef"):
            if gain in keys:
                raise FitKeyError(
                    f"fit keys: inertia and {gain} cannot both be fitted: from attitude and voltages only {J_INV_B} is identifiable"
                )
    return tuple(k for k in FITTABLE if k in keys)


@dataclass(frozen=True)
class Parameterization:
    """Fitted keys <-> the optimiser's global vector: one component per scalar (inertia has three).

    ``fixed``: components of the keys that stay at the base plant's value (e.g. ``joint_damping[2]``,
    which a log could not determine while the other two axes' it could)."""

    base: PlantParams
    keys: tuple[str, ...]
    fixed: frozenset[str] = frozenset()

    @property
    def all_names(self) -> tuple[str, ...]:
        """Every component of the keys: ``thrust_coef``, ``inertia[0]``, ... (the fixed ones too)."""
        out = []
        for key in self.keys:
            if key in VECTOR_KEYS:
                out.extend(f"{key}[{i}]" for i in range(VECTOR_KEYS[key]))
            else:
                out.append(key)
        return tuple(out)

    @property
    def free(self) -> np.ndarray:
        return np.array([n not in self.fixed for n in self.all_names], dtype=bool)

    @property
    def names(self) -> tuple[str, ...]:
        """Display name of each fitted component."""
        return tuple(n for n in self.all_names if n not in self.fixed)

    @property
    def units(self) -> tuple[str, ...]:
        return tuple(UNITS[n.split("[")[0]] for n in self.names)

    @property
    def size(self) -> int:
        return len(self.names)

    def _all_scales(self) -> np.ndarray:
        out = []
        for key in self.keys:
            if key in PER_COMPONENT:
                out.extend(getattr(self.base, key))
            elif key in ADDITIVE:
                out.extend([TYPICAL[key]] * VECTOR_KEYS.get(key, 1))
            else:
                value = getattr(self.base, key)
                out.append(value if value > 0 else TYPICAL[key])
        return np.array(out)

    def scales(self) -> np.ndarray:
        return self._all_scales()[self.free]

    def magnitudes(self, estimate: np.ndarray) -> np.ndarray:
        """What an interval is judged against: the estimate, or for a key whose ideal value is 0 its typical scale."""
        additive = np.array([n.split("[")[0] in ADDITIVE for n in self.names], dtype=bool)
        return np.where(additive, np.maximum(np.abs(estimate), self.scales()), np.abs(estimate))

    def initial(self) -> np.ndarray:
        """The base config's values as factors (START, or a typical value's 1, where the base is 0)."""
        values = self.values(self.base)
        scales = self.scales()
        x = values / scales
        for i, name in enumerate(self.names):
            if values[i] == 0.0:
                x[i] = START.get(name.split("[")[0], 1.0)
        return x

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = [], []
        for name in self.names:
            a, b = BOUNDS[name.split("[")[0]]
            lo.append(a)
            hi.append(b)
        return np.array(lo), np.array(hi)

    def _all_values(self, plant: PlantParams) -> np.ndarray:
        out = []
        for key in self.keys:
            if key in VECTOR_KEYS:
                out.extend(getattr(plant, key))
            else:
                out.append(getattr(plant, key))
        return np.array(out, dtype=float)

    def values(self, plant: PlantParams) -> np.ndarray:
        """The fitted components' values of a plant, in physical units."""
        return self._all_values(plant)[self.free]

    def plant(self, x: np.ndarray) -> PlantParams:
        """The base plant with the fitted components set from factors ``x`` (the fixed ones at the base's
        values); ParameterError if not physical."""
        v = self._all_values(self.base)
        v[self.free] = np.asarray(x, dtype=float) * self.scales()
        changes, i = {}, 0
        for key in self.keys:
            if key in VECTOR_KEYS:
                n = VECTOR_KEYS[key]
                changes[key] = tuple(float(a) for a in v[i : i + n])
                i += n
            else:
                changes[key] = float(v[i])
                i += 1
        return dataclasses.replace(self.base, **changes)

    def check(self, x: np.ndarray) -> str | None:
        try:
            self.plant(x)
        except ParameterError as exc:
            return str(exc)
        return None


# Prior ranges of a 3 DOF Hover, per component in physical units, with where each comes from. A band
# (hover_twin.band) draws a key the log did not determine uniformly from its range; no fit uses them.
PRIORS: dict[str, tuple[tuple[tuple[float, float], ...], str]] = {
    "thrust_coef": (((1.5e-6, 6.0e-6),), "paper Table 1: b = 3.935e-6 (Quanser's Kf = 0.1188 N/V at 10 V agrees); "
                    "from 0.4 to 1.5 times it (the closed-loop fit of Quanser's sample log finds 2.0e-6 to 3.0e-6)"),
    "drag_coef": (((0.5e-7, 2.5e-7),), "paper Table 1: d = 1.193e-7 (Quanser's Kt = 0.0036 N m/V at 10 V agrees); 0.4 to 2 times it"),
    "inertia": (((0.044, 0.066), (0.044, 0.066), (0.088, 0.132)),
                "Quanser's user manual: 0.0552, 0.0552, 0.110 kg m^2 about the pivot (the LQR's 2 Jeq, 4 Jeq); +/-20 %"),
    "rotor_inertia": (((5.0e-6, 6.0e-5),), "the motor's data sheet: 4.2e-6 kg m^2 (Pittman 9234S004), plus an 8x6 in "
                      "propeller Quanser does not publish; CONVENTIONS.md estimates 3e-5 for both"),
    "motor_time_constant": (((0.005, 0.1),), "physics: J R / (Kt Ke) of the motor and propeller gives about 0.09 s, "
                            "aerodynamic load makes it shorter; Quanser publishes none"),
    "joint_friction": (((0.0, 0.08),) * 3, "Quanser publishes none; the closed-loop fit of Quanser's sample log finds "
                       "0.012 to 0.045 N m per axis: up to about twice that"),
    "joint_damping": (((0.0, 0.05),) * 3, "Quanser publishes none; physics: 0.05 N m s/rad at the sample log's 20 deg/s "
                      "is 0.017 N m, half the stiction band fitted on it"),
    "com_offset": (((-0.002, 0.002),) * 3, "physics: 2 mm of the 2.85 kg moving mass is 0.056 N m of gravity torque, "
                   "above the stiction band; Quanser's setup balances the frame on the pivot"),
    "thrust_linear_V": (((0.0, 10.0),), "Quanser's documents write F = Kf V (the limit c >> V); the paper's "
                        "b (Kv V)^2 is c = 0; 10 V gives a curve half-way between over the 2-8 V the rig runs at"),
    "thrust_deadzone_V": (((0.0, 1.0),), "an estimate: a DC motor of this size starts under no load well below 1 V; "
                          "Quanser's bias of 2 V keeps every motor above it"),
    "joint_breakaway": (((0.0, 0.04),) * 3, "Quanser publishes none; physics: a breakaway excess as large as the "
                        "Coulomb band fitted on Quanser's sample log (0.012 to 0.045 N m) at most"),
    "stribeck_speed": (((0.005, 0.5),), "an estimate: the Stribeck speed of ball bearings and slip rings, 0.3 to 30 deg/s"),
    "thrust_gain": (((0.9, 1.1),) * 4, "an estimate: motors and propellers of one batch differ by a few percent in "
                    "thrust at a voltage; +/-10 %"),
    "motor_slew_V_s": (((50.0, 5000.0),), "physics: Kt I_max / (J_r Kv) with an amplifier limit of 3-5 A gives about "
                       "100-1000 V/s; 5000 V/s is 10 V a period at 500 Hz, no limit"),
}


def prior_range(name: str) -> tuple[float, float] | None:
    """The prior range of one component (``joint_damping[2]``, ``thrust_coef``), or None if the key has none."""
    key, _, index = name.partition("[")
    entry = PRIORS.get(key)
    if entry is None:
        return None
    ranges = entry[0]
    i = int(index.rstrip("]")) if index else 0
    return ranges[i] if i < len(ranges) else None

"""The ``[sweep]`` table, initial angles and the paper's family."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..config import ConfigError, check_table
from ..params import ParameterError
from .vary import inclusive_range

SPREAD_KEYS = ("thrust_coef", "drag_coef", "voltage_const", "arm_length", "inertia", "rotor_inertia", "motor_time_constant")
ICS_MODES = ("diagonal", "grid")


@dataclass(frozen=True)
class SweepSettings:
    """The ``[sweep]`` table: how many plants each initial condition runs, and how they are drawn.

    With ``samples = 1`` every initial condition runs the config's own plant and sensor seed. With
    ``samples = N > 1`` each draws N plants, each factor uniform in [1 - s, 1 + s] for a spread s
    (every spread key drawn, used or not, so a new spread leaves the other draws alone).

    Attributes:
        samples: Plants drawn per initial condition (>= 1).
        seed: Root of the sampling streams (>= 0).
        thrust_coef: Relative spread of b, in [0, 1).
        drag_coef: Relative spread of d, in [0, 1).
        voltage_const: Relative spread of Kv, in [0, 1).
        arm_length: Relative spread of l, in [0, 1).
        inertia: Relative spread of one factor on all three principal inertias, in [0, 1).
        rotor_inertia: Relative spread of J_r, in [0, 1).
        motor_time_constant: Relative spread of ``plant.motor_time_constant``, in [0, 1).
        noise_seeds: Each drawn sample gets its own sensor seed.

    Raises:
        ParameterError: A count that is not a whole number in range, a spread outside [0, 1), or
            ``noise_seeds`` not a boolean.
    """

    samples: int = 1
    seed: int = 0
    thrust_coef: float = 0.0
    drag_coef: float = 0.0
    voltage_const: float = 0.0
    arm_length: float = 0.0
    inertia: float = 0.0
    rotor_inertia: float = 0.0
    motor_time_constant: float = 0.0
    noise_seeds: bool = True

    def __post_init__(self):
        for key in ("samples", "seed"):
            v = getattr(self, key)
            low = 1 if key == "samples" else 0
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ParameterError(f"sweep.{key}", f"expected a whole number >= {low}, got {v!r}")
        for key in SPREAD_KEYS:
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not 0 <= v < 1:
                raise ParameterError(f"sweep.{key}", f"expected a relative spread in [0, 1), got {v!r}")
            object.__setattr__(self, key, float(v))
        if not isinstance(self.noise_seeds, bool):
            raise ParameterError("sweep.noise_seeds", f"expected true or false, got {self.noise_seeds!r}")



def sweep_settings(doc: dict | None, overrides: dict[str, Any] | None = None) -> SweepSettings:
    """The validated ``[sweep]`` table of a parsed TOML document; errors as :class:`ConfigError`."""
    values = {**check_table("sweep", SweepSettings, (doc or {}).get("sweep", {})), **(overrides or {})}
    try:
        return SweepSettings(**values)
    except ParameterError as exc:
        raise ConfigError(str(exc)) from None


def parse_angles(text: str) -> tuple[float, ...]:
    """``START:STOP:STEP`` (inclusive STOP) or ``A,B,C`` in degrees."""
    text = text.strip()
    try:
        if ":" in text:
            values = tuple(inclusive_range(text))
        else:
            values = tuple(float(p) for p in text.split(","))
            if not all(math.isfinite(v) for v in values):
                raise ValueError
    except ValueError:
        raise ConfigError(f"angles: expected START:STOP:STEP (STEP > 0, STOP >= START) or A,B,C in degrees, got {text!r}", argument="angles") from None
    if not values:
        raise ConfigError(f"angles: no angles in {text!r}", argument="angles")
    return values

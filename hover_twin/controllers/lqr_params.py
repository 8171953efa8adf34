"""Quanser's LQR's parameter table, ``[lqr]``.

A light module (standard library only; no numba, no SciPy): reading a config imports it,
:mod:`.lqr` (the design and the compiled law) takes its table from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..param_checks import ParameterError, finite_nonneg, finite_positive, vector


@dataclass(frozen=True)
class LqrParams:
    """Quanser's model constants, weights and rate filter (setup_lab_hover.m defaults), config table ``[lqr]``.

    Attributes:
        kf: thrust per motor voltage, N/V.
        kt: reaction torque per motor voltage, N m/V.
        arm_length: L, pivot to motor, m.
        jm: motor rotor inertia, kg m^2.
        mass: moving mass, kg (four equal shares at the motors).
        q_diag: Q's diagonal, shape (6,): yaw, pitch, roll, then their rates; each >= 0 (Q positive
            semi-definite; the design checks (A, Q^1/2) detectable).
        r_diag: R's diagonal, shape (4,): front, back, left, right motor; each > 0.
        bias_voltage: V_bias, V (Quanser's lab script), added to every motor's command.
        filter_cutoff_hz: the rate filter's cut-off, Hz.
        filter_damping: the rate filter's damping ratio.
        command_rate_limit_deg_s: the reference angles move at most this fast, deg/s (inf: no limit).

    Raises:
        ParameterError: on construction, naming the key (``lqr.<field>``, ``lqr.q_diag[i]``).
    """

    kf: float = 0.1188
    kt: float = 0.0036
    arm_length: float = 7.75 * 0.0254
    jm: float = 1.91e-6
    mass: float = 2.85
    q_diag: tuple[float, ...] = (150.0, 100.0, 100.0, 0.0, 20.0, 20.0)
    r_diag: tuple[float, ...] = (0.01, 0.01, 0.01, 0.01)
    bias_voltage: float = 2.0
    filter_cutoff_hz: float = 20.0
    filter_damping: float = 0.6
    command_rate_limit_deg_s: float = 60.0

    def __post_init__(self):
        for key in ("kf", "kt", "arm_length", "mass", "filter_cutoff_hz", "filter_damping"):
            finite_positive(f"lqr.{key}", getattr(self, key))
        limit = self.command_rate_limit_deg_s
        if isinstance(limit, bool) or not isinstance(limit, (int, float)) or math.isnan(limit) or limit <= 0:
            raise ParameterError("lqr.command_rate_limit_deg_s", f"expected a number > 0 (inf: no limit), got {limit!r}")
        for key in ("jm", "bias_voltage"):
            finite_nonneg(f"lqr.{key}", getattr(self, key))
        # tuples of floats also keep the dataclass hashable for the gain cache
        q_diag = vector("lqr.q_diag", self.q_diag, 6, positive=False)
        for i, v in enumerate(q_diag):
            if v < 0:
                raise ParameterError(f"lqr.q_diag[{i}]", f"expected a finite number >= 0, got {v!r}")
        object.__setattr__(self, "q_diag", tuple(v + 0.0 for v in q_diag))  # -0.0 as 0.0
        object.__setattr__(self, "r_diag", vector("lqr.r_diag", self.r_diag, 4, positive=True))

    @property
    def jeq(self) -> float:
        """Inertia of one motor's share about the pivot, kg m^2."""
        return self.jm + self.mass / 4 * self.arm_length**2

    @property
    def inertia(self) -> tuple[float, float, float]:
        """(J_yaw, J_pitch, J_roll), kg m^2."""
        return (4 * self.jeq, 2 * self.jeq, 2 * self.jeq)


TABLES = {"lqr": LqrParams}

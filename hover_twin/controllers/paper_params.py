"""The paper's law's parameter tables, ``[estimates]`` and ``[gains]``, and what the twin's reports say of them.

A light module (standard library only; no numba): reading a config imports it, :mod:`.paper` (the
compiled law) takes its tables from here. Besides :data:`TABLES` it offers what the registry
collects of a controller's tables (docs/controllers.md): the sweep's Lambda columns and the lines
identify prints of the fitted plant (Lambda and the gain condition (43)).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..param_checks import ParameterError, finite_positive, vector3

if TYPE_CHECKING:
    from ..params import RunConfig

FILTER_INITS = ("zero", "bumpless")


@dataclass(frozen=True)
class EstimateParams:
    """The controller's constant best guesses of b, d, Kv, l (paper Table 1), config table ``[estimates]``.

    Attributes:
        thrust_coef: b_hat, N/(rad/s)^2.
        drag_coef: d_hat, N m/(rad/s)^2.
        voltage_const: Kv_hat, rad/(s V).
        arm_length: l_hat, m.

    Raises:
        ParameterError: on construction, naming the key (``estimates.<field>``), if a value is not a finite number > 0.
    """

    thrust_coef: float = 4.317e-5
    drag_coef: float = 3.054e-6
    voltage_const: float = 34.341
    arm_length: float = 0.276

    def __post_init__(self):
        for key in ("thrust_coef", "drag_coef", "voltage_const", "arm_length"):
            finite_positive(f"estimates.{key}", getattr(self, key))

    @property
    def input_gain(self) -> tuple[float, float, float]:
        """Diagonal of B_hat (eq. 31), N m / V^2."""
        kv2 = self.voltage_const**2
        return (self.thrust_coef * self.arm_length * kv2,) * 2 + (self.drag_coef * kv2,)


@dataclass(frozen=True)
class Gains:
    """The law's gains (eqs. 17-19, 30), config table ``[gains]``.

    Attributes:
        alpha: alpha per axis (roll, pitch, yaw), each > 0: the filters' pole.
        k: k per axis, each > 0: the law's gain.
        filter_init: ``"zero"`` (the paper's p(0) = eta(0) = 0) or ``"bumpless"`` (p(0) = 2 (k + alpha) e_v(0)).

    Raises:
        ParameterError: on construction, naming the key (``gains.<field>``).
    """

    alpha: tuple[float, float, float] = (2.7, 3.0, 3.0)
    k: tuple[float, float, float] = (4.2, 0.7, 0.7)
    filter_init: str = "zero"

    def __post_init__(self):
        object.__setattr__(self, "alpha", vector3("gains.alpha", self.alpha, positive=True))
        object.__setattr__(self, "k", vector3("gains.k", self.k, positive=True))
        if self.filter_init not in FILTER_INITS:
            raise ParameterError("gains.filter_init", f"expected one of {FILTER_INITS}, got {self.filter_init!r}")


# the config tables of the paper's law, in the order a config's TOML text writes them
TABLES = {"estimates": EstimateParams, "gains": Gains}


def input_gain_mismatch(config: RunConfig) -> tuple[float, float, float]:
    """Diagonal of Lambda = B B_hat^-1 (eq. 33): the plant's input gain over the law's estimate of it.

    Args:
        config: a run's config (its ``plant`` and ``estimates``).

    Returns:
        (Lambda_roll, Lambda_pitch, Lambda_yaw), 1.
    """
    return tuple(b / bh for b, bh in zip(config.plant.input_gain, config.estimates.input_gain))  # type: ignore[return-value]


# the sweep's own columns of a run of this law (float64; NaN in another controller's rows)
SWEEP_COLUMNS = (
    ("lambda_1", lambda config: input_gain_mismatch(config)[0]),
    ("lambda_2", lambda config: input_gain_mismatch(config)[1]),
    ("lambda_3", lambda config: input_gain_mismatch(config)[2]),
)


def fit_report(base: RunConfig, fitted: RunConfig, relative_95: dict[str, float]) -> tuple[list[str], dict]:
    """What identify says of this law with the identified plant: Lambda with its 95 % interval, and (43).

    Args:
        base: the config the fit started from.
        fitted: ``base`` with the fitted plant.
        relative_95: each fitted plant key's 95 % half width over its estimate (``thrust_coef``,
            ``drag_coef``, ...). A fitted b carries its relative interval over to Lambda's roll and
            pitch, a fitted d to its yaw; everything else enters as the config has it.

    Returns:
        (the report's lines, the fields of ``identify --json``: ``lambda`` and ``gain_condition_43``).
    """
    import numpy as np

    from ..jsonfile import dataclass_dict
    from .paper_gains import analyse, format_analysis

    lam = np.array(input_gain_mismatch(fitted))
    rel = np.zeros(3)
    if "thrust_coef" in relative_95:
        rel[:2] = relative_95["thrust_coef"]
    if "drag_coef" in relative_95:
        rel[2] = relative_95["drag_coef"]
    lo, hi = lam * (1 - rel), lam * (1 + rel)
    lam_base = input_gain_mismatch(base)
    analysis = analyse(fitted)
    lines = [
        "Lambda = B B_hat^-1  "
        + ", ".join(f"{v:.5g} [{a:.4g}, {b:.4g}]" for v, a, b in zip(lam, lo, hi))
        + f" (base plant: {', '.join(f'{v:.5g}' for v in lam_base)}; B_hat from [estimates])",
        "",
        "the paper's gain condition (43) with the identified plant (as check-gains --no-sweep):",
        format_analysis(analysis),
    ]
    fields = {
        "lambda": {"value": list(input_gain_mismatch(fitted)), "low_95": lo, "high_95": hi, "base": list(lam_base)},
        "gain_condition_43": dataclass_dict(analysis),
    }
    return lines, fields

"""The value checks every parameter table uses, and the error they raise.

A leaf module (standard library only): :mod:`hover_twin.params`, each controller's table module
(``hover_twin.controllers.*_params``) and :mod:`hover_twin.inertia` check their values with these,
so that a bad value is refused on construction, naming its key as the config file has it.
"""

from __future__ import annotations

import math

from .errors import HoverTwinError


class ParameterError(HoverTwinError, ValueError):
    """A parameter has a value the twin cannot use.

    Args:
        key: The parameter as the config file names it (``plant.inertia``); the message starts with it.
        message: What is wrong with its value.

    Attributes:
        key: As given.
    """

    def __init__(self, key: str, message: str):
        super().__init__(f"{key}: {message}")
        self.key = key


def finite_positive(key: str, value: float) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise ParameterError(key, f"expected a number, got {value!r}")
    if not math.isfinite(value) or value <= 0:
        raise ParameterError(key, f"expected a finite number > 0, got {value!r}")


def finite_nonneg(key: str, value: float) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise ParameterError(key, f"expected a number, got {value!r}")
    if not math.isfinite(value) or value < 0:
        raise ParameterError(key, f"expected a finite number >= 0, got {value!r}")


def vector(key: str, value, n: int, *, positive: bool) -> tuple[float, ...]:
    """``value`` as a tuple of ``n`` floats (each > 0 if ``positive``, else finite)."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != n:
        raise ParameterError(key, f"expected a list of {n} numbers, got {value!r}")
    out = []
    for i, v in enumerate(value):
        if positive:
            finite_positive(f"{key}[{i}]", v)
        elif not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise ParameterError(f"{key}[{i}]", f"expected a finite number, got {v!r}")
        out.append(float(v))
    return tuple(out)


def vector3(key: str, value, *, positive: bool) -> tuple[float, float, float]:
    return vector(key, value, 3, positive=positive)  # type: ignore[return-value]

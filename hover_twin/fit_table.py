"""The ``[fit]`` table of an identified config: what a prediction band needs of the fit.

``hover-twin identify --out FITTED.toml`` writes it beside ``[plant]``: the fitted components with
their estimates and covariance (physical units), the degrees of freedom of the intervals' t-quantile,
the fit's residual per axis (the model error the plant keys do not explain), and the components
the log did not determine (``undetermined``: a band draws them from their prior ranges,
:data:`hover_twin.identify.parameters.PRIORS`, or from ``[fit.priors]``). Every command that takes
``--config`` checks the table (:func:`check_fit`, through :func:`hover_twin.config.build_config`);
``run`` ignores it unless ``--band`` asks for a band. Plain Python: the config reader stays light.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

from .config import read_toml
from .errors import HoverTwinError
from .params import PlantParams

FIELDS = ("method", "log", "level", "dof", "names", "estimate", "covariance", "residual_rms_deg", "undetermined", "priors")


class FitTableError(HoverTwinError, ValueError):
    """A [fit] table the band cannot use, as one line."""


@dataclass(frozen=True)
class FitTable:
    names: tuple[str, ...]  # fitted components: thrust_coef, joint_friction[0], ...
    estimate: tuple[float, ...]
    covariance: tuple[tuple[float, ...], ...]  # physical units; the intervals are t(level, dof) times its square roots
    dof: int
    residual_rms_deg: tuple[float, float, float]
    undetermined: tuple[str, ...] = ()
    priors: dict = dataclasses.field(default_factory=dict)  # component name -> (lo, hi), overriding PRIORS
    method: str = "closed-loop"
    log: str = ""
    level: float = 0.95


def _plant_keys() -> dict[str, int]:
    """Plant keys a component may name, with their length (1 for a scalar)."""
    out = {}
    for f in dataclasses.fields(PlantParams):
        value = getattr(PlantParams(), f.name)
        if isinstance(value, tuple):
            out[f.name] = len(value)
        elif isinstance(value, float):
            out[f.name] = 1
    return out


def check_component(where: str, name) -> str:
    """``key`` or ``key[i]`` of a numeric plant key."""
    if not isinstance(name, str):
        raise FitTableError(f"{where}: expected a plant key name, got {name!r}")
    keys = _plant_keys()
    key, bracket, index = name.partition("[")
    if key not in keys:
        raise FitTableError(f"{where}: {name!r} is not a numeric plant key")
    size = keys[key]
    if size > 1 or bracket:
        if not (bracket and index.endswith("]") and index[:-1].isdigit() and int(index[:-1]) < size and size > 1):
            raise FitTableError(f"{where}: {name!r}: expected {key}[0] .. {key}[{size - 1}]" if size > 1 else f"{where}: {key} is a number, not a list")
    return name


def _number(where: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise FitTableError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _list(where: str, value, n: int | None = None) -> list:
    if not isinstance(value, list) or (n is not None and len(value) != n):
        raise FitTableError(f"{where}: expected a list{f' of {n}' if n is not None else ''}, got {value!r}"[:200])
    return value


def check_fit(table) -> FitTable:
    """A parsed ``[fit]`` table checked and typed; FitTableError naming the first problem."""
    if not isinstance(table, dict):
        raise FitTableError("fit: expected a table [fit]")
    for key in table:
        if key not in FIELDS:
            raise FitTableError(f"unknown key fit.{key}; expected one of {', '.join(FIELDS)}")
    for key in ("names", "estimate", "covariance", "dof", "residual_rms_deg"):
        if key not in table:
            raise FitTableError(f"fit.{key}: missing (write the table with hover-twin identify --out)")
    names = tuple(check_component(f"fit.names[{i}]", n) for i, n in enumerate(_list("fit.names", table["names"])))
    if len(set(names)) != len(names):
        raise FitTableError("fit.names: a component is listed twice")
    n = len(names)
    estimate = tuple(_number(f"fit.estimate[{i}]", v) for i, v in enumerate(_list("fit.estimate", table["estimate"], n)))
    rows = _list("fit.covariance", table["covariance"], n)
    cov = tuple(tuple(_number(f"fit.covariance[{i}][{j}]", v) for j, v in enumerate(_list(f"fit.covariance[{i}]", row, n))) for i, row in enumerate(rows))
    for i in range(n):
        if cov[i][i] < 0:
            raise FitTableError(f"fit.covariance[{i}][{i}]: a variance < 0 ({cov[i][i]!r})")
        for j in range(i):
            if abs(cov[i][j] - cov[j][i]) > 1e-9 * math.sqrt(max(cov[i][i] * cov[j][j], 1e-300)):
                raise FitTableError(f"fit.covariance: not symmetric at [{i}][{j}]")
    dof = table["dof"]
    if isinstance(dof, bool) or not isinstance(dof, int) or dof < 1:
        raise FitTableError(f"fit.dof: expected a whole number >= 1, got {dof!r}")
    residual = tuple(_number(f"fit.residual_rms_deg[{i}]", v) for i, v in enumerate(_list("fit.residual_rms_deg", table["residual_rms_deg"], 3)))
    if min(residual) < 0:
        raise FitTableError(f"fit.residual_rms_deg: expected numbers >= 0, got {list(residual)}")
    undetermined = tuple(check_component(f"fit.undetermined[{i}]", u) for i, u in enumerate(_list("fit.undetermined", table.get("undetermined", []))))
    both = set(undetermined) & set(names)
    if both:
        raise FitTableError(f"fit.undetermined: {sorted(both)[0]} is also fitted (in fit.names)")
    priors_in = table.get("priors", {})
    if not isinstance(priors_in, dict):
        raise FitTableError("fit.priors: expected a table of component = [lo, hi]")
    priors = {}
    for name, pair in priors_in.items():
        check_component(f"fit.priors.{name}", name)
        lo, hi = (_number(f"fit.priors.{name}[{i}]", v) for i, v in enumerate(_list(f"fit.priors.{name}", pair, 2)))
        if not lo <= hi:
            raise FitTableError(f"fit.priors.{name}: expected [lo, hi] with lo <= hi, got {pair!r}")
        priors[name] = (lo, hi)
    level = _number("fit.level", table.get("level", 0.95))
    if not 0 < level < 1:
        raise FitTableError(f"fit.level: expected a number in (0, 1), got {level!r}")
    method, log = table.get("method", "closed-loop"), table.get("log", "")
    if not isinstance(method, str) or not isinstance(log, str):
        raise FitTableError("fit.method and fit.log: expected strings")
    return FitTable(names, estimate, cov, dof, residual, undetermined, priors, method, log, level)  # type: ignore[arg-type]


def read_fit(path: Path | None) -> FitTable | None:
    """The [fit] table of a config file (None if it has none)."""
    if path is None:
        return None
    doc = read_toml(path)
    return check_fit(doc["fit"]) if "fit" in doc else None


def _fmt(value: float) -> str:
    return repr(float(value))


def fit_toml(fit: FitTable) -> str:
    """The ``[fit]`` table as TOML text (every float as repr: it reads back to the same numbers)."""

    def strings(items) -> str:
        return "[" + ", ".join('"' + s + '"' for s in items) + "]"

    lines = [
        "[fit]",
        "# the fit a prediction band draws from (hover-twin compare --band, run --band): estimates and covariance",
        "# in physical units, 95 % intervals = t(0.975, dof) sqrt(diagonal); components the log did not determine",
        "# are drawn from their prior ranges (add a component to undetermined, or a range to [fit.priors], to widen the band)",
        f'method = "{fit.method}"',
        f'log = "{fit.log}"',
        f"level = {_fmt(fit.level)}",
        f"dof = {int(fit.dof)}",
        f"names = {strings(fit.names)}",
        "estimate = [" + ", ".join(_fmt(v) for v in fit.estimate) + "]",
        "covariance = [" + ", ".join("[" + ", ".join(_fmt(v) for v in row) + "]" for row in fit.covariance) + "]",
        "residual_rms_deg = [" + ", ".join(_fmt(v) for v in fit.residual_rms_deg) + "]",
        f"undetermined = {strings(fit.undetermined)}",
    ]
    if fit.priors:
        lines += ["", "[fit.priors]"] + [f'"{k}" = [{_fmt(a)}, {_fmt(b)}]' for k, (a, b) in fit.priors.items()]
    return "\n".join(lines) + "\n"

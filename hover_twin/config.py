"""TOML configuration: every key optional, unknown keys are errors, command-line values override.

The schema is the set of fields of the dataclasses of :data:`hover_twin.params.TABLE_TYPES` (the
shared tables and each registered controller's own), with their annotated types; each table maps to
one of them (``[sweep]`` to :class:`hover_twin.sweep.SweepSettings`).
Errors are :class:`ConfigError` with a message that names the key and what was
expected, ready to print as one line.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from functools import lru_cache
from pathlib import Path
from typing import Any, Iterable

from .errors import HoverTwinError
from .params import MAX_DURATION_S, ParameterError, PlantParams, RateParams, RunConfig, ScenarioParams

# every table of a RunConfig, in its field order (which to_toml and so the sweep plan hash keep)
TABLES: dict[str, type] = {f.name: typing.get_type_hints(RunConfig)[f.name] for f in dataclasses.fields(RunConfig)}
EXTRA_TABLES = ("sweep", "env", "fit")  # read by other commands ([env]: hover_twin.env; [fit]: a band); accepted here so one file serves all
CUSTOM_ONLY = ("track_axis", "step_deg")
# keys added after sweep plans were first hashed: a plan hash leaves them out at their default (off), so
# that the hash of a plan that does not use them, and --resume of its output, stay as they were
LATER_KEYS = {"plant": ("joint_breakaway", "stribeck_speed", "thrust_gain", "motor_slew_V_s", "joint", "gimbal_inertia")}


class ConfigError(HoverTwinError, ValueError):
    """A configuration problem, as one line for the user."""


def _type_name(value: Any) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "a list", dict: "a table"}.get(
        type(value), type(value).__name__
    )


@lru_cache(maxsize=None)
def field_types(cls: type) -> dict[str, Any]:
    """The annotated type of every field of a parameter dataclass: the schema of its table."""
    return typing.get_type_hints(cls)


def check_value(where: str, kind: Any, value: Any) -> Any:
    """A TOML value checked against a field type (float, int, bool, str or a tuple of floats), as the dataclass wants it."""
    if typing.get_origin(kind) is tuple:
        args = typing.get_args(kind)
        n = None if args[-1] is Ellipsis else len(args)
        if not isinstance(value, list) or (n is not None and len(value) != n):
            got = f"a list of {len(value)}" if isinstance(value, list) else _type_name(value)
            raise ConfigError(f"{where}: expected a list of {n if n is not None else 'some'} numbers, got {got}")
        for i, v in enumerate(value):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{where}[{i}]: expected a number, got {_type_name(v)}")
        return tuple(float(v) for v in value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {_type_name(value)}")
        return value
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {_type_name(value)}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {_type_name(value)}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: expected a number, got {_type_name(value)}")
    return float(value)


def check_table(name: str, cls: type, table: Any) -> dict[str, Any]:
    """The keys of one table, each checked against its field; unknown keys are errors."""
    if not isinstance(table, dict):
        raise ConfigError(f"{name}: expected a table [{name}], got {_type_name(table)}")
    types_ = field_types(cls)
    checked = {}
    for key, value in table.items():
        if key not in types_:
            raise ConfigError(f"unknown key {name}.{key}; expected one of {', '.join(sorted(types_))}")
        checked[key] = check_value(f"{name}.{key}", types_[key], value)
    return checked


def read_toml(path: Path) -> dict:
    try:
        text = Path(path).read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"config: no such file: {path}", argument="config") from None
    except IsADirectoryError:
        raise ConfigError(f"config: is a directory: {path}", argument="config") from None
    except OSError as exc:
        raise ConfigError(f"config: cannot read {path}: {exc.strerror}", argument="config") from exc
    try:
        return tomllib.loads(text.decode("utf-8"))
    except UnicodeDecodeError:
        raise ConfigError(f"config: {path} is not UTF-8 text", argument="config") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config: {path} is not valid TOML: {exc}", argument="config") from exc


def _table_values(doc: dict) -> dict[str, dict[str, Any]]:
    values: dict[str, dict[str, Any]] = {}
    for key, table in doc.items():
        if key == "fit":  # checked here so that every command refuses a broken one; a band reads it (hover_twin.fit_table)
            from .fit_table import FitTableError, check_fit

            try:
                check_fit(table)
            except FitTableError as exc:
                raise ConfigError(str(exc)) from None
        if key in EXTRA_TABLES:
            continue
        if key not in TABLES:
            raise ConfigError(f"unknown table [{key}]; expected one of {', '.join(list(TABLES) + list(EXTRA_TABLES))}")
        values[key] = check_table(key, TABLES[key], table)
    return values


def build_config(doc: dict | None = None, overrides: dict[str, dict[str, Any]] | None = None) -> RunConfig:
    """A validated RunConfig from a parsed TOML document and per-table overrides (already typed).

    Args:
        doc: A parsed TOML document (``tomllib.loads``): tables named as :class:`RunConfig`'s fields
            (``[plant]``, ``[scenario]``, ...), every key optional, each checked against its
            field's type; the tables of other commands (``[sweep]``, ``[env]``, ``[fit]``) are
            accepted and left alone. None: the defaults.
        overrides: ``{table: {key: value}}`` applied over ``doc`` (values of the field's type).

    Returns:
        The configuration; a ``[scenario] name`` other than ``"custom"`` is that preset with the
        document's keys over it.

    Raises:
        ConfigError: An unknown table or key, a value of the wrong type or out of its range, or a
            reference file (``scenario.name = "file"``) that cannot be used; the message names the key.
    """
    values = _table_values(doc or {})
    for table, fields in (overrides or {}).items():
        values.setdefault(table, {}).update(fields)
    try:
        parts = {name: cls(**values.get(name, {})) for name, cls in TABLES.items() if name != "scenario"}
        scenario_values = dict(values.get("scenario", {}))
        name = scenario_values.pop("name", "pitch")
        if name != "custom":
            for field in CUSTOM_ONLY:
                if field in scenario_values:
                    raise ConfigError(f"scenario.{field}: only for scenario.name = \"custom\", not {name!r}")
        if name == "file":
            _file_duration(scenario_values, parts["rates"])
        scenario = ScenarioParams.preset(name, **scenario_values)
        if name == "file":
            _file_tilt(scenario, parts["plant"], parts["rates"])
        return RunConfig(scenario=scenario, **parts)
    except ParameterError as exc:
        raise ConfigError(str(exc)) from None


def _file_duration(scenario_values: dict[str, Any], rates: RateParams) -> None:
    """A run on a recorded reference lasts as long as the reference, unless a duration says less."""
    from .logs import LogError
    from .reference import reference_duration_s

    path = scenario_values.get("reference")
    if not path:
        return  # ScenarioParams names the missing key
    try:
        length = reference_duration_s(path, rates.control_dt)
    except LogError as exc:
        raise ConfigError(f"scenario.reference: {exc}") from None
    if "duration" not in scenario_values and not length <= MAX_DURATION_S:
        raise ConfigError(
            f"scenario.reference: {Path(path).name} lasts {length:g} s, longer than the longest run ({MAX_DURATION_S:g} s); "
            "a scenario.duration runs its start"
        )
    duration = scenario_values.setdefault("duration", length)
    if duration > length + 1e-9:
        raise ConfigError(f"scenario.duration: {duration:g} s is longer than the reference {path} ({length:g} s)")


def _file_tilt(scenario: ScenarioParams, plant: PlantParams, rates: RateParams) -> None:
    """A recorded reference the tilt stop would pin the frame against is refused, as a start beyond it is."""
    from .reference import reference_tilt_deg

    if not plant.tilt_limited:
        return
    tilt, time_s = reference_tilt_deg(scenario, rates.control_dt)
    if tilt > plant.tilt_limit_deg:
        raise ConfigError(
            f"scenario.reference: {Path(scenario.reference).name} asks for a tilt of {tilt:.2f} deg at {time_s:g} s, "
            f"beyond plant.tilt_limit_deg = {plant.tilt_limit_deg:g}"
        )


def load_config(path: Path | None = None, overrides: dict[str, dict[str, Any]] | None = None) -> RunConfig:
    """The configuration of a TOML file, as :func:`build_config` reads it.

    Args:
        path: The TOML file (None: the defaults).
        overrides: ``{table: {key: value}}`` applied over the file's values.

    Returns:
        The validated configuration.

    Raises:
        ConfigError: The file is missing, unreadable, not UTF-8 or not TOML, or
            :func:`build_config` refuses its contents.
    """
    return build_config(read_toml(path) if path is not None else {}, overrides)


def to_toml(config: RunConfig, tables: Iterable[str] | None = None, *, later_at_default: bool = True) -> str:
    """The effective configuration as TOML text, which :func:`build_config` reads back to the same configuration.

    Args:
        config: The configuration.
        tables: Only these tables (written in the config's order; default: all).
        later_at_default: ``False`` leaves out the keys of :data:`LATER_KEYS` at their default (as a
            sweep's plan hash does, so that adding a key kept old hashes).

    Returns:
        One ``[table]`` per part of ``config`` with every ``key = value`` of it (the custom
        scenario's own keys only for it; floats as ``repr`` gives them, so the text reads back
        bit for bit).
    """

    def fmt(value: Any) -> str:
        if isinstance(value, bool):
            return "true" if value else "false"
        if isinstance(value, str):
            return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(value, (tuple, list)):
            return "[" + ", ".join(fmt(v) for v in value) + "]"
        if isinstance(value, float):
            if math.isinf(value):
                return "inf" if value > 0 else "-inf"
            return repr(value)
        return str(value)

    lines = []
    chosen = TABLES if tables is None else set(tables)
    for name in (t for t in TABLES if t in chosen):
        lines.append(f"[{name}]")
        part = getattr(config, name)
        for f in dataclasses.fields(part):
            if name == "scenario" and config.scenario.name != "custom" and f.name in CUSTOM_ONLY:
                continue
            if not later_at_default and f.name in LATER_KEYS.get(name, ()) and getattr(part, f.name) == f.default:
                continue
            lines.append(f"{f.name} = {fmt(getattr(part, f.name))}")
        lines.append("")
    return "\n".join(lines)

"""TOML configuration: every key optional, unknown keys are errors, command-line values override.

The schema is the set of fields of the dataclasses in :mod:`hover_twin.params`; each table maps to
one of them. Errors are :class:`ConfigError` with a message that names the key and what was
expected, ready to print as one line.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any

from .params import (
    ActuatorParams,
    EstimateParams,
    Gains,
    ParameterError,
    PlantParams,
    RateParams,
    RunConfig,
    ScenarioParams,
    SensorParams,
)

TABLES: dict[str, type] = {
    "plant": PlantParams,
    "estimates": EstimateParams,
    "gains": Gains,
    "actuator": ActuatorParams,
    "sensor": SensorParams,
    "rates": RateParams,
    "scenario": ScenarioParams,
}
EXTRA_TABLES = ("sweep",)  # read by other commands; accepted here so one file serves all
CUSTOM_ONLY = ("track_axis", "step_deg")
VECTOR_KEYS = {"inertia", "alpha", "k", "initial_euler_deg", "step_deg"}
INT_KEYS = {"counts_per_rev", "seed"}
BOOL_KEYS = {"rotor_reaction"}
STR_KEYS = {"filter_init", "name", "track_axis"}


class ConfigError(ValueError):
    """A configuration problem, as one line for the user."""


def _type_name(value: Any) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "a list", dict: "a table"}.get(
        type(value), type(value).__name__
    )


def _check_type(key: str, field: str, value: Any) -> Any:
    where = f"{key}.{field}"
    if field in VECTOR_KEYS:
        if not isinstance(value, list) or len(value) != 3:
            got = f"a list of {len(value)}" if isinstance(value, list) else _type_name(value)
            raise ConfigError(f"{where}: expected a list of 3 numbers, got {got}")
        for i, v in enumerate(value):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{where}[{i}]: expected a number, got {_type_name(v)}")
        return tuple(float(v) for v in value)
    if field in INT_KEYS:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {_type_name(value)}")
        return value
    if field in BOOL_KEYS:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {_type_name(value)}")
        return value
    if field in STR_KEYS:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {_type_name(value)}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: expected a number, got {_type_name(value)}")
    return float(value)


def read_toml(path: Path) -> dict:
    try:
        text = Path(path).read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"--config: no such file: {path}") from None
    except IsADirectoryError:
        raise ConfigError(f"--config: is a directory: {path}") from None
    except OSError as exc:
        raise ConfigError(f"--config: cannot read {path}: {exc.strerror}") from None
    try:
        return tomllib.loads(text.decode("utf-8"))
    except UnicodeDecodeError:
        raise ConfigError(f"--config: {path} is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"--config: {path} is not valid TOML: {exc}") from None


def _table_values(doc: dict) -> dict[str, dict[str, Any]]:
    values: dict[str, dict[str, Any]] = {}
    for key, table in doc.items():
        if key in EXTRA_TABLES:
            continue
        if key not in TABLES:
            raise ConfigError(f"unknown table [{key}]; expected one of {', '.join(list(TABLES) + list(EXTRA_TABLES))}")
        if not isinstance(table, dict):
            raise ConfigError(f"{key}: expected a table [{key}], got {_type_name(table)}")
        fields = {f.name for f in dataclasses.fields(TABLES[key])}
        checked = {}
        for field, value in table.items():
            if field not in fields:
                raise ConfigError(f"unknown key {key}.{field}; expected one of {', '.join(sorted(fields))}")
            checked[field] = _check_type(key, field, value)
        values[key] = checked
    return values


def build_config(doc: dict | None = None, overrides: dict[str, dict[str, Any]] | None = None) -> RunConfig:
    """A validated RunConfig from a parsed TOML document and per-table overrides (already typed)."""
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
        scenario = ScenarioParams.preset(name, **scenario_values)
        return RunConfig(scenario=scenario, **parts)
    except ParameterError as exc:
        raise ConfigError(str(exc)) from None


def load_config(path: Path | None = None, overrides: dict[str, dict[str, Any]] | None = None) -> RunConfig:
    return build_config(read_toml(path) if path is not None else {}, overrides)


def to_toml(config: RunConfig) -> str:
    """The effective configuration as TOML text (round-trips through :func:`build_config`)."""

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
    for name in TABLES:
        lines.append(f"[{name}]")
        part = getattr(config, name)
        for f in dataclasses.fields(part):
            if name == "scenario" and config.scenario.name != "custom" and f.name in CUSTOM_ONLY:
                continue
            lines.append(f"{f.name} = {fmt(getattr(part, f.name))}")
        lines.append("")
    return "\n".join(lines)

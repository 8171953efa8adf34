"""``--vary KEY=VALUES``: any scalar or vector config key as an axis of a sweep.

KEY is ``table.field`` of the config (``faults.sensor_delay_periods``, ``disturbance.torque_body``);
VALUES is ``A,B,C``, ``START:STOP:STEP`` (numbers, STOP included) or a TOML array
(``[[0, 0, 0.1], [0, 0, 0.2]]``, needed for vectors). Each value is checked against the key's type
as a config file's would be, and each run's whole config is validated, so a bad key or value is
one line before anything runs.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from dataclasses import dataclass
from typing import Any, Callable

from ..config import TABLES, ConfigError, check_value, field_types
from ..params import ParameterError, RunConfig


@dataclass(frozen=True)
class Axis:
    key: str  # table.field
    values: tuple

    @property
    def table(self) -> str:
        return self.key.split(".", 1)[0]

    @property
    def field(self) -> str:
        return self.key.split(".", 1)[1]


def _kind(key: str) -> Any:
    table, _, field = key.partition(".")
    if table not in TABLES or not field:
        raise ConfigError(f"vary: expected KEY=VALUES with KEY as table.field of the config ({', '.join(TABLES)}), got {key!r}", argument="vary")
    types_ = field_types(TABLES[table])
    if field not in types_:
        raise ConfigError(f"vary: unknown key {key}; [{table}] has {', '.join(sorted(types_))}", argument="vary")
    return types_[field]


def inclusive_range(text: str) -> list[float]:
    """``START:STOP:STEP``, STOP included (within 1e-9 of a step), each value rounded to 12 digits
    (0.1 steps give 0.3, not 0.30000000000000004); ValueError for anything else. The one parser of
    the form, for --vary and --angles."""
    parts = [float(p) for p in text.split(":")]
    if len(parts) != 3 or not all(math.isfinite(p) for p in parts) or parts[2] <= 0 or parts[1] < parts[0]:
        raise ValueError
    start, stop, step = parts
    return [round(start + i * step, 12) for i in range(int(math.floor((stop - start) / step + 1e-9)) + 1)]


def _toml_value(text: str, kind: Any) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        if kind is str:
            return text  # a bare word for a string key
        raise ValueError from None


def parse_vary(text: str) -> Axis:
    """One ``KEY=VALUES`` argument as an axis of checked values."""
    key, sep, values_text = text.partition("=")
    key, values_text = key.strip(), values_text.strip()
    if not sep or not values_text:
        raise ConfigError(f"vary: expected KEY=VALUES, got {text!r}", argument="vary")
    kind = _kind(key)
    vector = typing.get_origin(kind) is tuple
    try:
        if values_text.startswith("["):
            raw = _toml_value(values_text, kind)
        elif ":" in values_text and not vector and kind in (float, int):
            raw = inclusive_range(values_text)
            raw = [int(v) if kind is int and float(v).is_integer() else v for v in raw]
        elif vector:
            raise ValueError
        else:
            raw = [_toml_value(item.strip(), kind) for item in values_text.split(",")]
    except ValueError:
        form = "a TOML array of lists, e.g. [[0, 0, 0.1], [0, 0, 0.2]]" if vector else "A,B,C, START:STOP:STEP or a TOML array"
        raise ConfigError(f"vary {key}: expected {form}, got {values_text!r}", argument="vary") from None
    if not isinstance(raw, list) or not raw:
        raise ConfigError(f"vary {key}: no values in {values_text!r}", argument="vary")
    try:
        values = tuple(check_value(f"vary {key}", kind, v) for v in raw)
    except ConfigError as exc:  # its text starts with "vary KEY"
        raise ConfigError(str(exc), argument="vary") from None
    return Axis(key, tuple(dict.fromkeys(values)))


def apply(config: RunConfig, assignments: tuple[tuple[str, Any], ...]) -> RunConfig:
    """The config with ``(key, value)`` assignments made; a rejected value is one ConfigError."""
    if not assignments:
        return config
    parts: dict[str, dict[str, Any]] = {}
    for key, value in assignments:
        table, _, field = key.partition(".")
        parts.setdefault(table, {})[field] = value
    try:
        return dataclasses.replace(config, **{t: dataclasses.replace(getattr(config, t), **f) for t, f in parts.items()})
    except ParameterError as exc:
        raise ConfigError(f"vary: {exc}", argument="vary") from None


def columns(axes: tuple[Axis, ...]) -> list[tuple[str, str, Callable]]:
    """Row columns of the varied keys: KEY for a scalar, KEY[i] per component of a vector."""
    out: list[tuple[str, str, Callable]] = []
    for axis in axes:
        kind = _kind(axis.key)
        get = lambda spec, key=axis.key: dict(spec.varied)[key]  # noqa: E731
        if typing.get_origin(kind) is tuple:
            n = len(axis.values[0])
            for i in range(n):
                out.append((f"{axis.key}[{i}]", "float64", lambda s, r, m, g=get, i=i: g(s)[i]))
        else:
            arrow = {float: "float64", int: "int64", bool: "bool_", str: "string"}[kind]
            out.append((axis.key, arrow, lambda s, r, m, g=get: g(s)))
    return out

"""JSON files of reports (``identify --json``, ``compare --json``): every figure a text report prints,
as plain JSON values (non-finite numbers become null, so that any JSON reader takes the file)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from .files import write_text

AXES = ("roll", "pitch", "yaw")


def plain(value):
    """Numbers, arrays, tuples and dicts as JSON values; nan and inf as None."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, Path):
        return str(value)
    return value


def per_axis(values) -> dict:
    return {axis: v for axis, v in zip(AXES, np.asarray(values, dtype=float))}


def write_json(path: str | Path, report: dict, flag: str = "json") -> None:
    write_text(path, json.dumps(plain(report), indent=2, allow_nan=False) + "\n", flag)


def log_summary(log) -> dict:
    return {"name": log.path.name, "source": log.source, "rows": log.n, "duration_s": log.n * log.dt, "sample_rate_hz": 1 / log.dt}


def dataclass_dict(obj) -> dict:
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}

"""The sweep's rows: the one schema, a run's row, and the output files (.parquet, .csv)."""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .. import controllers, quat
from ..metrics import Metrics, compute
from ..files import OutputError, atomic_path
from ..result import ExitStatus, SimResult
from .plan import RunSpec
from .vary import Axis, columns

TAIL_FRACTION = 0.25
CONVERGED_DEG = 5.0


def tail_error_deg(result) -> float:
    """Max error angle over the last quarter of the run (nan if it has no rows)."""
    start = int((1 - TAIL_FRACTION) * result.n)
    tail = quat.angle_deg_array(quat.error_array(result.quat_wxyz[start:], result.quat_des_wxyz[start:]))
    return float(np.max(tail)) if tail.size else float("nan")


def converged(result, tail_deg: float | None = None) -> bool:
    """Completed, and the error angle stayed below CONVERGED_DEG over the last quarter of the run
    (``tail_deg``: its :func:`tail_error_deg`, when known)."""
    if result.status is not ExitStatus.COMPLETED or result.n == 0:
        return False
    return (tail_error_deg(result) if tail_deg is None else tail_deg) < CONVERGED_DEG


@dataclass(frozen=True)
class RowMetrics(Metrics):
    """A run's metrics and the figures of its last quarter, from its full table."""

    tail_max_error_deg: float
    converged: bool

    @classmethod
    def of(cls, result: SimResult) -> "RowMetrics":
        tail = tail_error_deg(result)
        return cls(**compute(result).as_dict(), tail_max_error_deg=tail, converged=converged(result, tail))


def _controller_column(name: str, owner: str, value: Callable) -> tuple[str, str, Callable]:
    """A controller's own column (its SWEEP_COLUMNS): its value in that controller's rows, NaN in the others'."""
    return (name, "float64", lambda s, r, m: value(s.config) if s.config.controller.name == owner else math.nan)


# The one schema: (name, Arrow type, value from the run's spec s, result r and RowMetrics m); after the
# plant's keys, every registered controller's own columns (the paper's lambda_1..3: Lambda = B B_hat^-1)
COLUMNS: tuple[tuple[str, str, Callable], ...] = (
    ("run", "int64", lambda s, r, m: s.index),
    ("scenario", "string", lambda s, r, m: s.scenario),
    ("controller", "string", lambda s, r, m: s.config.controller.name),
    ("roll0_deg", "float64", lambda s, r, m: s.initial_deg[0]),
    ("pitch0_deg", "float64", lambda s, r, m: s.initial_deg[1]),
    ("yaw0_deg", "float64", lambda s, r, m: s.initial_deg[2]),
    ("sample", "int64", lambda s, r, m: s.sample),
    ("seed", "uint64", lambda s, r, m: s.config.sensor.seed),
    ("b", "float64", lambda s, r, m: s.config.plant.thrust_coef),
    ("d", "float64", lambda s, r, m: s.config.plant.drag_coef),
    ("Kv", "float64", lambda s, r, m: s.config.plant.voltage_const),
    ("l", "float64", lambda s, r, m: s.config.plant.arm_length),
    ("J_x", "float64", lambda s, r, m: s.config.plant.inertia[0]),
    ("J_y", "float64", lambda s, r, m: s.config.plant.inertia[1]),
    ("J_z", "float64", lambda s, r, m: s.config.plant.inertia[2]),
    ("J_r", "float64", lambda s, r, m: s.config.plant.rotor_inertia),
    ("motor_tau_s", "float64", lambda s, r, m: s.config.plant.motor_time_constant),
    *(_controller_column(name, owner, value) for name, owner, value in controllers.sweep_columns()),
    ("status", "string", lambda s, r, m: r.status.value),
    ("message", "string", lambda s, r, m: r.message),
    ("diverged", "bool_", lambda s, r, m: r.status is not ExitStatus.COMPLETED),
    ("saturated", "bool_", lambda s, r, m: m.saturated_fraction > 0),
    ("max_error_deg", "float64", lambda s, r, m: m.max_error_deg),
    ("rms_error_deg", "float64", lambda s, r, m: m.rms_error_deg),
    ("max_roll_error_deg", "float64", lambda s, r, m: m.max_axis_error_deg[0]),
    ("max_pitch_error_deg", "float64", lambda s, r, m: m.max_axis_error_deg[1]),
    ("max_yaw_error_deg", "float64", lambda s, r, m: m.max_axis_error_deg[2]),
    ("rms_roll_error_deg", "float64", lambda s, r, m: m.rms_axis_error_deg[0]),
    ("rms_pitch_error_deg", "float64", lambda s, r, m: m.rms_axis_error_deg[1]),
    ("rms_yaw_error_deg", "float64", lambda s, r, m: m.rms_axis_error_deg[2]),
    ("settling_time_s", "float64", lambda s, r, m: m.settling_time_s),
    ("converged", "bool_", lambda s, r, m: m.converged),
    ("tail_max_error_deg", "float64", lambda s, r, m: m.tail_max_error_deg),
    ("min_voltage_V", "float64", lambda s, r, m: m.min_voltage_V),
    ("max_voltage_V", "float64", lambda s, r, m: m.max_voltage_V),
    ("saturated_fraction", "float64", lambda s, r, m: m.saturated_fraction),
    ("sat_fraction_1", "float64", lambda s, r, m: m.saturated_fraction_per_motor[0]),
    ("sat_fraction_2", "float64", lambda s, r, m: m.saturated_fraction_per_motor[1]),
    ("sat_fraction_3", "float64", lambda s, r, m: m.saturated_fraction_per_motor[2]),
    ("sat_fraction_4", "float64", lambda s, r, m: m.saturated_fraction_per_motor[3]),
    ("duration_s", "float64", lambda s, r, m: m.duration_s),
    ("plan_hash", "string", lambda s, r, m: s.plan_hash),
)
COLUMN_NAMES = tuple(name for name, _, _ in COLUMNS)


def all_columns(vary: tuple[Axis, ...] = ()) -> list[tuple[str, str, Callable]]:
    """COLUMNS, then a column per varied key (component)."""
    return list(COLUMNS) + columns(vary)


def arrow_schema(vary: tuple[Axis, ...] = ()):
    import pyarrow as pa

    return pa.schema([(name, getattr(pa, kind)()) for name, kind, _ in all_columns(vary)])


def result_row(spec: RunSpec, result: SimResult, vary: tuple[Axis, ...] = ()) -> dict:
    """The row of one finished run, in column order."""
    m = RowMetrics.of(result)
    return {name: value(spec, result, m) for name, _, value in all_columns(vary)}


def output_format(path: Path | str) -> str:
    """"parquet" or "csv", from the name (a PATH.part has the format of PATH; ``-`` is CSV)."""
    if str(path) == "-":
        return "csv"
    path = Path(path)
    if path.suffix == ".part":
        path = path.with_suffix("")
    suffix = path.suffix.lower()
    if suffix not in (".parquet", ".csv"):
        raise OutputError(f"out: expected a .parquet or .csv path, got {path}", argument="out")
    return suffix[1:]


def part_path(path: Path) -> Path:
    path = Path(path)
    return path.with_name(path.name + ".part")


def csv_bytes(rows: list[dict], vary: tuple[Axis, ...] = (), header: bool = True) -> bytes:
    """Rows sorted by run as CSV text, the way :func:`write_rows` writes them."""
    import pyarrow as pa
    import pyarrow.csv as pcsv

    table = pa.Table.from_pylist(sorted(rows, key=lambda r: r["run"]), schema=arrow_schema(vary))
    buffer = io.BytesIO()
    pcsv.write_csv(table, buffer, write_options=pcsv.WriteOptions(include_header=header))
    return buffer.getvalue()


def write_rows(rows: list[dict], path: Path, fmt: str, vary: tuple[Axis, ...] = (), flag: str = "out") -> None:
    """All rows, sorted by run, to ``path`` atomically (temporary name, then rename); a failed
    write raises :class:`~hover_twin.files.WriteFailed` and leaves what was at the path."""
    import pyarrow as pa

    table = pa.Table.from_pylist(sorted(rows, key=lambda r: r["run"]), schema=arrow_schema(vary))
    with atomic_path(path, flag) as tmp:
        if fmt == "parquet":
            import pyarrow.parquet as pq

            pq.write_table(table, tmp)
        else:
            import pyarrow.csv as pcsv

            pcsv.write_csv(table, tmp)


def read_rows(path: Path, vary: tuple[Axis, ...] = ()) -> list[dict]:
    """Rows of a finished or partial output file (both are complete files: written atomically)."""
    fmt = output_format(path)
    schema = arrow_schema(vary)
    try:
        if fmt == "parquet":
            import pyarrow.parquet as pq

            table = pq.read_table(path)
        else:
            import pyarrow.csv as pcsv

            opts = pcsv.ConvertOptions(column_types={f.name: f.type for f in schema}, strings_can_be_null=False)
            table = pcsv.read_csv(path, convert_options=opts)
    except Exception as exc:  # pyarrow raises ArrowInvalid, OSError, ...
        raise OutputError(f"resume: cannot read {path}: {str(exc).splitlines()[0]}", argument="resume") from exc
    names = schema.names
    missing = [n for n in names if n not in table.column_names]
    if missing:
        raise OutputError(f"resume: {path} is not a sweep output (missing columns {', '.join(missing[:3])})", argument="resume")
    rows = table.select(names).to_pylist()
    for r in rows:  # CSV reads nan as null
        for k, v in r.items():
            if v is None and schema.field(k).type == "double":
                r[k] = float("nan")
            elif v is None and k == "message":
                r[k] = ""
    return rows

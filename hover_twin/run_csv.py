"""The CSV of a run: one row per control period, streamed as the run goes.

Where it goes is :mod:`hover_twin.files`' business (a file through a temporary name, a symlink's
target, a pipe, a device or standard output).
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from .files import Target, WriteFailed, Writer
from .result import SimResult

CSV_COLUMNS = (
    "time_s", "roll_deg", "pitch_deg", "yaw_deg",
    "roll_des_deg", "pitch_des_deg", "yaw_des_deg",
    "roll_meas_deg", "pitch_meas_deg", "yaw_meas_deg",
    "err_deg", "V1", "V2", "V3", "V4", "u1", "u2", "u3", "ev1", "ev2", "ev3",
    "omega_x", "omega_y", "omega_z", "sat1", "sat2", "sat3", "sat4", "fault_active",
)  # fmt: skip


def csv_table(result: SimResult) -> np.ndarray:
    ev = result.e_v
    return np.column_stack(
        [
            result.time_s,
            result.euler_deg,
            result.euler_des_deg,
            result.euler_meas_deg,
            result.error_angle_deg,
            result.voltage_V,
            result.u,
            ev,
            result.omega_B,
            result.saturated.astype(float),
            result.fault_mask,  # 0: none; bits 1 motor, 2 measurement delay, 4 encoder dropout
        ]
    )


class CsvSink:
    """Chunk observer that streams rows to a CSV target (a path, or a :class:`Target`).

    Use as a context manager around ``simulate(..., on_chunk=sink)``: a normal end (completed,
    faulted or interrupted run) or an interrupt publishes what was written (whole rows only);
    any other exception, or a failed write, drops the temporary file and leaves an existing file
    at the path untouched. A failed write raises :class:`~hover_twin.files.WriteFailed`.
    """

    def __init__(self, path: Path | str | Target, flag: str = "csv"):
        self.target = path if isinstance(path, Target) else Target(path, flag)
        self.path = self.target.path
        self._writer: Writer | None = None
        self.rows = 0
        self.failed = False

    def __enter__(self) -> "CsvSink":
        self._writer = Writer(self.target)
        self._write(",".join(CSV_COLUMNS) + "\n")
        return self

    def _write(self, text: str) -> None:
        try:
            self._writer.write(text)
            if self.target.streamed:
                self._writer.flush()  # a reader on a pipe gets the rows as they come
        except WriteFailed:
            self.failed = True
            raise

    def __call__(self, chunk: SimResult, k0: int, k1: int) -> None:
        if self.failed:
            return
        text = io.StringIO()
        np.savetxt(text, csv_table(chunk), delimiter=",", fmt="%.10g")
        self._write(text.getvalue())  # one write: whole rows only
        self.rows += chunk.n

    def __exit__(self, exc_type, exc, tb) -> None:
        assert self._writer is not None
        # whole rows only: kept after an interrupt, and when another output failed to write
        if not self.failed and (exc_type is None or issubclass(exc_type, (KeyboardInterrupt, WriteFailed))):
            self._writer.commit()
        else:
            self._writer.abort()


def write_csv(result: SimResult, path: Path | str) -> None:
    """The rows of a finished result, atomically."""
    with CsvSink(path) as sink:
        sink(result, result.first_period, result.first_period + result.n)

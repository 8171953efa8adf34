"""Result files, written atomically: to a temporary name in the target folder, then renamed."""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
from pathlib import Path
from typing import Iterator

import numpy as np

from .result import SimResult

CSV_COLUMNS = (
    "time_s", "roll_deg", "pitch_deg", "yaw_deg",
    "roll_des_deg", "pitch_des_deg", "yaw_des_deg",
    "roll_meas_deg", "pitch_meas_deg", "yaw_meas_deg",
    "err_deg", "V1", "V2", "V3", "V4", "u1", "u2", "u3", "ev1", "ev2", "ev3",
    "omega_x", "omega_y", "omega_z", "sat1", "sat2", "sat3", "sat4", "fault_active",
)  # fmt: skip


class OutputError(OSError):
    """An output path cannot be written."""


def check_writable(path: Path, flag: str) -> Path:
    """Fail before any simulation if ``path`` cannot be created: folder missing, not a folder, read-only."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise OutputError(f"{flag}: {path} is a directory")
    if not folder.exists():
        raise OutputError(f"{flag}: folder does not exist: {folder}")
    if not folder.is_dir():
        raise OutputError(f"{flag}: not a folder: {folder}")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{flag}: folder is not writable: {folder}")
    return path


def publish(tmp: Path, path: Path) -> None:
    """Rename a finished temporary file onto ``path`` with the permissions a new file would get
    (mkstemp makes it 0600)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    os.replace(tmp, path)


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent if str(path.parent) else ".")
    os.close(fd)
    try:
        yield Path(tmp)
        publish(Path(tmp), path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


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
    """Chunk observer that streams rows into ``path``: a temporary file beside it until closed.

    Use as a context manager around ``simulate(..., on_chunk=sink)``: a normal end (completed,
    faulted or interrupted run) or an interrupt renames the file into place (it holds whole rows
    only); any other exception removes it.
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        self._tmp: Path | None = None
        self._file = None
        self.rows = 0

    def __enter__(self) -> "CsvSink":
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".part", dir=self.path.parent if str(self.path.parent) else ".")
        self._tmp = Path(tmp)
        self._file = os.fdopen(fd, "w", newline="")
        self._file.write(",".join(CSV_COLUMNS) + "\n")
        return self

    def __call__(self, chunk: SimResult, k0: int, k1: int) -> None:
        text = io.StringIO()
        np.savetxt(text, csv_table(chunk), delimiter=",", fmt="%.10g")
        self._file.write(text.getvalue())  # one write: whole rows only
        self.rows += chunk.n

    def __exit__(self, exc_type, exc, tb) -> None:
        assert self._file is not None and self._tmp is not None
        self._file.close()
        if exc_type is None or issubclass(exc_type, KeyboardInterrupt):  # whole rows only: keep them
            publish(self._tmp, self.path)
        else:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self._tmp)


def write_csv(result: SimResult, path: Path) -> None:
    """The rows of a finished result, atomically."""
    with CsvSink(path) as sink:
        sink(result, result.first_period, result.first_period + result.n)

"""Result files, written atomically: to a temporary name in the target folder, then renamed."""

from __future__ import annotations

import contextlib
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
    "omega_x", "omega_y", "omega_z", "sat1", "sat2", "sat3", "sat4",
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


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent if str(path.parent) else ".")
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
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
        ]
    )


def write_csv(result: SimResult, path: Path) -> None:
    with atomic_path(path) as tmp:
        np.savetxt(tmp, csv_table(result), delimiter=",", header=",".join(CSV_COLUMNS), comments="", fmt="%.10g")

"""Recorded logs in: the twin's own CSV and a real rig's QUARC MAT folder, as one :class:`FlightLog`.

One job per module: :mod:`.flight` the log's form and its error, :mod:`.csv_log` the twin's CSV,
:mod:`.quarc` QUARC's To-Workspace MAT files and their mapping onto the twin. :func:`read_log`
takes either (a folder is a QUARC log, a file a CSV); :func:`read_reference` the desired angles
of either, for ``hover-twin run --reference``.
"""

from __future__ import annotations

from pathlib import Path

from .csv_log import ANGLES, DESIRED, LOG_COLUMNS, TIME, VOLTAGES, read_csv_log, read_csv_reference
from .flight import FlightLog, LogError
from .quarc import QUARC_FILES, read_quarc, write_quarc

__all__ = [
    "ANGLES",
    "DESIRED",
    "LOG_COLUMNS",
    "QUARC_FILES",
    "TIME",
    "VOLTAGES",
    "FlightLog",
    "LogError",
    "read_log",
    "read_reference",
    "read_quarc",
    "write_quarc",
]


def read_log(path: Path) -> FlightLog:
    """Read a recorded log: the twin's CSV or a rig's QUARC folder.

    Args:
        path: A folder (a QUARC log, :func:`read_quarc`) or a CSV file (the twin's ``--csv`` columns,
            :data:`LOG_COLUMNS`).

    Returns:
        Time, voltages, measured angles (and the desired ones where the log has them), in the
        twin's conventions.

    Raises:
        LogError: The log cannot be used: missing, unreadable, columns missing, not uniformly
            sampled; the message names the file and the problem.
    """
    path = Path(path)
    return read_quarc(path) if path.is_dir() else read_csv_log(path)


def read_reference(path: Path) -> FlightLog:
    """The desired angles of a log: a QUARC folder or a CSV with time_s, roll/pitch/yaw_des_deg
    (voltages and measured angles only where present)."""
    path = Path(path)
    return read_quarc(path) if path.is_dir() else read_csv_reference(path)

"""A recorded log in the twin's conventions, whatever file it came from."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import HoverTwinError


class LogError(HoverTwinError, ValueError):
    """A log that cannot be used, as one line."""


@dataclass(frozen=True)
class FlightLog:
    """Uniformly sampled rows in the twin's conventions (rotor order, yaw sign, degrees): row k holds
    the measured angles at t_k and the voltages held over [t_k, t_k+1). A reference-only log has
    no voltages or measured angles (NaN).

    Attributes:
        path: The file or folder it was read from.
        time_s: (n,) sample times, s, strictly increasing.
        voltage_V: (n, 4) motor voltages V1..V4 (the twin's rotor order), V.
        angles_deg: (n, 3) measured roll, pitch, yaw, deg (yaw as logged, wrapped).
        desired_deg: (n, 3) desired roll, pitch, yaw, deg, where the log has them; else None.
        source: ``"csv"`` (the twin's own CSV) or ``"quarc"`` (a rig's QUARC folder).
    """

    path: Path
    time_s: np.ndarray  # (n,)
    voltage_V: np.ndarray  # (n, 4) rotors 1..4
    angles_deg: np.ndarray  # (n, 3) measured roll, pitch, yaw (yaw as logged, wrapped)
    desired_deg: np.ndarray | None = None  # (n, 3) desired roll, pitch, yaw, where the log has them
    source: str = "csv"  # "csv" or "quarc"

    @property
    def n(self) -> int:
        """Number of rows."""
        return self.time_s.shape[0]

    @property
    def dt(self) -> float:
        """The sample interval (median)."""
        return float(np.median(np.diff(self.time_s))) if self.n >= 2 else math.nan

    @property
    def duration_s(self) -> float:
        """n times the sample interval, s."""
        return self.n * self.dt

    @property
    def virtual_input(self) -> np.ndarray:
        """u of eq. (5), (n, 3), V^2."""
        s = self.voltage_V**2
        return np.column_stack([s[:, 3] - s[:, 1], s[:, 2] - s[:, 0], s[:, 0] - s[:, 1] + s[:, 2] - s[:, 3]])

    def head(self, seconds: float) -> "FlightLog":
        """The first part of the log (a fit on it, a comparison on the rest).

        Args:
            seconds: How much of it, s from its first sample.

        Returns:
            The rows with t - t_0 < seconds.
        """
        keep = self.time_s - self.time_s[0] < seconds - 1e-9
        return FlightLog(
            self.path, self.time_s[keep], self.voltage_V[keep], self.angles_deg[keep],
            None if self.desired_deg is None else self.desired_deg[keep], self.source,
        )  # fmt: skip


def check_time(name: str, t: np.ndarray, where: str = "data row", label: str = "time") -> None:
    """Strictly increasing sample times, else one line."""
    if t.size >= 2:
        with np.errstate(over="ignore"):  # times of both signs near the float range: an inf step is still > 0
            step = np.diff(t)
        if not (step > 0).all():
            k = int(np.argmax(step <= 0))
            raise LogError(f"{name}: {label} does not increase: {t[k]:.6g} s in {where} {k + 1}, then {t[k + 1]:.6g} s")

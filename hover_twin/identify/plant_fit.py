"""What every fit of plant keys answers, open loop (:class:`~.fitting.FitResult`) or closed loop
(:class:`~.closed_loop.ClosedLoopFit`): the report, the overlay, the ``[fit]`` table and the key
selection read a fit through these names only, whichever method made it."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from ..params import PlantParams
from .parameters import Parameterization


class PlantFit(ABC):
    """A fit's estimates of the fitted components (``names``), their uncertainty, its residual and the replay
    of the log with the fitted plant. The fields below are every fit's (each method adds its own)."""

    parameterization: Parameterization
    plant: PlantParams  # the base plant with the fitted keys at their estimates
    estimate: np.ndarray  # (n,) fitted values, physical units
    std_error: np.ndarray  # (n,) the reported standard errors
    half_width: np.ndarray  # (n,) 95 % half widths: t(0.975, dof) times std_error
    correlation: np.ndarray  # (n, n) of the fitted values
    rms_deg: float  # RMS of the residual at the optimum, all axes, deg
    rms_axis_deg: np.ndarray  # (3,) per axis (roll, pitch, yaw)
    rms_base_deg: float  # RMS of the residual with the base plant
    fit_s: float  # the part of the log fitted, from its start, s
    evaluations: int  # replays of the log (open loop) or closed-loop runs
    wall_time_s: float
    message: str
    method: str  # "open-loop" or "closed-loop"
    dof: int  # of the intervals' t-quantile

    @property
    def names(self) -> tuple[str, ...]:
        return self.parameterization.names

    @property
    def interval(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) of the 95 % intervals."""
        return self.estimate - self.half_width, self.estimate + self.half_width

    def covariance(self) -> np.ndarray:
        """(n, n) the fitted components' covariance in physical units: the reported standard errors with
        the correlation the fit reports (an undetermined component's correlations taken as 0)."""
        std = np.asarray(self.std_error, dtype=float)
        corr = np.nan_to_num(np.asarray(self.correlation, dtype=float), nan=0.0)
        np.fill_diagonal(corr, 1.0)
        cov = corr * np.outer(std, std)
        return (cov + cov.T) / 2

    @property
    @abstractmethod
    def replay_periods(self) -> tuple[int, int]:
        """(first, end): the log's periods :meth:`replayed_deg` covers."""

    @property
    @abstractmethod
    def replay_starts(self) -> np.ndarray:
        """The periods at which a replay starts (from a window's fitted state, or the log's first attitude)."""

    @abstractmethod
    def replayed_deg(self) -> np.ndarray:
        """(end - first, 3) the twin's angles with the fitted plant over :attr:`replay_periods`, deg; a new array."""

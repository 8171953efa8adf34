"""Several logs of one rig fitted together in closed loop (``identify LOG LOG2 ...``).

Each log is its own closed-loop problem (:class:`~hover_twin.identify.closed_loop.ClosedLoopProblem`:
the rig's controller on that log's references, from its first attitude); the joint residual is
theirs one after the other, so that the fit, its Jacobian, the fit's resolution on the rough cost
and the cluster-robust intervals are the ones a single log gets, over every log's periods (a
block of the intervals may straddle two logs; the logs are independent runs, so this only merges
two blocks' scores).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..logs import FlightLog
from ..params import RunConfig
from ..plant import DEFAULT_MODEL
from .closed_loop import ClosedLoopProblem
from .parameters import Parameterization


class JointProblem(ClosedLoopProblem):
    """The residuals of several logs, concatenated; the rest (Jacobian, fun) as for one log."""

    def __init__(
        self, logs: Sequence[FlightLog], config: RunConfig, parameterization: Parameterization, fit_s: float, model_path=DEFAULT_MODEL
    ):
        self.parts = [ClosedLoopProblem(log, config, parameterization, fit_s, model_path=model_path) for log in logs]
        first = self.parts[0]
        self.log, self.p, self.config, self.model_path = first.log, parameterization, first.config, model_path
        self.periods = sum(q.periods for q in self.parts)
        self.measured = np.concatenate([q.measured for q in self.parts])
        self.weight = np.concatenate([q.weight for q in self.parts])

    @property
    def evaluations(self) -> int:
        return sum(q.evaluations for q in self.parts)

    def residuals(self, xs: list[np.ndarray]) -> list[np.ndarray]:
        parts = [q.residuals(xs) for q in self.parts]
        return [np.concatenate([part[i] for part in parts]) for i in range(len(xs))]


def closed_loop_problem(
    logs: Sequence[FlightLog], config: RunConfig, parameterization: Parameterization, fit_s: float, model_path=DEFAULT_MODEL
) -> ClosedLoopProblem:
    if len(logs) == 1:
        return ClosedLoopProblem(logs[0], config, parameterization, fit_s, model_path=model_path)
    return JointProblem(logs, config, parameterization, fit_s, model_path)

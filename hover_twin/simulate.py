"""One closed-loop run: :func:`simulate` and :class:`ClosedLoop` (the driver lives in
:mod:`hover_twin.core.single`, beside the batch, :mod:`hover_twin.core.batch`; the plant cache is
:func:`hover_twin.plant.cached_plant`, the initial state :mod:`hover_twin.core.binding`, a run's
inputs :mod:`hover_twin.core.inputs`).
"""

from .core.single import KEEP_HISTORY_MAX_PERIODS, ClosedLoop, simulate

__all__ = ["simulate", "ClosedLoop", "KEEP_HISTORY_MAX_PERIODS"]

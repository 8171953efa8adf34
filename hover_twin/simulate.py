"""One closed-loop run: :func:`simulate` and :class:`ClosedLoop`, with the names a caller of them
needs. The driver itself lives in :mod:`hover_twin.core.single`, beside the batch
(:mod:`hover_twin.core.batch`); the plant cache in :mod:`hover_twin.plant`, the initial state in
:mod:`hover_twin.core.binding`, a run's inputs in :mod:`hover_twin.core.inputs`.
"""

from .core.binding import initial_quat
from .core.inputs import RunInputs, run_inputs
from .core.single import KEEP_HISTORY_MAX_PERIODS, ClosedLoop, simulate
from .core.status import OMEGA_MAX_RAD_S
from .plant import cached_plant

__all__ = ["simulate", "ClosedLoop", "cached_plant", "initial_quat", "run_inputs", "RunInputs", "OMEGA_MAX_RAD_S", "KEEP_HISTORY_MAX_PERIODS"]

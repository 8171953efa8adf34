"""``hover-twin compare``: the twin against a recorded log of a rig (or of another twin).

One job per module:

- :mod:`.replay`: the log's references in closed loop with the controller the rig ran, from the
  log's initial attitude; the twin's encoder angles against the rig's; the controller check (the
  twin's controller fed the logged angles, against the logged voltages);
- :mod:`.prediction`: open-loop prediction of the angles from the logged voltages over horizons,
  windows started from the log's state;
- :mod:`.report`: the Markdown report;
- :mod:`.figure`: rig against twin, angles and voltages (matplotlib);
- :mod:`.overlay`: the Rerun recording of both.

It reports; it does not judge.
"""

from __future__ import annotations

from .prediction import DEFAULT_HORIZONS_S, Prediction, predict
from .comparison import Comparison, compare_log, replay_config

__all__ = ["DEFAULT_HORIZONS_S", "Comparison", "Prediction", "compare_log", "predict", "replay_config"]

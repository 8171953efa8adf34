"""``hover-twin compare``: the twin against a recorded log of a rig (or of another twin).

:func:`compare_log` (also ``hover_twin.compare_log``) replays a log on the twin and gives a
:class:`Comparison`::

    import hover_twin as ht

    c = ht.compare_log(ht.read_log("rig-log/"), ht.load_config("rig.toml"), from_s=10.0)
    print(c.rms_deg(), c.rms_deg(held_out=True))   # (3,) roll, pitch, yaw, deg

One job per module:

- :mod:`.comparison`: the log's references in closed loop with the controller the rig ran, from
  the log's initial attitude; the twin's encoder angles against the rig's; the controller check
  (the twin's controller fed the logged angles, against the logged voltages);
- :mod:`.prediction`: open-loop prediction of the angles from the logged voltages over horizons,
  windows started from the log's state;
- :mod:`.coverage`: the prediction band of a fitted twin against the rig;
- :mod:`.markdown`: the Markdown report; :mod:`.json_report`: every figure as one JSON document;
- :mod:`.figure`: rig against twin, angles and voltages (matplotlib);
- :mod:`.overlay`: the Rerun recording of both.

It reports; it does not judge.
"""

from __future__ import annotations

from .prediction import DEFAULT_HORIZONS_S, Prediction, predict
from .comparison import Comparison, compare_log, replay_config

__all__ = ["DEFAULT_HORIZONS_S", "Comparison", "Prediction", "compare_log", "predict", "replay_config"]

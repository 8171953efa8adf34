"""Your own controller against the twin in real time (``hover-twin serve``), over the rig's I/O.

The server sends, every control period, the three encoder counts (8192 per revolution, zero at
level) and waits for four motor voltages; see docs/realtime.md for the packets::

    from hover_twin import hil

    with hil.connect("127.0.0.1:18920") as rig:
        for state in rig.states():              # one per control period, until the run ends
            roll, pitch, yaw = state.angles_rad  # the encoder readings, rad
            rig.send(state.k, my_controller(state.time_s, roll, pitch, yaw))  # V1..V4, volts
        print(rig.final.status_name)            # completed, fault, interrupted

:class:`Measurement` rebuilds the measured quaternion from the counts as the twin's sensor does
(for a controller written on quaternions, as the paper's). ``scripts/hil_example.py`` is a whole
example. A command later than the server's budget is not lost: the server holds the previous
voltages for that period (as a DAC holds its output) and counts it.
"""

from __future__ import annotations

from .client import Client, Measurement, ServerSilent, connect
from .packets import (
    COMMAND,
    COMMAND_MAGIC,
    COMPLETED,
    COUNTS_PER_REV,
    DEFAULT_PORT,
    FAULT,
    INTERRUPTED,
    RESOLUTION_RAD,
    RUNNING,
    STATE,
    STATE_MAGIC,
    State,
    pack_command,
    unpack_state,
)

__all__ = [
    "COMMAND",
    "COMMAND_MAGIC",
    "COMPLETED",
    "COUNTS_PER_REV",
    "Client",
    "DEFAULT_PORT",
    "FAULT",
    "INTERRUPTED",
    "Measurement",
    "RESOLUTION_RAD",
    "RUNNING",
    "STATE",
    "STATE_MAGIC",
    "ServerSilent",
    "State",
    "connect",
    "pack_command",
    "unpack_state",
]

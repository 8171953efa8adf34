"""The rig's I/O as UDP packets: little-endian, fixed size, no padding.

State, server to client, 32 bytes, ``struct`` format ``<4sIdiiiI``: magic ``b"HTS1"``, period k
(uint32), time t_k (float64, s), encoder counts roll, pitch, yaw (int32; COUNTS_PER_REV per
revolution, zero at level, the twin's signs), status (uint32: RUNNING, COMPLETED, FAULT,
INTERRUPTED).

Command, client to server, 40 bytes, ``<4sIdddd``: magic ``b"HTC1"``, the period k it answers
(uint32), V1..V4 (float64, volts, the twin's rotor order). A command for period HELLO (2^32 - 1)
only introduces its sender: the first valid command packet a server gets makes its sender the peer,
whatever its period and voltages.
"""

from __future__ import annotations

import select
import struct
import time
from typing import NamedTuple

from ..core.sensor import encoder_resolution
from ..errors import HoverTwinError

STATE = struct.Struct("<4sIdiiiI")
COMMAND = struct.Struct("<4sIdddd")
STATE_MAGIC, COMMAND_MAGIC = b"HTS1", b"HTC1"
STATE_SIZE, COMMAND_SIZE = STATE.size, COMMAND.size  # 32, 40
RUNNING, COMPLETED, FAULT, INTERRUPTED = 0, 1, 2, 3
STATUS_NAMES = {RUNNING: "running", COMPLETED: "completed", FAULT: "fault", INTERRUPTED: "interrupted"}
HELLO = 0xFFFF_FFFF  # the period of a command that only introduces its sender
COUNTS_PER_REV = 8192  # the rig's encoders; the packets' unit whatever [sensor] counts_per_rev says
RESOLUTION_RAD = encoder_resolution(COUNTS_PER_REV)  # one count, rad
DEFAULT_PORT = 18920
DEFAULT_HOST = "127.0.0.1"

assert STATE_SIZE == 32 and COMMAND_SIZE == 40


class State(NamedTuple):
    """A decoded state packet.

    Attributes:
        k: The control period (uint32).
        time_s: Its time t_k, s.
        counts: Encoder counts roll, pitch, yaw (``COUNTS_PER_REV`` per revolution, zero at level).
        status: ``RUNNING``, ``COMPLETED``, ``FAULT`` or ``INTERRUPTED``.
    """

    k: int
    time_s: float
    counts: tuple[int, int, int]  # roll, pitch, yaw
    status: int

    @property
    def angles_rad(self) -> tuple[float, float, float]:
        """Roll, pitch, yaw of the counts, rad (Z-Y-X gimbal angles)."""
        return tuple(c * RESOLUTION_RAD for c in self.counts)

    @property
    def running(self) -> bool:
        """Whether the run goes on (a command is expected)."""
        return self.status == RUNNING

    @property
    def status_name(self) -> str:
        """The status as a word: running, completed, fault, interrupted."""
        return STATUS_NAMES.get(self.status, f"status {self.status}")


def unpack_state(data: bytes | bytearray | memoryview) -> State | None:
    """Decode a state packet.

    Args:
        data: A received packet.

    Returns:
        The state, or None if it is not one (its size or magic).
    """
    if len(data) != STATE_SIZE:
        return None
    magic, k, t, roll, pitch, yaw, status = STATE.unpack(data)
    if magic != STATE_MAGIC:
        return None
    return State(k, t, (roll, pitch, yaw), status)


def pack_command(k: int, voltages) -> bytes:
    """Encode a command packet.

    Args:
        k: The period it answers.
        voltages: V1..V4, V.

    Returns:
        The 40 bytes of the packet.

    Raises:
        ValueError: Not four voltages.
    """
    v = [float(x) for x in voltages]
    if len(v) != 4:
        raise ValueError(f"voltages: expected 4 numbers (V1..V4), got {len(v)}")
    return COMMAND.pack(COMMAND_MAGIC, k, *v)


LISTENING = "hover-twin serve: listening on"  # serve's line on stderr once bound: LISTENING HOST:PORT (UDP), ...


def announced_port(proc, timeout_s: float = 120.0) -> int:
    """The UDP port a ``hover-twin serve`` child process (``subprocess.Popen`` with its stderr a text
    pipe) announces once its socket is bound (``--bind HOST:0`` picks a free one)."""
    end = time.monotonic() + timeout_s
    line = ""
    while time.monotonic() < end:
        ready, _, _ = select.select([proc.stderr], [], [], 0.5)
        if ready:
            line = proc.stderr.readline()
            if line.startswith(LISTENING):
                return int(line[len(LISTENING) :].split()[0].rsplit(":", 1)[1])
            if line == "" and proc.poll() is not None:
                break
    raise RuntimeError(f"hover-twin serve announced no port within {timeout_s:g} s; its last line: {line!r}")


class AddressError(HoverTwinError, ValueError):
    """An address that is not ``HOST:PORT``, as one line starting with the name it was given as."""


def parse_address(text: str, flag: str, default_host: str = DEFAULT_HOST, default_port: int = DEFAULT_PORT) -> tuple[str, int]:
    """``HOST:PORT``, ``HOST`` or ``:PORT`` (``[v6]:PORT`` for IPv6) as (host, port); AddressError (a ValueError) with one line."""
    text = text.strip()
    if not text:  # an empty value (a variable that was not set) is no address; the default is the flag left out
        raise AddressError(f"{flag}: expected HOST:PORT, got an empty address", argument=flag)
    host, port_text = text, ""
    if text.startswith("["):
        end = text.find("]")
        if end < 0:
            raise AddressError(f"{flag}: expected HOST:PORT, got {text!r}", argument=flag)
        host, rest = text[1:end], text[end + 1 :]
        if rest and not rest.startswith(":"):
            raise AddressError(f"{flag}: expected HOST:PORT, got {text!r}", argument=flag)
        port_text = rest[1:]
    elif text.count(":") == 1:
        host, port_text = text.split(":")
    elif text.count(":") > 1:
        raise AddressError(f"{flag}: expected HOST:PORT (an IPv6 address in brackets), got {text!r}", argument=flag)
    host = host or default_host
    if port_text == "":
        return host, default_port
    if not port_text.isdigit() or not 0 <= int(port_text) < 65536:
        raise AddressError(f"{flag}: expected a port 0..65535, got {port_text!r}", argument=flag)
    return host, int(port_text)

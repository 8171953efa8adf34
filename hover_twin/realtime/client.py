"""A client of ``hover-twin serve``: receive the state packets, send the commands.

:class:`Client` is the packet layer (:mod:`hover_twin.realtime.hil` is its user-facing name);
:func:`drive` runs one of the twin's compiled controllers through it, as ``hover-twin drive`` does:
per state packet it rebuilds the measured quaternion from the counts exactly as the twin's sensor
forms it (:func:`~hover_twin.core.sensor.rebuild`, without noise: the server has applied the
noise before it took the counts), runs the controller's compiled step on it and the run's
reference, forms the voltages by the run's actuator shim (eq. 6 for a virtual-input controller)
and sends them before the V_max limit, which the server applies and flags as a run does.
"""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass
from typing import Iterator

import numpy as np
from .. import _jit  # noqa: F401  (numba's cache folder, before any cached function)
from numba import njit

from ..controllers import dispatch, make_controller
from ..core.actuator import actuate
from ..core.inputs import RunInputs
from ..core.sensor import initial_measurement, rebuild
from ..errors import HoverTwinError
from ..params import RunConfig
from .packets import (
    COMMAND,
    COMMAND_MAGIC,
    COMMAND_SIZE,
    DEFAULT_HOST,
    DEFAULT_PORT,
    HELLO,
    RESOLUTION_RAD,
    STATE,
    STATE_MAGIC,
    STATE_SIZE,
    State,
    parse_address,
)

RECEIVE_BUFFER_BYTES = 1 << 20
HELLO_INTERVAL_S = 0.2  # the hello is repeated this often until the first state comes


class ServerSilent(HoverTwinError, TimeoutError):
    """No state packet from the server within the timeout."""


class Client:
    """A UDP socket connected to a server; only its packets reach it.

    Iterate :meth:`states` and :meth:`send` a command for each; the final packet (the run's
    status) is in ``final`` afterwards. Use it in a ``with`` block (the socket is closed at its end).

    Args:
        server: ``"HOST:PORT"`` or (host, port) of ``hover-twin serve``.
        timeout_s: The longest wait for a state packet once the run has begun, s
            (:class:`ServerSilent` after it).

    Raises:
        ValueError: ``server`` is not HOST:PORT.
        OSError: The host does not resolve.
    """

    def __init__(self, server: str | tuple[str, int] = (DEFAULT_HOST, DEFAULT_PORT), *, timeout_s: float = 5.0):
        host, port = parse_address(server, "server") if isinstance(server, str) else server
        family, _, _, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
        self.server = (host, port)
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        self.sock.connect(address)
        self.timeout_s = float(timeout_s)
        self.final: State | None = None
        self.first: State | None = None
        self.started = False  # a state packet has come
        self._packet = bytearray(STATE_SIZE + 1)  # one more byte: a longer packet shows
        self._command = bytearray(COMMAND_SIZE)
        self._hello = COMMAND.pack(COMMAND_MAGIC, HELLO, 0.0, 0.0, 0.0, 0.0)

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()

    def start(self, wait_s: float = 10.0) -> State:
        """Introduce this client (the hello, repeated) until the first state packet comes.

        Args:
            wait_s: How long to wait for it, s.

        Returns:
            The first state packet (also the final one if the run has already ended).

        Raises:
            ServerSilent: No state packet within ``wait_s``.
        """
        end = time.monotonic() + wait_s
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise ServerSilent(f"no state from the server at {self.server[0]}:{self.server[1]} within {wait_s:g} s")
            try:
                self.sock.send(self._hello)
            except ConnectionRefusedError:  # nobody there yet
                pass
            try:
                state = self.receive(min(HELLO_INTERVAL_S, left))
            except (ServerSilent, ConnectionRefusedError):
                continue
            if state is not None:
                self.first = state
                self.started = True
                if not state.running:
                    self.final = state
                return state

    def receive(self, timeout_s: float | None = None) -> State | None:
        """The next packet.

        Args:
            timeout_s: How long to wait, s (default: the client's ``timeout_s``).

        Returns:
            The state packet, or None for anything else that came (a wrong size or magic).

        Raises:
            ServerSilent: Nothing came within ``timeout_s``.
        """
        self.sock.settimeout(self.timeout_s if timeout_s is None else timeout_s)
        try:
            n = self.sock.recv_into(self._packet)
        except TimeoutError:
            raise ServerSilent(f"no state from the server at {self.server[0]}:{self.server[1]} for {self.sock.gettimeout():g} s") from None
        if n != STATE_SIZE:
            return None
        magic, k, t, roll, pitch, yaw, status = STATE.unpack_from(self._packet)
        if magic != STATE_MAGIC:
            return None
        return State(k, t, (roll, pitch, yaw), status)

    def states(self, wait_s: float = 10.0) -> Iterator[State]:
        """The running states, from the first (:meth:`start` if not done yet) to the final packet.

        Args:
            wait_s: How long :meth:`start` waits for the first, s.

        Yields:
            One state per control period while the run runs; the final packet (the run's status)
            is then in ``final``.

        Raises:
            ServerSilent: The server fell silent (no packet within ``timeout_s``).
        """
        state = self.first if self.first is not None else self.start(wait_s)
        self.first = None
        while True:
            if state is not None:
                if not state.running:
                    self.final = state
                    return
                yield state
            state = self.receive()

    def send(self, k: int, voltages) -> None:
        """Send the command answering period ``k``.

        Args:
            k: The period of the state packet it answers (``state.k``).
            voltages: V1..V4, V, in the twin's rotor order (the server limits them to [0, V_max]).
        """
        v1, v2, v3, v4 = voltages
        COMMAND.pack_into(self._command, 0, COMMAND_MAGIC, k, v1, v2, v3, v4)
        self.sock.send(self._command)


def connect(server: str | tuple[str, int] = (DEFAULT_HOST, DEFAULT_PORT), *, timeout_s: float = 5.0) -> Client:
    """A :class:`Client` of the server at ``server`` (use it in a ``with`` block).

    Args:
        server: ``"HOST:PORT"`` or (host, port) of ``hover-twin serve``.
        timeout_s: The longest wait for a state packet once the run has begun, s.

    Returns:
        The client, its socket connected (UDP: nothing is sent until :meth:`Client.start`).
    """
    return Client(server, timeout_s=timeout_s)


class Measurement:
    """The measured quat_wxyz of state packets, rebuilt as the twin's sensor forms it (sign continuous).

    Feed it every packet's counts in order: the sign of each quaternion follows the last one's.
    """

    def __init__(self):
        self.q_wxyz = initial_measurement()
        self._ones = np.ones(4)

    def update(self, counts) -> np.ndarray:
        """The measurement of the next packet.

        Args:
            counts: (3,) encoder counts roll, pitch, yaw (``state.counts``).

        Returns:
            (4,) the measured quat_wxyz (this object's own array, updated in place by the next call).
        """
        rebuild(counts[0] * RESOLUTION_RAD, counts[1] * RESOLUTION_RAD, counts[2] * RESOLUTION_RAD, self._ones, self.q_wxyz)
        return self.q_wxyz


# -- a compiled controller as a client -------------------------------------------------------------


@njit(cache=True)
def controller_period(kind, output, params, state, counts, q_meas, q_des, cmd, internals, u, scratch, voltage, bias, vmax, ones):
    """One period of a compiled controller on a state packet's counts; the voltages to send are
    ``scratch`` afterwards (before the V_max limit, which the server applies)."""
    rebuild(counts[0] * RESOLUTION_RAD, counts[1] * RESOLUTION_RAD, counts[2] * RESOLUTION_RAD, ones, q_meas)
    dispatch.control(kind, params, state, q_meas, q_des, cmd, internals)
    actuate(output, cmd, bias, vmax, voltage, u, scratch)


@dataclass
class DriveResult:
    final: State | None  # the server's final packet (None: the server went silent)
    answered: int  # commands sent
    skipped: int  # state packets that never came (periods the controller did not see)


class Driver:
    """``config``'s controller, ready to answer state packets (compiled before the first one comes)."""

    def __init__(self, config: RunConfig):
        ctl = make_controller(config)
        self.kind, self.output, self.params, self.state = ctl.kind, ctl.output, ctl.params, ctl.initial_state()
        self.bias, self.vmax = float(config.actuator.bias_voltage), float(config.actuator.max_voltage)
        self.q_meas, self.ones = initial_measurement(), np.ones(4)
        self.cmd, self.internals = np.zeros(4), np.zeros(len(ctl.internal_names))
        self.u, self.voltage_V = np.zeros(3), np.zeros(4)
        self.command_V = np.zeros(4)  # what is sent: the voltages before the V_max limit
        self.counts = np.zeros(3, dtype=np.int64)
        self.chunk = config.rates.periods_per_second  # the run's chunks of the reference
        self.inputs = RunInputs(config)
        self.table_k0, self.table = -self.chunk - 1, np.zeros((0, 4))  # no table yet
        self._reference(0)
        # compile before any deadline: one period on copies of the state
        controller_period(
            self.kind, self.output, self.params, self.state.copy(), self.counts, self.q_meas.copy(), self.table[0], self.cmd,
            self.internals, self.u, self.command_V.copy(), self.voltage_V, self.bias, self.vmax, self.ones,
        )  # fmt: skip

    def _reference(self, k: int) -> None:
        self.table_k0 = (k // self.chunk) * self.chunk
        self.table = self.inputs.chunk(self.table_k0, self.table_k0 + self.chunk)[0]

    def voltages(self, k: int, counts) -> np.ndarray:
        """The command answering period k's counts (the returned array is reused)."""
        if not self.table_k0 <= k < self.table_k0 + self.chunk:
            self._reference(k)
        c = self.counts
        c[0], c[1], c[2] = counts
        controller_period(
            self.kind, self.output, self.params, self.state, c, self.q_meas, self.table[k - self.table_k0], self.cmd,
            self.internals, self.u, self.command_V, self.voltage_V, self.bias, self.vmax, self.ones,
        )  # fmt: skip
        return self.command_V

    def run(self, client: Client, wait_s: float = 10.0) -> DriveResult:
        """Answer every state packet until the server's final one (introducing the client first
        unless it has begun; :class:`ServerSilent` if no state comes within ``wait_s``)."""
        from .server import no_collector

        answered = skipped = 0
        last = -1
        send, voltages = client.send, self.voltages
        with no_collector():  # before the first state: a full collection takes milliseconds
            for s in client.states(wait_s):
                k = s.k
                send(k, voltages(k, s.counts))
                answered += 1
                if k > last + 1:
                    skipped += k - last - 1
                last = k
        return DriveResult(client.final, answered, skipped)


def drive(config: RunConfig, client: Client, *, wait_s: float = 10.0) -> DriveResult:
    """Run ``config``'s controller against the server until its final packet."""
    return Driver(config).run(client, wait_s)

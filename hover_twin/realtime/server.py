"""The twin in place of the rig: one run paced by the wall clock, its I/O over UDP.

The run is a lane of :class:`~hover_twin.stepping.lanes.Lanes` (as a Gymnasium environment's) whose
controller is the external command, stepped one period at a time by
:func:`hover_twin.stepping.period.one_env_period`: the run's own sensor, actuator shim, V_max limit and
flags, fault checks, row layout and physics, no second loop. Around each step:

- at the period's deadline t0 + k dt (absolute: a late period never shifts the next ones), send
  the state packet of period k: the encoder counts of the measurement the period's controller gets
  (quantised, noisy, delayed, dropped out as configured; :func:`~hover_twin.core.sensor.encoder_counts`
  of the lane's observation), prepared before the deadline;
- wait for the command packet of period k until the budget, taking in every packet that came: a
  command newer than any before is the newest (the DAC's output from then on); one for period k
  ends the wait;
- run the period with the newest command's voltages (held when the period's own did not come);
- sleep until shortly before the next deadline, then spin to it.

Packets of the wrong size or magic, from another address than the peer, or for a period that is
not newer than the newest command (or lies in the future) are dropped and counted; none can reach
further than the four numbers of the command, which go through the run's checks.
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import math
import os
import select
import signal
import socket
import sys
import threading
import time

import numpy as np

from ..controllers.base import OUTPUT_VOLTAGE
from ..core.sensor import encoder_counts
from ..core.status import interrupted
from ..stepping import observation, period
from ..stepping.lanes import Lanes
from ..params import RunConfig
from ..plant import Plant
from ..result import ExitStatus
from .packets import (
    COMMAND,
    COMMAND_MAGIC,
    COMMAND_SIZE,
    COMPLETED,
    FAULT,
    HELLO,
    INTERRUPTED,
    RESOLUTION_RAD,
    RUNNING,
    STATE,
    STATE_MAGIC,
    STATE_SIZE,
)
from .stats import ServerStats

SPIN_NS = 300_000  # sleep until this long before a deadline, then spin (time.sleep overshoots by ~0.1 ms, p99 ~0.4 ms)
RECEIVE_BUFFER_BYTES = 4 << 20  # SO_RCVBUF: a burst of garbage cannot push a command out
PACKET_BUFFER = 2048  # bigger than any valid packet: an oversized one shows its size
SELECT_SLICE_S = 0.05  # the longest wait without looking at the stop flag
SWITCH_INTERVAL_S = 1e-4  # sys.setswitchinterval while serving: the output thread gives the GIL back soon


def open_socket(host: str, port: int) -> socket.socket:
    """A non-blocking UDP socket bound to (host, port) with a big receive buffer (OSError if it cannot be)."""
    family, _, _, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM, flags=socket.AI_PASSIVE)[0]
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        sock.bind(address)
        sock.setblocking(False)
    except BaseException:
        sock.close()
        raise
    return sock


def status_code(status: ExitStatus) -> int:
    """The status field of the final state packet."""
    if status is ExitStatus.COMPLETED:
        return COMPLETED
    if status is ExitStatus.INTERRUPTED:
        return INTERRUPTED
    return FAULT


def tighten_timer_slack() -> None:
    """Linux: this thread's timer slack from 50 us to 1 us, so sleep and select wake on time (best effort)."""
    with contextlib.suppress(Exception):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(29, 1000, 0, 0, 0)  # PR_SET_TIMERSLACK, ns


@contextlib.contextmanager
def no_collector():
    """Python's cyclic garbage collector off while the block runs (a full collection over the
    objects of numba, MuJoCo and Rerun takes milliseconds); what exists before is frozen out of
    later collections. Reference counting still frees everything the paced loop drops."""
    was_enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if was_enabled:
            gc.enable()


@contextlib.contextmanager
def realtime_priority(priority: int | None):
    """The calling thread under SCHED_FIFO at ``priority`` (1..99) while the block runs (None: as it is).
    PermissionError (an OSError) if the system does not allow it (CAP_SYS_NICE or an rtprio limit)."""
    if not priority:
        yield
        return

    previous = os.sched_getscheduler(0), os.sched_getparam(0)
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, previous[0], previous[1])


class StopFlag:
    """True once SIGINT or SIGTERM came (while :meth:`installed`): the paced loop looks at it each period."""

    def __init__(self):
        self.signals: list[int] = []

    def __bool__(self) -> bool:
        return bool(self.signals)

    @contextlib.contextmanager
    def installed(self):
        if threading.current_thread() is not threading.main_thread():
            yield self
            return

        def handler(signum, frame):
            self.signals.append(signum)

        previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield self
        finally:
            for sig, old in previous.items():
                signal.signal(sig, old)


class Server:
    """One served run of ``config`` on ``sock`` (see :func:`open_socket`). Use once:
    :meth:`wait_for_peer`, :meth:`run`, :meth:`send_final`."""

    def __init__(self, config: RunConfig, plant: Plant, sock: socket.socket, *, budget_s: float | None = None):
        self.config = config
        self.sock = sock
        self.address = sock.getsockname()[:2]
        dt = config.rates.control_dt
        self.budget_s = 0.5 * dt if budget_s is None else float(budget_s)
        if not (self.budget_s > 0 and math.isfinite(self.budget_s)):
            raise ValueError(f"budget: expected a finite time > 0, got {budget_s!r}")
        self._warm_up(plant)
        self.lanes = Lanes(config, 1, OUTPUT_VOLTAGE, plant, keep_rows=True)
        self.lanes.reset(0, config)
        self.signal_names = self.lanes.signal_names
        self.stats = ServerStats(dt, self.budget_s)
        self.peer = None
        self.action = np.zeros(4)  # the newest command's V1..V4: the DAC's output (0 V before the first)
        self.counts = np.zeros(3, dtype=np.int64)
        self.q_meas = self.lanes.out[0, observation.O_MEAS : observation.O_MEAS + 4]  # the observation: what period K's controller gets
        self.state_buffer = bytearray(STATE_SIZE)
        self.packet = bytearray(PACKET_BUFFER)
        self.status: ExitStatus | None = None
        self.message = ""
        self._pack_state(0, RUNNING)  # compiled here too

    def _warm_up(self, plant: Plant) -> None:
        """Compile the step before any deadline: one period of a throwaway lane."""
        warm = Lanes(self.config, 1, OUTPUT_VOLTAGE, plant)
        warm.reset(0, self.config)
        period.one_env_period(0, *warm.args, np.zeros(4))

    @property
    def rows(self) -> int:
        """Periods run."""
        return self.lanes.period(0)

    def _drop(self, reason: str) -> None:
        self.stats.dropped[reason] += 1

    def wait_for_peer(self, stop) -> bool:
        """Until the first valid command packet; its sender becomes the peer. False if stopped first."""
        sock, packet = self.sock, self.packet
        while not stop:
            readable, _, _ = select.select([sock], [], [], SELECT_SLICE_S)
            if not readable:
                continue
            while True:
                try:
                    n, address = sock.recvfrom_into(packet)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:  # e.g. an ICMP error of an earlier send: not a packet
                    continue
                if n != COMMAND_SIZE:
                    self._drop("size")
                elif COMMAND.unpack_from(packet)[0] != COMMAND_MAGIC:
                    self._drop("magic")
                else:
                    self.peer = address
                    return True
        return False

    def _pack_state(self, k: int, status: int) -> None:
        encoder_counts(self.q_meas, RESOLUTION_RAD, self.counts)
        c = self.counts
        STATE.pack_into(self.state_buffer, 0, STATE_MAGIC, k, k * self.config.rates.control_dt, c[0], c[1], c[2], status)

    def run(self, feed, stop) -> tuple[ExitStatus, str]:
        """The paced periods until the end of the run, a fault, ``stop`` or a failed output; (status, message).
        ``feed``: an :class:`~hover_twin.realtime.output_process.OutputFeed` (or None) that gets each chunk's rows."""
        previous_switch = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        tighten_timer_slack()
        try:
            with no_collector():
                return self._run(feed, stop)
        finally:
            sys.setswitchinterval(previous_switch)

    def _run(self, feed, stop) -> tuple[ExitStatus, str]:
        """The paced loop, one period a turn: at its deadline send the state, wait for its command, step it."""
        k = self._start()
        while True:
            ended = self._stopped(k, feed, stop)
            if ended is not None:
                break
            deadline = self.t0 + int(k * self.dt_ns)
            start = self._wait_until(deadline)
            sent = self._send_state()
            got = self._wait_for_command(k, sent, deadline + self.budget_ns, stop)
            self._count(k, start - deadline, got)
            ended = self._step(feed)
            if ended is not None:
                break
            k = self.rows
        return self._finish(feed, *ended)

    def _start(self) -> int:
        """The run's clock and its chunk of timing figures (period-start lateness, command latency, late
        flag: handed to the outputs with the rows); the state packet of the first period. Returns it."""
        dt = self.config.rates.control_dt
        self.dt, self.dt_ns, self.budget_ns = dt, dt * 1e9, int(round(self.budget_s * 1e9))
        chunk = self.lanes.chunk
        self.timing = np.zeros(chunk), np.full(chunk, math.nan), np.zeros(chunk)
        self.newest = -1  # period of the newest command taken
        self.readable = [self.sock]  # of select.select: built once, not per period
        self.step_args = (0, *self.lanes.args)
        k = self.rows
        self._pack_state(k, RUNNING)
        self.cpu0 = time.process_time()
        self.t0 = time.perf_counter_ns()
        return k

    def _stopped(self, k: int, feed, stop) -> tuple[ExitStatus, str] | None:
        """(status, message) if the run ends before period k: a signal, or an output that failed."""
        if stop:
            return interrupted(k, self.dt)
        if feed is not None and feed.error is not None:
            return ExitStatus.OUTPUT_ERROR, str(feed.error)
        return None

    @staticmethod
    def _wait_until(deadline: int) -> int:
        """Sleep until shortly before ``deadline`` (perf_counter_ns), spin to it; the time it ended."""
        perf_ns = time.perf_counter_ns
        remaining = deadline - perf_ns()
        if remaining > SPIN_NS:
            time.sleep((remaining - SPIN_NS) * 1e-9)
        while perf_ns() < deadline:
            pass
        return perf_ns()

    def _send_state(self) -> int:
        """The state packet prepared for this period, to the peer; the time it went."""
        try:
            self.sock.sendto(self.state_buffer, self.peer)
        except OSError:  # the peer's port is closed for now (ICMP): the period goes on without it
            pass
        return time.perf_counter_ns()

    def _wait_for_command(self, k: int, sent: int, budget_end: int, stop) -> bool:
        """Take in every packet that came until period k's command does or the budget ends (True: it came).
        A newer command than any before sets the voltages held from now on."""
        sock, peer, packet, action, stats = self.sock, self.peer, self.packet, self.action, self.stats
        dropped, hist_latency, latency_us = stats.dropped, stats.latency, self.timing[1]
        perf_ns, unpack, t0, dt_ns = time.perf_counter_ns, COMMAND.unpack_from, self.t0, self.dt_ns
        rlist = self.readable
        newest = self.newest
        got = False
        while True:
            while True:
                try:
                    n, address = sock.recvfrom_into(packet)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:  # an ICMP error of an earlier send: not a packet
                    continue
                received = perf_ns()
                if address != peer:
                    dropped["sender"] += 1
                    continue
                if n != COMMAND_SIZE:
                    dropped["size"] += 1
                    continue
                magic, j, v1, v2, v3, v4 = unpack(packet)
                if magic != COMMAND_MAGIC:
                    dropped["magic"] += 1
                    continue
                if j == HELLO:
                    continue  # the client's hello, repeated before it saw the first state
                if j > k or j <= newest:
                    dropped["period"] += 1
                    continue
                newest = self.newest = j
                action[0], action[1], action[2], action[3] = v1, v2, v3, v4
                if j == k:
                    got = True
                    hist_latency.add(received - sent)
                    latency_us[k - self.lanes.counters[0, period.BASE]] = (received - sent) * 1e-3
                else:  # the command of an earlier period, after its budget: held from now on
                    stats.late_arrivals += 1
                    hist_latency.add(received - (t0 + int(j * dt_ns)))
            if got or stop:
                return got
            wait_ns = budget_end - perf_ns()
            if wait_ns <= 0:
                return got
            select.select(rlist, (), (), min(wait_ns * 1e-9, SELECT_SLICE_S))

    def _count(self, k: int, lateness_ns: int, got: bool) -> None:
        """Period k's figures: its start's lateness, whether it runs on its own command or held voltages."""
        stats, (lateness_us, latency_us, late) = self.stats, self.timing
        r = k - self.lanes.counters[0, period.BASE]
        stats.lateness.add(lateness_ns)
        lateness_us[r] = lateness_ns * 1e-3
        if got:
            stats.on_time += 1
            late[r] = 0.0
        else:
            stats.held += 1
            late[r] = 1.0
            latency_us[r] = math.nan

    def _step(self, feed) -> tuple[ExitStatus, str] | None:
        """Run the period with the newest command's voltages; at the end of a chunk hand its rows to the
        outputs and draw the next. (status, message) if the run ended, else the next state packet is ready."""
        lanes = self.lanes
        code = period.one_env_period(*self.step_args, self.action)
        k = self.rows
        self.stats.periods = k
        if code == period.REFILL:
            self._hand_rows(feed, lanes.chunk)
            lanes.refill(0)
            self.timing[1][:] = math.nan
            clock = lanes.clock_fault(0)
            if clock is not None:
                return clock
        elif code != period.RUNNING:
            return lanes.status(0)  # TERMINATED (a fault) or TRUNCATED (the end of the run)
        self._pack_state(k, RUNNING)
        return None

    def _hand_rows(self, feed, m: int) -> None:
        """The chunk's first ``m`` rows and their timing figures to the outputs (if there are any)."""
        if feed is not None:
            lanes = self.lanes
            feed.put(int(lanes.counters[0, period.BASE]), lanes.rows[0][:m], lanes.q_des[0][:m], self.timing)

    def _finish(self, feed, status: ExitStatus, message: str) -> tuple[ExitStatus, str]:
        """The run's wall and CPU time; the rows of the last, partial chunk to the outputs."""
        self.stats.wall_s = (time.perf_counter_ns() - self.t0) * 1e-9
        self.stats.cpu_s = time.process_time() - self.cpu0
        self._hand_rows(feed, self.rows - int(self.lanes.counters[0, period.BASE]))
        self.status, self.message = status, message
        return status, message

    def send_final(self, status: ExitStatus) -> None:
        """The final state packet: the period the run ended at, the status; to the peer, if there is one."""
        if self.peer is None:
            return
        self._pack_state(self.rows, status_code(status))
        with contextlib.suppress(OSError):
            self.sock.sendto(self.state_buffer, self.peer)

    def close(self) -> None:
        self.sock.close()

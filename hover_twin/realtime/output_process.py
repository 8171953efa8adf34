"""The server's rows to its outputs (CSV, Rerun) in a process of their own.

Formatting CSV text and building Arrow batches for Rerun takes milliseconds per second of rows,
much of it in native calls that hold Python's GIL throughout: in a thread beside the paced loop
that made periods start late (measured: lateness p99 0.02 ms without outputs, 1.6 ms with CSV and
.rrd in a thread). So they run in a child process (``python -m hover_twin.realtime.output_process``),
which the paced loop only hands a copy of each chunk's rows to, through a pipe written by a
thread of its own (a write never holds the loop).

In the child, :class:`OutputFeed` makes the rows a run's chunks (a
:class:`~hover_twin.result.SimResult` per chunk, with the run's events: scheduled faults, the first
saturation, MuJoCo's warning, the exit status) for the run's observers
(:class:`~hover_twin.run_csv.CsvSink`, :class:`~hover_twin.recording.RecordingSink`) and sends the
timing series to the recording. The child ignores SIGINT and SIGTERM: the server ends it (status,
message) once the run has ended, and it publishes the files as a run does; if the server vanishes
without that (its pipe closes), the child drops its unfinished files.

Messages, pickled: to the child ``("open", config, signal names, csv, rrd, spawn, connect)``, ``("rows",
k0, raw, q_des, timing)``, ``("finish", status, message, rows, warning)``; back ``("ready",)`` or
``("usage", text)``, ``("failed", text)`` when an output fails, ``("done", metrics, events, error)``.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import queue
import signal
import subprocess
import sys
import threading

import numpy as np

from ..core.status import RunLog
from ..errors import HoverTwinError
from ..metrics import MetricsAccumulator
from ..params import RunConfig
from ..result import COL_SAT_MASK, N_STATE_COLS, ExitStatus, SimResult
from ..files import WriteFailed
from ..run_csv import CsvSink
from ..plant import cached_plant

FINISH_TIMEOUT_S = 3.0  # the child's files must be out before the 4 s exit deadline after a signal


class OutputFeed:
    """A run's observers fed chunk by chunk (in the process that writes). ``recording``: the
    RecordingSink among them, which also gets the timing series."""

    def __init__(self, config: RunConfig, signal_names: tuple[str, ...], observers, recording=None):
        self.config = config
        self.names = tuple(signal_names)
        self.observers = tuple(observers)
        self.recording = recording
        self.log = RunLog(config)
        self.events = self.log.events
        self.metrics = MetricsAccumulator(config)
        self.last: tuple[int, np.ndarray, np.ndarray] | None = None  # the last chunk's rows (for the result)
        if recording is not None:
            from ..recording.layout import timing_styles

            for entity, style in timing_styles():
                recording.rec.log(entity, style, static=True, strict=True)

    def put(self, k0: int, raw: np.ndarray, q_des: np.ndarray, timing) -> None:
        """Rows k0.. (the feed keeps them: hand over arrays nobody changes afterwards)."""
        if raw.shape[0] == 0:
            return
        k1 = k0 + raw.shape[0]
        self.log.due(k1)
        self.log.saturation(raw[:, COL_SAT_MASK], k0)
        chunk = SimResult(config=self.config, raw=raw, controller_signals=self.names, quat_des_wxyz=q_des, events=self.events, first_period=k0)
        self.metrics.update(chunk)
        chunk.summary = self.metrics.result()
        self.last = (k0, raw, q_des)
        for observer in self.observers:
            observer(chunk, k0, k1)
        if self.recording is not None:
            self._send_timing(k0, timing)

    def _send_timing(self, k0: int, timing) -> None:
        import rerun as rr

        from ..recording.columns import time_column
        from ..recording.layout import TIMING

        lateness, latency, late = timing
        times = time_column(np.arange(k0, k0 + lateness.shape[0]) * self.config.rates.control_dt)
        for key, values in (("lateness", lateness), ("latency", latency), ("late", late)):
            self.recording.rec.send_columns(TIMING[key], indexes=[times], columns=rr.Scalars.columns(scalars=values), strict=True)

    def finish(self, status: ExitStatus, message: str, rows: int, warning: str | None) -> SimResult:
        """The end's events (``warning``: MuJoCo's message of a physics warning); the run's result
        (its last chunk's rows, the summary over all of them) for the observers' ``finish``."""
        self.log.end(status, message, rows, warning)
        k0, raw, q_des = self.last if self.last is not None else (0, np.zeros((0, N_STATE_COLS + len(self.names))), np.zeros((0, 4)))
        return SimResult(
            config=self.config, raw=raw, controller_signals=self.names, quat_des_wxyz=q_des, status=status, message=message,
            events=self.events, first_period=k0, summary=self.metrics.result(),
        )  # fmt: skip


class RunFeed:
    """What the paced loop hands each chunk to, in the server's process: the run's metrics (for its
    summary) here, the rows to the output process (``outputs``, or None without outputs)."""

    def __init__(self, config: RunConfig, signal_names, outputs: "OutputProcess | None" = None):
        self.config = config
        self.names = tuple(signal_names)
        self.outputs = outputs
        self.metrics = MetricsAccumulator(config)
        self.last: tuple[int, np.ndarray, np.ndarray] | None = None

    @property
    def error(self) -> str | None:
        """The failure of an output, once the output process has reported one."""
        return self.outputs.error if self.outputs is not None else None

    def put(self, k0: int, raw: np.ndarray, q_des: np.ndarray, timing) -> None:
        """Rows k0.. of the lane's table (copied here: the lane reuses it) and their timing series."""
        n = raw.shape[0]
        if n == 0:
            return
        raw, q_des = raw.copy(), q_des.copy()
        self.metrics.update(SimResult(config=self.config, raw=raw, controller_signals=self.names, quat_des_wxyz=q_des, first_period=k0))
        self.last = (k0, raw, q_des)
        if self.outputs is not None:
            self.outputs.put(k0, raw, q_des, tuple(t[:n].copy() for t in timing))

    def finish(self, status: ExitStatus, message: str, rows: int, warning: str | None) -> SimResult:
        """The outputs finished (their files published); the run's result: the last chunk's rows,
        the summary over all, status ``output error`` if an output failed."""
        events: list[tuple[float, str]] = []
        if self.outputs is not None:
            _, events, error = self.outputs.finish(status, message, rows, warning)
            if error is not None and status is not ExitStatus.OUTPUT_ERROR:
                status, message = ExitStatus.OUTPUT_ERROR, error
        k0, raw, q_des = self.last if self.last is not None else (0, np.zeros((0, N_STATE_COLS + len(self.names))), np.zeros((0, 4)))
        return SimResult(
            config=self.config, raw=raw, controller_signals=self.names, quat_des_wxyz=q_des, status=status, message=message,
            events=events, first_period=k0, summary=self.metrics.result(),
        )  # fmt: skip

    def close(self) -> None:
        if self.outputs is not None:
            self.outputs.close()


class OutputFailed(HoverTwinError):
    """An output of the served run could not be written (the text names the output, path and error)."""


class OutputRefused(HoverTwinError, ValueError):
    """An output option that cannot be opened (a recording option): bad input, one line."""


class OutputProcess:
    """The parent's side: the child process, the thread that writes to it, the thread that reads from it.

    ``csv``, ``rrd``: paths as given on the command line (checked by the caller), or None;
    ``spawn``, ``connect``: as ``hover-twin serve``'s. Raises OutputRefused for an output that cannot
    be opened (a recording option)."""

    def __init__(self, config: RunConfig, signal_names, *, csv=None, rrd=None, spawn=False, connect=None, timing=True):
        reply_read, reply_write = os.pipe()
        env = {**os.environ}
        package_root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        env["PYTHONPATH"] = package_root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self.child = subprocess.Popen(
            [sys.executable, "-m", "hover_twin.realtime.output_process", str(reply_write)],
            stdin=subprocess.PIPE, pass_fds=(reply_write,), env=env, start_new_session=True,
        )  # fmt: skip
        os.close(reply_write)
        self.replies = os.fdopen(reply_read, "rb")
        self.error: str | None = None
        self.done = None
        self._ready = threading.Event()
        self._finished = threading.Event()
        self._queue: queue.Queue = queue.Queue()
        self._send(("open", config, tuple(signal_names), None if csv is None else str(csv), None if rrd is None else str(rrd), spawn, connect))
        self._writer = threading.Thread(target=self._write, name="hover_twin serve outputs (to)", daemon=True)
        self._reader = threading.Thread(target=self._read, name="hover_twin serve outputs (from)", daemon=True)
        self._writer.start()
        self._reader.start()
        self._ready.wait(120.0)
        if self._usage is not None:
            self.close()
            raise OutputRefused(self._usage)
        if not self._ready.is_set() or self.error is not None:
            self.close()
            raise OutputFailed(self.error or "the output process did not start")

    _usage: str | None = None

    def _send(self, message) -> None:
        self._queue.put(message)

    def _write(self) -> None:
        stream = self.child.stdin
        try:
            while True:
                message = self._queue.get()
                if message is None:
                    break
                pickle.dump(message, stream, protocol=pickle.HIGHEST_PROTOCOL)
                stream.flush()
        except (OSError, ValueError):  # the child is gone: the reader says so
            pass
        finally:
            with contextlib.suppress(OSError, ValueError):
                stream.close()

    def _read(self) -> None:
        try:
            while True:
                reply = pickle.load(self.replies)
                kind = reply[0]
                if kind == "ready":
                    self._ready.set()
                elif kind == "usage":
                    self._usage = reply[1]
                    self._ready.set()
                elif kind == "failed":
                    if self.error is None:
                        self.error = reply[1]
                elif kind == "done":
                    self.done = reply
                    self._finished.set()
                    return
        except (EOFError, OSError, pickle.UnpicklingError):
            if self.error is None and not self._finished.is_set():
                self.error = "the output process ended unexpectedly"
            self._ready.set()
            self._finished.set()

    def put(self, k0: int, raw: np.ndarray, q_des: np.ndarray, timing) -> None:
        """Rows k0.. and their timing series to the child (arrays nobody changes afterwards)."""
        self._send(("rows", k0, raw, q_des, timing))

    def finish(self, status: ExitStatus, message: str, rows: int, warning: str | None):
        """End the child: its files published (or dropped); (metrics, events, error text or None)."""
        self._send(("finish", status.value, message, rows, warning))
        self._send(None)
        if not self._finished.wait(FINISH_TIMEOUT_S + 60.0 * (status is not ExitStatus.INTERRUPTED)):
            self.close()
            return None, [], "the output process did not finish in time"
        self.close()
        if self.done is None:
            return None, [], self.error or "the output process ended unexpectedly"
        _, metrics, events, error = self.done
        return metrics, events, error

    def close(self) -> None:
        self._send(None)
        try:
            self.child.wait(FINISH_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.child.kill()
            self.child.wait(5.0)
        with contextlib.suppress(OSError):
            self.replies.close()


# -- the child ----------------------------------------------------------------------------------


def child_main(reply_fd: int) -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the server ends this process when its run ends
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    replies = os.fdopen(reply_fd, "wb")
    commands = sys.stdin.buffer

    def reply(*message) -> None:
        pickle.dump(message, replies, protocol=pickle.HIGHEST_PROTOCOL)
        replies.flush()


    _, config, names, csv, rrd, spawn, connect = pickle.load(commands)
    plant = cached_plant(config.plant, config.rates)
    failed: str | None = None
    try:
        with contextlib.ExitStack() as outputs:
            observers, recorder = [], None
            if csv is not None:
                try:
                    observers.append(outputs.enter_context(CsvSink(csv, "csv")))
                except WriteFailed as exc:
                    reply("failed", str(exc))
                    raise _Abandon() from None
            if rrd is not None or spawn or connect is not None:
                from ..recording import RecordingError, open_recording

                try:
                    recorder = outputs.enter_context(
                        open_recording(config, rrd=rrd, spawn=spawn, connect=connect, plant=plant, threaded=False, timing=True)
                    )
                except RecordingError as exc:
                    reply("usage", str(exc))
                    raise _Abandon() from None
                observers.append(recorder)
            feed = OutputFeed(config, names, observers, recording=recorder)
            reply("ready")
            while True:
                try:
                    message = pickle.load(commands)
                except EOFError:  # the server vanished without ending the run
                    raise _Abandon() from None
                if message[0] == "rows":
                    if failed is None:
                        try:
                            feed.put(*message[1:])
                        except WriteFailed as exc:
                            failed = str(exc)
                            reply("failed", failed)
                    continue
                _, status_value, text, rows, warning = message
                status = ExitStatus(status_value)
                if failed is not None and status is not ExitStatus.OUTPUT_ERROR:
                    status, text = ExitStatus.OUTPUT_ERROR, failed
                result = feed.finish(status, text, rows, warning)
                if recorder is not None and failed is None:
                    recorder.finish(result)
                break
    except _Abandon:
        return 1
    except WriteFailed as exc:  # as the files were closed
        failed = failed or str(exc)
    reply("done", result.summary, result.events, failed)
    return 0


class _Abandon(Exception):
    """Leave the outputs unpublished (a temporary file is dropped)."""


if __name__ == "__main__":
    sys.exit(child_main(int(sys.argv[1])))

"""The server's rows to its outputs (CSV, Rerun) off the paced thread.

The paced loop hands over copies of each chunk's rows and timing series (one copy per second of
periods); a thread makes them a run's chunks (a :class:`~hover_twin.result.SimResult` per chunk,
with the run's events: scheduled faults, the first saturation, MuJoCo's warning, the exit
status) and calls the run's observers (:class:`~hover_twin.output.CsvSink`, the recording's
:class:`~hover_twin.recording.RecordingSink`), then sends the timing series to the recording. So
formatting CSV text or Arrow batches never holds up a period; the thread only holds the GIL for
short stretches (the server sets a short switch interval).
"""

from __future__ import annotations

import queue
import threading

import numpy as np

from ..core import loop
from ..core.mujoco_c import warning_message
from ..core.status import EventSchedule
from ..metrics import MetricsAccumulator
from ..params import RunConfig
from ..result import COL_SAT_MASK, N_STATE_COLS, ExitStatus, SimResult


PIECE_ROWS = 500  # rows handed to the observers at a time (one second at 500 Hz)


class OutputFeed:
    """Observers of a run fed from a thread. ``recording``: a RecordingSink that also gets the timing series."""

    def __init__(self, config: RunConfig, signal_names: tuple[str, ...], observers, recording=None):
        self.config = config
        self.names = tuple(signal_names)
        self.observers = tuple(observers)
        self.recording = recording
        self.events: list[tuple[float, str]] = []
        self.schedule = EventSchedule(config)
        self.metrics = MetricsAccumulator(config)
        self.sat_seen = False
        self.error: BaseException | None = None  # the first failure of an observer (a WriteFailed, ...)
        self.last: tuple[int, np.ndarray, np.ndarray] | None = None  # the last chunk's rows (for the result)
        self._queue: queue.Queue = queue.Queue(maxsize=8)
        self._thread = threading.Thread(target=self._run, name="hover_twin serve outputs", daemon=True)
        self._thread.start()
        if recording is not None:
            from ..recording.layout import timing_styles

            for entity, style in timing_styles():
                recording.rec.log(entity, style, static=True, strict=True)

    def put(self, k0: int, raw: np.ndarray, q_des: np.ndarray, timing: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        """Rows k0.. (copied here: the lane reuses its table)."""
        if raw.shape[0] == 0:
            return
        item = (k0, raw.copy(), q_des.copy(), tuple(t[: raw.shape[0]].copy() for t in timing))
        self._queue.put(item)

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            try:
                if item is None:
                    return
                if self.error is None:
                    self._chunk(*item)
            except BaseException as exc:  # the paced loop sees it and ends the run: "output error"
                self.error = exc
            finally:
                self._queue.task_done()

    def _chunk(self, k0: int, raw: np.ndarray, q_des: np.ndarray, timing) -> None:
        dt, k1 = self.config.rates.control_dt, k0 + raw.shape[0]
        self.events.extend(self.schedule.due(k1))
        sat = raw[:, COL_SAT_MASK]
        if not self.sat_seen and sat.any():
            self.sat_seen = True
            first = k0 + int(np.argmax(sat != 0))
            self.events.append((first * dt, f"a motor reached V_max = {self.config.actuator.max_voltage:g} V"))
        self.last = (k0, raw, q_des)
        # in pieces: no single call (a native one holds the GIL throughout) keeps the paced loop waiting long
        for a in range(0, raw.shape[0], PIECE_ROWS):
            b = min(a + PIECE_ROWS, raw.shape[0])
            piece = SimResult(
                config=self.config, raw=raw[a:b], controller_signals=self.names, quat_des_wxyz=q_des[a:b], events=self.events,
                first_period=k0 + a,
            )  # fmt: skip
            self.metrics.update(piece)
            piece.summary = self.metrics.result()
            for observer in self.observers:
                observer(piece, k0 + a, k0 + b)
            if self.recording is not None:
                self._send_timing(k0 + a, tuple(t[a:b] for t in timing))

    def _send_timing(self, k0: int, timing) -> None:
        import rerun as rr

        from ..recording.columns import time_column
        from ..recording.layout import TIMING

        lateness, latency, late = timing
        times = time_column(np.arange(k0, k0 + lateness.shape[0]) * self.config.rates.control_dt)
        for key, values in (("lateness", lateness), ("latency", latency), ("late", late)):
            self.recording.rec.send_columns(TIMING[key], indexes=[times], columns=rr.Scalars.columns(scalars=values), strict=True)

    def finish(self, status: ExitStatus, message: str, rows: int, fault: np.ndarray, data) -> SimResult:
        """Wait for the thread (every chunk handed over is out), add the end's events; the run's result
        (its last chunk's rows, the summary over all of them) for the observers' ``finish``."""
        self._queue.put(None)
        self._thread.join()
        dt = self.config.rates.control_dt
        self.events.extend(self.schedule.due(rows))
        if int(fault[0]) == loop.PHYSICS_WARNING:
            self.events.append((rows * dt, f"MuJoCo: {warning_message(data)}"))
        if message:
            self.events.append((rows * dt, f"{status.value}: {message}"))
        if self.last is not None:
            k0, raw, q_des = self.last
        else:
            k0, raw, q_des = 0, np.zeros((0, N_STATE_COLS + len(self.names))), np.zeros((0, 4))
        return SimResult(
            config=self.config,
            raw=raw,
            controller_signals=self.names,
            quat_des_wxyz=q_des,
            status=status,
            message=message,
            events=self.events,
            first_period=k0,
            summary=self.metrics.result(),
        )

"""Sending a run to a recording stream: static content once, the rows column-wise in batches,
events, the exit status and the summary at the end.

Per batch of rows the sink derives every logged signal once (through a :class:`SimResult` of the
batch, so with the same formulas as the result's; the metrics accumulator reuses them), lays the
values out with the compiled loops of :mod:`.fill` in fresh buffers of the batch, and sends all
per-period entities as one Arrow record batch (:mod:`.columns`).

Where the time goes (200 s default run, 100,000 rows x 19 entities, 2-core machine, main thread):
about 45 ms in Rerun building and queueing the chunks, 25 ms deriving the angles and the error
quaternion (numpy), 22 ms the metrics accumulator, 10 ms laying out the buffers, 10 ms the stream
setup, blueprint and static content; closing the file then takes about 20 ms. Rerun encodes and
writes on its own threads (about 0.15-0.2 s of CPU time on the other core). With a compiled loop
that releases the GIL, :func:`threaded_by_default` moves the per-batch work to a worker thread
beside the simulation.
"""

from __future__ import annotations

import math
import queue
import threading
import time
import uuid

import numpy as np
import rerun as rr

from .. import quat
from ..core import loop
from ..metrics import MetricsAccumulator
from ..params import RunConfig
from ..plant import cached_plant
from ..result import COL_CONTROLLER, COL_DISTURBANCE, COL_QUAT, COL_ROTOR_ANGLE, COL_ROTOR_SPEED, COL_VOLTAGE, ExitStatus, SimResult
from ..signals import interrupts_deferred
from . import columns as col
from . import fill
from ..controllers import bias_voltage, signal_groups
from .layout import (
    APPLICATION_ID,
    ATTITUDE,
    AXES,
    controller_entity,
    DESIRED,
    DISTURBANCE,
    ERROR_ANGLE,
    ERROR_EV,
    EVENTS,
    META_SUMMARY,
    ROTOR_SPEED,
    SPIN_DISPLAY_SCALE,
    THRUST_ARROW_M_PER_N,
    VOLTAGE,
    VOLTAGE_REF,
    blueprint,
    series_styles,
)
from .metadata import static_metadata, summary, summary_markdown
from .scene import scene

DEFAULT_BATCH_S = 5.0  # simulated seconds per batch at most
DEFAULT_LATENCY_S = 0.25  # wall seconds between sends at most (live viewers)


def new_recording(config: RunConfig | None = None, *, recording_id: str | uuid.UUID | None = None) -> rr.RecordingStream:
    """A fresh recording stream (not global): application ``hover_twin``, a new recording id per run."""
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id if recording_id is not None else uuid.uuid4())
    if config is not None:
        s = config.scenario
        rec.send_recording_name(f"{s.name} {s.duration:g} s, initial {tuple(s.initial_euler_deg)} deg, seed {config.sensor.seed}")
    return rec


def threaded_by_default() -> bool:
    """Whether :func:`~.transport.open_recording` sends from a worker thread: only when the compiled
    loop of ``simulate`` releases the GIL (``nogil``) while it simulates, so that the sink's work
    runs beside the simulation. With a loop that holds the GIL a worker thread cannot run beside
    it and only adds hand-overs of the GIL: measured slower than sending inline."""
    return bool(loop.run_periods.targetoptions.get("nogil", False))


def _status_level(status: ExitStatus) -> str:
    if status is ExitStatus.COMPLETED:
        return rr.TextLogLevel.INFO
    if status is ExitStatus.INTERRUPTED:
        return rr.TextLogLevel.WARN
    return rr.TextLogLevel.ERROR


def _signal_columns(signals: tuple[str, ...], names: tuple[str, ...]) -> list[int] | None:
    """Raw-table columns of the controller signals ``names``, or None if the controller lacks them."""
    if not all(name in signals for name in names):
        return None
    return [COL_CONTROLLER + signals.index(name) for name in names]


class RecordingSink:
    """Sends a run to a recording stream column-wise, as a chunk observer of ``simulate``.

    ``sink(chunk, k0, k1)`` is called by ``simulate(..., on_chunk=sink)`` after each chunk with a
    result holding the run's rows k0..k1-1 (row k at ``raw[k - first_period]``; a result holding all
    rows from 0 works too). The sink sends the rows [sent, k1) that are new since its last send, one
    chunk per entity, once ``batch_s`` of simulated time are pending or ``latency_s`` of wall time
    have passed (``batch_s=0``: every chunk at once); rows not yet due are copied, so at most one
    batch (plus one chunk) is held. ``finish(result)`` sends the rest, the events, the exit status
    and the summary. Static content (model, styles, configuration) is sent on creation.
    SIGINT/SIGTERM are held while a batch is being sent, so an interrupt never splits one.

    ``threaded=True``: batches are handed (as copies) to a worker thread that derives and sends
    them while the run goes on; ``sent`` then counts the rows handed over, at most two batches
    wait for the worker, :meth:`finish` waits for it, and :meth:`close` stops it (call it before
    the stream is disconnected; :func:`~.transport.open_recording` does).
    """

    def __init__(
        self,
        rec: rr.RecordingStream,
        config: RunConfig,
        *,
        plant=None,
        batch_s: float = DEFAULT_BATCH_S,
        latency_s: float = DEFAULT_LATENCY_S,
        send_blueprint: bool = False,
        threaded: bool = False,
    ):
        self.output_error = None  # set by open_recording: a callable giving the .rrd's WriteFailed, if any
        if plant is None:
            plant = cached_plant(config.plant, config.rates)
        self.rec = rec
        self.config = config
        self.scene = scene(plant)
        self.dt = config.rates.control_dt
        self.batch_rows = max(1, int(round(batch_s / self.dt))) if batch_s > 0 else 1
        self.latency_s = latency_s
        self.max_rows = max(self.batch_rows, int(round(DEFAULT_BATCH_S / self.dt)))  # rows per send at most
        # a recorded run is simulated a batch per chunk, but never less than simulate's second:
        # fewer hand-overs between the simulating thread and the sink's (200 s runs: +62 % -> +46 %)
        self.chunk_periods = min(config.n_periods, max(self.batch_rows, config.rates.periods_per_second))
        self.sent = 0  # run rows [0, sent) are out
        self.buffered_to = 0  # rows [sent, buffered_to) are in ``pending``
        self.pending: list[tuple[int, np.ndarray, np.ndarray]] = []  # (first row, raw rows, quat_des rows)
        self.signals: tuple[str, ...] | None = None
        self.signal_cols: dict = {}
        self._constants: dict = {}  # translation columns of the bodies on joints, by (entity, rows)
        self.metrics = MetricsAccumulator(config)  # the summary metrics, from the rows as they are sent
        self.events_sent = 0
        self.finished = False
        p, a = config.plant, config.actuator
        self.thrust_per_V2 = p.thrust_coef * p.voltage_const**2  # F = b (Kv V)^2
        self.refs = np.array([bias_voltage(config)] + ([a.max_voltage] if math.isfinite(a.max_voltage) else []), dtype=np.float64)
        self._axes = np.array([r.axis for r in self.scene.rotors], dtype=np.float64)  # (4, 3) hinge axes
        self._arrow_per_V2 = THRUST_ARROW_M_PER_N * self.thrust_per_V2  # arrow length = this * V^2
        if send_blueprint:
            rec.send_blueprint(
                blueprint(disturbance=config.disturbance.active, controller=config.controller.name), make_active=False, make_default=True
            )
        for entity, archetype in (*self.scene.static, *series_styles(config), *static_metadata(config)):
            rec.log(entity, archetype, static=True, strict=True)
        self._worker = _Worker() if threaded else None
        self.last_send = time.perf_counter()

    # -- rows -------------------------------------------------------------------------------
    # The observer contract of simulate: each call gets a result holding (at least) the run's rows
    # k0..k1-1, row k at raw[k - first_period]. Rows not yet due are copied into ``pending``.

    def __call__(self, chunk: SimResult, k0: int, k1: int) -> None:
        if self.output_error is not None and self.output_error() is not None:
            raise self.output_error()  # the .rrd cannot be written: the run stops (status "output error")
        self._take(chunk, k0, k1)
        due = self.buffered_to - self.sent >= self.batch_rows or time.perf_counter() - self.last_send >= self.latency_s
        if due:
            self.flush(chunk)
        elif self.pending:  # the run may reuse its table for the next chunk: keep a copy
            k, raw, q_des = self.pending[-1]
            if raw.base is not None or q_des.base is not None:
                self.pending[-1] = (k, raw.copy(), q_des.copy())

    def _take(self, result: SimResult, k0: int, k1: int) -> None:
        first = result.first_period
        k0 = max(k0, first, self.buffered_to)
        k1 = min(k1, first + result.n)
        if k1 <= k0:
            return
        if k0 > self.buffered_to:  # rows the sink never saw (cannot happen with simulate): skip them
            self.flush(None)
            self.sent = self.buffered_to = k0
        if self.signals is None:
            self._set_signals(tuple(result.controller_signals))
        self.pending.append((k0, result.raw[k0 - first : k1 - first], result.quat_des_wxyz[k0 - first : k1 - first]))
        self.buffered_to = k1

    def _set_signals(self, signals: tuple[str, ...]) -> None:
        """The Scalars entities and the raw-table columns they show, once the controller's signals are known."""
        self.signals = signals
        groups_of = {"u": ("u1", "u2", "u3")} | {g.key: g.signals for g in signal_groups(self.config.controller.name)}
        self.signal_cols = {key: _signal_columns(signals, names) for key, names in groups_of.items()}
        groups = [
            (VOLTAGE, list(range(COL_VOLTAGE.start, COL_VOLTAGE.stop))),
            (ROTOR_SPEED, list(range(COL_ROTOR_SPEED.start, COL_ROTOR_SPEED.stop))),
        ]
        groups += [(controller_entity(key), cols) for key, cols in self.signal_cols.items() if cols is not None]
        if self.config.disturbance.active:
            groups.append((DISTURBANCE, list(range(COL_DISTURBANCE.start, COL_DISTURBANCE.stop))))
        self._raw_cols = np.array([c for _, cols in groups for c in cols], dtype=np.int64)
        self._raw_widths = np.array([len(cols) for _, cols in groups], dtype=np.int64)
        # (entity, values per row) in the order fill.scalars writes them
        self._scalar_layout = [(ATTITUDE[axis], 3) for axis in AXES] + [(ERROR_ANGLE, 1), (ERROR_EV, 3)]
        self._scalar_layout += [(entity, len(cols)) for entity, cols in groups]
        self._scalar_width = sum(width for _, width in self._scalar_layout)

    def flush(self, current: SimResult | None = None) -> None:
        """Send every pending row and the new events now (in batches of at most ``max_rows``)."""
        with interrupts_deferred():
            if self.pending:
                # a single piece due at once goes straight from the run's table, without a copy
                # (a worker thread gets copies: the run goes on and may reuse its table)
                if len(self.pending) == 1:
                    k0, raw, q_des = self.pending[0]
                    if self._worker is not None:
                        raw, q_des = raw.copy(), q_des.copy()
                else:
                    k0 = self.pending[0][0]
                    raw = np.concatenate([piece[1] for piece in self.pending])
                    q_des = np.concatenate([piece[2] for piece in self.pending])
                for i in range(0, raw.shape[0], self.max_rows):
                    self._submit(self._send_rows, k0 + i, raw[i : i + self.max_rows], q_des[i : i + self.max_rows])
                    self.sent = k0 + min(i + self.max_rows, raw.shape[0])
                self.pending = []
            if current is not None and len(current.events) > self.events_sent:
                status_prefix = f"{current.status.value}:"
                new = current.events[self.events_sent :]
                level = _status_level(current.status)
                levels = [level if text.startswith(status_prefix) else rr.TextLogLevel.WARN for _, text in new]
                self._submit(self._send_events, new, levels)
                self.events_sent = len(current.events)
        self.last_send = time.perf_counter()

    def _submit(self, fn, *args) -> None:
        if self._worker is None:
            fn(*args)
        else:
            self._worker.submit(fn, *args)

    def wait(self) -> None:
        """Until everything handed to the worker thread is sent (its error raised here); at once without one."""
        if self._worker is not None:
            self._worker.drain()

    def close(self, raise_error: bool = True) -> None:
        """Wait for the worker thread, if any, and stop it (before the stream is disconnected)."""
        if self._worker is not None:
            worker, self._worker = self._worker, None
            worker.stop(raise_error)

    def _send_rows(self, a: int, raw: np.ndarray, q_des: np.ndarray) -> None:
        """Rows a..a+n-1 of the run (``raw`` and ``q_des`` are only read: every array handed to
        Rerun is a new buffer of this batch)."""
        sc, n, f32 = self.scene, raw.shape[0], np.float32
        rows = col.RowBatch(col.time_ns(np.arange(a, a + n) * self.dt))

        # 3D: poses (translation per row too: a Transform3D row replaces the whole transform)
        half = np.empty((n, len(sc.rotors)))
        fill.half_angles(raw, COL_ROTOR_ANGLE.start, 0.5 * SPIN_DISPLAY_SCALE, half)
        quats = np.empty((2, n, 4), dtype=f32)  # frame, desired: xyzw
        spins = np.empty((len(sc.rotors), n, 4), dtype=f32)  # rotor r about its hinge axis: xyzw
        vectors = np.empty((n, 4, 3), dtype=f32)  # thrust arrows
        sin_half, cos_half = np.sin(half), np.cos(half)  # numpy: see fill's docstring
        columns = (COL_QUAT.start, COL_VOLTAGE.start)
        fill.poses(raw, q_des, *columns, sin_half, cos_half, self._axes, self._arrow_per_V2, quats, spins, vectors)
        pivot = self._constant_translation(sc.frame_path, sc.frame_pos, n)
        for path, q in ((sc.frame_path, quats[0]), (DESIRED, quats[1])):
            rows.add(path, col.TRANSLATION, pivot)
            rows.add(path, col.QUATERNION, col.vector_array(q, n))
        for rotor, xyzw in zip(sc.rotors, spins):
            if rotor.rest is not None:  # body pose = rest orientation (x) hinge rotation
                spin = np.column_stack([xyzw[:, 3], xyzw[:, :3]]).astype(float)
                xyzw = np.ascontiguousarray(quat.multiply_array(np.broadcast_to(rotor.rest, spin.shape), spin)[:, [1, 2, 3, 0]], dtype=f32)
            rows.add(rotor.path, col.TRANSLATION, self._constant_translation(rotor.path, rotor.pos, n))
            rows.add(rotor.path, col.QUATERNION, col.vector_array(xyzw, n))
        rows.add(sc.thrust_path, col.VECTORS, col.vector_array(vectors, n, per_row=4))

        # time series, derived through a SimResult of the batch: the same formulas as the result's,
        # and the metrics accumulator reuses them; one buffer holds every entity's values
        batch = SimResult(config=self.config, raw=raw, controller_signals=self.signals, quat_des_wxyz=q_des, first_period=a)
        values = np.empty(n * self._scalar_width)
        euler = (batch.euler_deg, batch.euler_des_deg, batch.euler_meas_deg)
        fill.scalars(raw, *euler, batch.error_angle_deg, batch.error_wxyz, self._raw_cols, self._raw_widths, values)
        at = 0
        for entity, width in self._scalar_layout:
            rows.add(entity, col.SCALARS, col.scalar_array(values[at : at + n * width], n))
            at += n * width
        ends = np.array(sorted({a, a + n - 1}))
        refs = col.RowBatch(col.time_ns(ends * self.dt))
        refs.add(VOLTAGE_REF, col.SCALARS, col.scalar_array(np.tile(self.refs, (len(ends), 1)), len(ends)))
        col.send(self.rec, rows, refs)
        if self.metrics is not None:
            if self.metrics.rows == a:
                self.metrics.update(batch)
            else:  # a gap: the run's own rows will have to do
                self.metrics = None

    def _constant_translation(self, path: str, pos: np.ndarray, n: int):
        key = (path, n)
        column = self._constants.get(key)
        if column is None:
            if len(self._constants) > 64:
                self._constants.clear()
            column = self._constants[key] = col.vector_array(np.array(np.broadcast_to(pos, (n, 3)), dtype=np.float32), n)
        return column

    def _send_events(self, events: list[tuple[float, str]], levels: list[str]) -> None:
        self.rec.send_columns(
            EVENTS,
            indexes=[col.time_column([t for t, _ in events])],
            columns=rr.TextLog.columns(text=[text for _, text in events], level=levels),
            strict=True,
        )

    def finish(self, result: SimResult) -> None:
        """Send the rest (rows of ``result`` not seen yet too), the exit status and the summary. Once."""
        if self.finished:
            return
        self._take(result, 0, result.first_period + result.n)
        self.flush(result)
        with interrupts_deferred():
            self.wait()  # the metrics are complete once every row is out
            t_end = self.sent * self.dt
            if not any(text.startswith(f"{result.status.value}:") for _, text in result.events):
                message = f" ({result.message})" if result.message else ""
                text = f"exit status: {result.status.value}{message} after {t_end:g} s"
                self.rec.send_columns(
                    EVENTS,
                    indexes=[col.time_column([t_end])],
                    columns=rr.TextLog.columns(text=[text], level=[_status_level(result.status)]),
                    strict=True,
                )
            metrics = result.summary  # a streamed run's running summary
            if metrics is None and self.metrics is not None and self.metrics.rows == self.sent:
                metrics = self.metrics.result()  # else computed from the result's rows
            values = summary(result, metrics, rows=self.sent)
            document = rr.TextDocument(summary_markdown(result, values), media_type=rr.MediaType.MARKDOWN)
            self.rec.log(META_SUMMARY, document, static=True, strict=True)
            self.rec.log(META_SUMMARY, rr.AnyValues(**values), static=True, strict=True)
        self.finished = True


def log_result(rec: rr.RecordingStream, result: SimResult, *, plant=None, send_blueprint: bool = True) -> RecordingSink:
    """Log a finished run to ``rec``: static content, every row column-wise, events and summary."""
    sink = RecordingSink(rec, config=result.config, plant=plant, send_blueprint=send_blueprint)
    sink.finish(result)
    return sink


class _Worker:
    """A thread that runs the sink's sends one after the other, in order, off the simulating thread.

    At most ``depth`` batches wait for it (the simulating thread blocks beyond that), so the sink
    still holds a bounded number of rows. An error in a send is raised in the simulating thread at
    its next hand-over or wait, and nothing is sent after it.
    """

    def __init__(self, depth: int = 2):
        self.queue: queue.Queue = queue.Queue(maxsize=depth)
        self.error: BaseException | None = None
        self.failed = False
        self.thread = threading.Thread(target=self._run, name="hover_twin recording", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while True:
            item = self.queue.get()
            try:
                if item is None:
                    return
                if not self.failed:
                    fn, args = item
                    fn(*args)
            except BaseException as exc:  # raised in the simulating thread
                self.error, self.failed = exc, True
            finally:
                self.queue.task_done()

    def _raise(self) -> None:
        if self.error is not None:
            error, self.error = self.error, None
            raise error

    def submit(self, fn, *args) -> None:
        self._raise()
        self.queue.put((fn, args))

    def drain(self) -> None:
        self.queue.join()
        self._raise()

    def stop(self, raise_error: bool = True) -> None:
        self.queue.put(None)
        self.thread.join()
        if raise_error:
            self._raise()

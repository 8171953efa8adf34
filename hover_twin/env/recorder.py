"""One lane's episodes recorded to Rerun, one .rrd per episode, by the run's own sink.

The rows of a chunk (C periods) stay in the lane's table; at each refill and at the end of the
episode they go to the recording sink as a run's chunk would (simulate's observer contract), with
the run's events (scheduled faults, first saturation, MuJoCo warnings, exit status). The first
episode goes to the path given, episode n (from 1) to ``STEM-n.SUFFIX`` beside it.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

from ..core.status import RunLog, physics_warning
from ..params import RunConfig
from ..result import COL_SAT_MASK, ExitStatus, SimResult
from ..stepping import period
from ..stepping.lanes import Lanes


class EpisodeRecorder:
    """Records lane ``lane`` of ``lanes`` (which must keep their rows) to ``rrd``."""

    def __init__(self, lanes: Lanes, lane: int, rrd: Path | str, plant):
        self.lanes, self.lane, self.rrd, self.plant = lanes, lane, Path(rrd), plant
        self.episodes = 0  # episodes begun
        self._stack: contextlib.ExitStack | None = None
        self._sink = None
        self.error: BaseException | None = None  # the first failure (a write that failed, ...); see raise_error

    # A failure never escapes in the middle of an env's step, which would leave its lanes half
    # updated: the recording is dropped (its file is not published), recording stops, and the
    # env raises the error with raise_error() once its step is complete.

    def _failed(self, exc: BaseException) -> None:
        if self.error is None:
            self.error = exc
        stack, self._sink, self._stack = self._stack, None, None
        if stack is not None:
            with contextlib.suppress(BaseException):
                stack.__exit__(type(exc), exc, exc.__traceback__)

    def raise_error(self) -> None:
        """Raise the failure kept since the last call, if any."""
        if self.error is not None:
            error, self.error = self.error, None
            raise error

    def path(self, episode: int) -> Path:
        return self.rrd if episode == 0 else self.rrd.with_name(f"{self.rrd.stem}-{episode}{self.rrd.suffix}")

    def start(self, config: RunConfig) -> None:
        """A new episode of ``config`` (its run), after the lane's reset (:meth:`end` the last one before it)."""
        from ..recording import open_recording

        self.config = config
        stack = contextlib.ExitStack()
        try:
            self._sink = stack.enter_context(open_recording(config, rrd=self.path(self.episodes), plant=self.plant))
        except Exception as exc:
            self.episodes += 1
            self._failed(exc)
            return
        self._stack = stack
        self._log = RunLog(config)
        self.events = self._log.events
        self._recorded = 0
        self.episodes += 1

    def _view(self, k0: int, k1: int, status: ExitStatus = ExitStatus.COMPLETED, message: str = "") -> SimResult:
        lanes, i = self.lanes, self.lane
        return SimResult(
            config=self.config,
            raw=lanes.rows[i, : k1 - k0],
            controller_signals=lanes.signal_names,
            quat_des_wxyz=lanes.q_des[i, : k1 - k0],
            status=status,
            message=message,
            events=self.events,
            first_period=k0,
        )

    def rows(self) -> None:
        """The lane's rows of this chunk so far to the sink (before a refill moves them out)."""
        if self._sink is None:
            return
        lanes, i = self.lanes, self.lane
        k0, k1 = int(lanes.counters[i, period.BASE]), lanes.period(i)
        if k1 <= k0 or k1 <= self._recorded:
            return
        self._log.due(k1)
        self._log.saturation(lanes.rows[i, : k1 - k0, COL_SAT_MASK], k0)
        try:
            self._sink(self._view(k0, k1), k0, k1)
        except Exception as exc:
            self._failed(exc)
            return
        self._recorded = k1

    def end(self, status: ExitStatus, message: str) -> None:
        """The rest of the rows, the events and the exit status; the file is published."""
        if self._sink is None:
            return
        self.rows()
        if self._sink is None:  # the rows failed
            return
        sink, stack = self._sink, self._stack
        lanes, i = self.lanes, self.lane
        k = lanes.period(i)
        self._log.end(status, message, k, physics_warning(lanes.faults[i], lanes.data[i]))
        k0 = min(int(lanes.counters[i, period.BASE]), k)
        try:
            sink.finish(self._view(k0, k, status, message))
        except Exception as exc:
            self._failed(exc)
            return
        self._sink = self._stack = None
        try:
            stack.close()  # the file is published here, or its write fails
        except Exception as exc:
            self._failed(exc)

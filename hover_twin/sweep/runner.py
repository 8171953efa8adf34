"""Running a sweep's runs: batches of one structure on the compiled batched core, progress."""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Sequence

from ..config import ConfigError
from ..params import RunConfig
from .plan import RunSpec
from .rows import result_row
from ..controllers import make_controller
from ..result import N_STATE_COLS


BATCH_MEMORY_BYTES = 1 << 30  # per worker: the batched runner keeps every period of every run of a batch


def runs_per_batch(config: RunConfig) -> int:
    """How many runs of ``config``'s duration fit in one batch's memory budget (ConfigError if none)."""
    signals = len(make_controller(config).signal_names)
    per_run = config.n_periods * (N_STATE_COLS + signals + 8) * 8  # table, controller signals, inputs
    fit = BATCH_MEMORY_BYTES // per_run
    if fit < 1:
        raise ConfigError(
            f"scenario.duration: {config.scenario.duration:g} s per run needs {per_run / 2**30:.1f} GB in the batched runner "
            f"(budget {BATCH_MEMORY_BYTES / 2**30:g} GB per worker); sweep shorter runs, or use hover-twin run for long ones"
        )
    return int(fit)


def _units(specs: Sequence[RunSpec], workers: int, max_batch: int) -> list[list[RunSpec]]:
    """Batches of runs of one structure, about equal, at least ``workers`` of them when possible."""
    from ..core.batch import group_key

    groups: dict[tuple, list[RunSpec]] = {}
    for s in specs:
        groups.setdefault(group_key(s.config), []).append(s)
    units = []
    for members in groups.values():
        parts = max(1, min(len(members), max(math.ceil(len(members) / max_batch), workers)))
        size = math.ceil(len(members) / parts)
        units += [members[i : i + size] for i in range(0, len(members), size)]
    units.sort(key=len, reverse=True)
    return units


def simulate_unit(specs: Sequence[RunSpec], nthread: int = 0, progress: Callable[[int], None] | None = None, stop=None) -> list:
    """The results of one batch of runs, advanced together in ``nthread`` threads (0: one per core);
    ``stop`` (a threading.Event) ends it after the current chunk."""
    from ..core.batch import BatchRun

    n_runs = len(specs)
    report = (lambda periods: progress(periods * n_runs)) if progress is not None else None
    return BatchRun([s.config for s in specs], nthread=nthread).run(report, copy=False, stop=stop)


def unit_rows(specs: Sequence[RunSpec], results: list, vary: tuple = ()) -> list[dict]:
    return [result_row(s, r, vary) for s, r in zip(specs, results)]


def run_unit(specs: Sequence[RunSpec], nthread: int = 0, progress: Callable[[int], None] | None = None, vary: tuple = ()) -> list[dict]:
    """Rows of one batch of runs (a Dask worker's task)."""
    return unit_rows(specs, simulate_unit(specs, nthread, progress), vary)


class Progress:
    """A one-line progress bar on a terminal (stderr), silent otherwise."""

    def __init__(self, total_periods: int, total_runs: int, enabled: bool):
        self.total, self.runs_total, self.enabled = max(1, total_periods), total_runs, enabled
        self.done = 0
        self.runs_done = 0
        self.start = time.perf_counter()
        self.lock = threading.Lock()
        self._last = 0.0

    def add(self, periods: int = 0, runs: int = 0) -> None:
        with self.lock:
            self.done += periods
            self.runs_done += runs
            now = time.perf_counter()
            if self.enabled and (now - self._last > 0.2 or runs):
                self._last = now
                frac = min(1.0, self.done / self.total)
                elapsed = now - self.start
                eta = elapsed / frac - elapsed if frac > 0 else float("nan")
                bar = "#" * int(30 * frac)
                sys.stderr.write(f"\r[{bar:<30}] {100 * frac:5.1f} %  {self.runs_done}/{self.runs_total} runs  ETA {eta:5.0f} s ")
                sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


def execute(
    specs: Sequence[RunSpec],
    *,
    workers: int = 0,
    max_batch: int = 128,
    on_rows: Callable[[list[dict]], None] | None = None,
    progress: Progress | None = None,
    vary: tuple = (),
) -> list[dict]:
    """Run ``specs`` in batches on ``workers`` threads (0: one per core); ``on_rows`` sees the rows
    of every finished batch (to write them out). A KeyboardInterrupt (SIGINT, or SIGTERM turned
    into one by the caller) stops it after the current chunk of periods; the rows reported so far stand.

    The batches are simulated in a helper thread (the compiled batch releases the GIL), so that
    the rows of one batch (metrics from its arrays, in Python) are made while the next simulates.
    """
    threads = workers or os.cpu_count() or 1
    rows: list[dict] = []
    report = (lambda n: progress.add(periods=n)) if progress is not None else None
    units = _units(specs, 1, max_batch)
    stop = threading.Event()
    with ThreadPoolExecutor(1, thread_name_prefix="hover-twin batch") as pool:
        try:
            running = pool.submit(simulate_unit, units[0], threads, report, stop) if units else None
            for i, unit in enumerate(units):
                results = running.result()
                running = pool.submit(simulate_unit, units[i + 1], threads, report, stop) if i + 1 < len(units) else None
                finished = unit_rows(unit, results, vary)
                rows.extend(finished)
                if progress is not None:
                    progress.add(runs=len(finished))
                if on_rows is not None:
                    on_rows(finished)
        except BaseException:
            stop.set()  # the batch in the helper thread ends at its next chunk
            raise
    return rows

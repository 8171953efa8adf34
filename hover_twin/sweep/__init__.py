"""Families of closed-loop runs: plan (:mod:`.plan`), run on the compiled batched core in threads
(:mod:`.runner`), one row per run (:mod:`.rows`), written out and resumed (:mod:`.destination`), summarise
(:mod:`.summary`).

The ``[sweep]`` table of a config file (every key optional)::

    [sweep]
    samples = 1              # plants drawn per initial condition (--samples overrides)
    seed = 0                 # root of the sampling streams
    thrust_coef = 0.0        # relative spreads: factor uniform in [1 - s, 1 + s], 0 <= s < 1
    drag_coef = 0.0
    voltage_const = 0.0
    arm_length = 0.0
    inertia = 0.0            # one factor on all three principal inertias (keeps them physical)
    rotor_inertia = 0.0
    motor_time_constant = 0.0  # relative to plant.motor_time_constant (nominal 0: no lag, no spread)
    noise_seeds = true       # each drawn sample gets its own sensor seed

With ``samples = 1`` every initial condition runs the config's own plant and sensor seed, so a row
equals ``hover-twin run`` with that initial attitude. With ``samples = N > 1`` initial condition i
gets N child streams ``SeedSequence(seed).spawn(n_ic)[i].spawn(N)``; each stream draws, in a fixed
order, one factor per spread key (all keys always drawn: a new spread leaves the others' draws
alone) and then a sensor seed. The scenarios of one initial condition share its plants.

Each run of the plan is run once per controller (``controllers``; default the config's) and per
combination of the ``--vary`` axes (:mod:`.vary`), each varied key a column of the rows.

Rows (:data:`COLUMN_NAMES`): the inputs (run index, scenario, controller, initial angles, sample, sensor seed,
the sampled b, d, Kv, l, inertia, J_r, motor time constant and the resulting Lambda) and the
metrics of ``hover-twin run`` (:mod:`hover_twin.metrics`) plus status and message, ``diverged``
(any status but completed), ``saturated`` (a motor reached V_max), ``tail_max_error_deg`` (max error
angle over the last quarter of the run) and ``converged`` (completed and that below 5 deg).

On a Dask cluster (``scheduler=``, ``hover-twin sweep --scheduler tcp://HOST:PORT``) the same units
run on the workers (:mod:`.dask_runner`) and their rows come back through the same path: the same
rows, bit for bit, the same ``PATH.part`` and ``--resume``.

Output: ``.parquet`` or ``.csv``, one row per run, rewritten atomically to
``PATH.part`` after every finished batch and renamed onto ``PATH`` at the end. An interrupted sweep
leaves ``PATH.part`` with every finished run; ``--resume`` reads ``PATH.part`` (or a finished
``PATH``), checks that it was written by the same plan (``plan_hash``), and runs only the rest.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from ..params import RunConfig
from ..plant import cached_plant
from . import runner
from .runner import BATCH_MEMORY_BYTES, Progress, execute, run_unit, runs_per_batch
from .plan import RunSpec, SweepRequest, initial_conditions, plan, plan_hash, sample_plant
from ..files import OutputError, WriteFailed, check_writable
from .rows import COLUMN_NAMES, csv_bytes, CONVERGED_DEG, TAIL_FRACTION, converged, output_format, part_path, read_rows, result_row, tail_error_deg, write_rows
from ..params import PAPER_ANGLES, PAPER_SCENARIOS
from .settings import ICS_MODES, SPREAD_KEYS, SweepSettings, parse_angles, sweep_settings
from .destination import SweepOutput
from .summary import summarize
from .vary import Axis, parse_vary
from ..files import Writer


@dataclass
class SweepOutcome:
    rows: list[dict]
    planned: int
    resumed: int
    interrupted: bool = False
    wall_s: float = 0.0
    out: Path | None = None
    lost: str = ""  # a Dask sweep cut short: "scheduler lost: ..." or "workers lost: ..."
    output_error: str = ""  # an output could not be written (the sweep stopped; the last good .part stands)
    note: str = ""  # a Dask cluster with workers on another CPU: rows agree with a local sweep to rounding only


def run_sweep(
    request: SweepRequest | RunConfig,
    settings: SweepSettings | None = None,
    *,
    out: Path | str | None = None,
    resume: bool = False,
    workers: int = 0,
    max_batch: int = 128,
    progress: bool = False,
    scheduler: str | None = None,
    **family,
) -> SweepOutcome:
    """Plan, resume, run and write a sweep.

    What it runs: a :class:`SweepRequest`, or its fields: ``run_sweep(base, settings, ics=...,
    angles=..., scenarios=..., controllers=..., vary=...)`` is ``run_sweep(SweepRequest(base,
    settings, ics=..., ...))``.

    A KeyboardInterrupt (SIGINT, or SIGTERM turned into one by the caller) stops it: the outcome
    says ``interrupted`` and ``PATH.part`` holds every finished run. Writes hold signals until the
    file is complete, so an interrupt never costs a finished row. A write that fails stops it too,
    with ``output_error`` set and the last good ``PATH.part`` left for a resume.

    Args:
        request: The family of runs, or the base configuration of one (then ``settings`` and
            ``family`` give the rest of the :class:`SweepRequest`).
        settings: The ``[sweep]`` table (only with a base configuration; default: its defaults).
        out: Where the rows go: a ``.parquet`` or ``.csv`` path, rewritten atomically to
            ``PATH.part`` after every finished batch and renamed onto ``PATH`` at the end; or a
            FIFO, a character device or ``-`` (standard output): CSV rows written as batches finish
            (each batch's rows sorted by run), with no ``.part`` and no resume. None: rows only
            in the outcome.
        resume: Read ``PATH.part`` (or a finished ``PATH``), check that the same plan wrote it
            (its ``plan_hash``) and run only the runs it lacks.
        workers: Threads of the compiled core (0: one per core).
        max_batch: Runs advanced together at most (also bounded by memory: ``BATCH_MEMORY_BYTES``).
        progress: Show a progress bar on standard error.
        scheduler: A Dask scheduler (``tcp://HOST:PORT``): the units run on its workers
            (:mod:`.dask_runner`), each worker in its own threads (``workers`` is not used); the rows
            are the same. A cluster lost mid-sweep ends the sweep like an interrupt, with the
            outcome's ``lost`` set.
        **family: With a base configuration: the other fields of :class:`SweepRequest` (``ics``,
            ``angles``, ``scenarios``, ``controllers``, ``vary``).

    Returns:
        The sweep's outcome (:class:`SweepOutcome`), whose ``rows`` are one dict per run, sorted
        by run index, with the columns of :data:`COLUMN_NAMES` and one per varied key; besides,
        ``planned`` and ``resumed`` run counts, whether it was ``interrupted``, ``wall_s``, and
        ``lost``, ``output_error`` or ``note`` when they apply.

    Raises:
        TypeError: A :class:`SweepRequest` given with settings or family fields besides.
        hover_twin.config.ConfigError: The family cannot be planned (an unknown ``ics`` mode or
            scenario, a controller or varied value the configuration refuses).
        OutputError: ``out`` cannot be written, takes no Parquet or no resume (a pipe or a
            device), holds an interrupted sweep and ``resume`` is not set, or holds a different
            sweep's rows.
        hover_twin.sweep.dask_runner.ClusterRefused: The Dask cluster cannot run the units
            (before any run; nothing written).
    """
    request = _as_request(request, settings, family)
    specs = plan(request)
    output = SweepOutput.open(out, request.vary, resume=resume, plan_hash=specs[0].plan_hash if specs else "", planned=len(specs))
    todo = [s for s in specs if s.index not in output.done_runs]
    if todo:
        max_batch = min(max_batch, runs_per_batch(todo[0].config))
    outcome = SweepOutcome(rows=[], planned=len(specs), resumed=len(output.done), out=output.out)
    bar = Progress(sum(s.config.n_periods for s in todo), len(todo), progress)
    start = time.perf_counter()
    _run_units(todo, outcome, output.add, bar, scheduler=scheduler, workers=workers, max_batch=max_batch, vary=request.vary)
    outcome.wall_s = time.perf_counter() - start
    outcome.output_error = output.finish(interrupted=outcome.interrupted, failed=outcome.output_error)
    outcome.rows = sorted(output.rows, key=lambda r: r["run"])
    return outcome


def _as_request(request: SweepRequest | RunConfig, settings: SweepSettings | None, family: dict) -> SweepRequest:
    """run_sweep's first arguments as one SweepRequest (TypeError for a request with more besides)."""
    if isinstance(request, SweepRequest):
        if settings is not None or family:
            given = ["settings"] * (settings is not None) + sorted(family)
            raise TypeError(f"run_sweep: a SweepRequest holds its settings and family; got {', '.join(given)} besides")
        return request
    return SweepRequest(request, settings, **family)


def _run_units(
    todo: list[RunSpec], outcome: SweepOutcome, on_rows, bar: Progress, *, scheduler: str | None, workers: int, max_batch: int,
    vary: tuple,
) -> None:  # fmt: skip
    """Run ``todo`` here or on a Dask cluster, ``on_rows`` taking every finished batch; an interrupt, a
    lost cluster or a failed write ends it, said in ``outcome`` (the rows handed over so far stand)."""
    cluster = None
    try:
        if todo:
            # a model problem is bad input: report it before any run starts
            cached_plant(todo[0].config.plant, todo[0].config.rates)
            if scheduler is not None:
                from .dask_runner import WorkersLost, connect

                cluster = connect(scheduler)  # ClusterRefused: nothing run, nothing written
                outcome.note = cluster.note
                try:
                    cluster.execute(todo, max_batch=max_batch, on_rows=on_rows, progress=bar, vary=vary)
                except WorkersLost as exc:  # and SchedulerLost: keep what came back
                    outcome.interrupted, outcome.lost = True, f"{exc.status}: {exc}"
            else:
                execute(todo, workers=workers, max_batch=max_batch, on_rows=on_rows, progress=bar, vary=vary)
    except KeyboardInterrupt:
        outcome.interrupted = True
    except WriteFailed as exc:  # the rows of that batch are not in the file: the sweep stops here
        outcome.output_error = str(exc)
    finally:
        bar.close()
        if cluster is not None:
            cluster.close()

"""Families of closed-loop runs: plan (:mod:`.plan`), run on the compiled batched core in threads
(:mod:`.runner`), one row per run (:mod:`.rows`), resume, summarise (:mod:`.summary`).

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

Output: ``.parquet`` or ``.csv``, one row per run, rewritten atomically to
``PATH.part`` after every finished batch and renamed onto ``PATH`` at the end. An interrupted sweep
leaves ``PATH.part`` with every finished run; ``--resume`` reads ``PATH.part`` (or a finished
``PATH``), checks that it was written by the same plan (``plan_hash``), and runs only the rest.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from ..params import RunConfig
from . import runner
from .runner import BATCH_MEMORY_BYTES, Progress, execute, run_unit, runs_per_batch
from .plan import RunSpec, initial_conditions, plan, plan_hash, sample_plant
from .rows import COLUMN_NAMES, CONVERGED_DEG, TAIL_FRACTION, converged, output_format, part_path, read_rows, result_row, tail_error_deg, write_rows
from .settings import ICS_MODES, PAPER_ANGLES, PAPER_SCENARIOS, SPREAD_KEYS, SweepSettings, parse_angles, sweep_settings
from .summary import summarize
from .vary import Axis, parse_vary


@dataclass
class SweepOutcome:
    rows: list[dict]
    planned: int
    resumed: int
    interrupted: bool = False
    wall_s: float = 0.0
    out: Path | None = None


def run_sweep(
    base: RunConfig,
    settings: SweepSettings,
    *,
    ics: str = "diagonal",
    angles: Sequence[float] = PAPER_ANGLES,
    scenarios: Sequence[str] = PAPER_SCENARIOS,
    controllers: Sequence[str] | None = None,
    vary: Sequence[Axis] = (),
    out: Path | None = None,
    resume: bool = False,
    workers: int = 0,
    max_batch: int = 128,
    progress: bool = False,
) -> SweepOutcome:
    """Plan, resume, run and write a sweep.

    A KeyboardInterrupt (SIGINT, or SIGTERM turned into one by the caller) stops it: the outcome
    says ``interrupted`` and ``PATH.part`` holds every finished run. Writes hold signals until the
    file is complete, so an interrupt never costs a finished row.
    """
    from ..output import OutputError, check_writable
    from ..signals import interrupts_deferred

    vary = tuple(vary)
    specs = plan(base, settings, ics=ics, angles=angles, scenarios=scenarios, controllers=controllers, vary=vary)
    hash_ = specs[0].plan_hash if specs else ""
    fmt = output_format(out) if out is not None else None
    done: list[dict] = []
    if out is not None:
        check_writable(out, "--out")
        part = part_path(out)
        if resume:
            source = part if part.exists() else (out if out.exists() else None)
            if source is not None:
                existing = read_rows(source, vary)
                foreign = {r["plan_hash"] for r in existing} - {hash_}
                if foreign:
                    raise OutputError(f"--resume: {source} was written by a different sweep (config, [sweep], --ics, --angles, --scenario, --controller or --vary differ)")
                by_run = {r["run"]: r for r in existing}
                done = [by_run[i] for i in sorted(by_run) if i < len(specs)]
        elif part.exists():
            raise OutputError(f"--out: {part} holds an interrupted sweep: continue it with --resume or delete it")
    done_ids = {r["run"] for r in done}
    todo = [s for s in specs if s.index not in done_ids]
    rows = list(done)

    def on_rows(unit_rows: list[dict]) -> None:
        rows.extend(unit_rows)
        if out is not None:
            with interrupts_deferred():
                write_rows(rows, part_path(out), fmt, vary)

    if todo:
        max_batch = min(max_batch, runs_per_batch(todo[0].config))
    total_periods = sum(s.config.n_periods for s in todo)
    bar = Progress(total_periods, len(todo), progress)
    start = time.perf_counter()
    interrupted = False
    try:
        if todo:
            # a model problem is bad input: report it before any run starts
            from ..simulate import cached_plant

            cached_plant(todo[0].config.plant, todo[0].config.rates)
            execute(todo, workers=workers, max_batch=max_batch, on_rows=on_rows, progress=bar, vary=vary)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
    wall = time.perf_counter() - start
    if out is not None:
        part = part_path(out)
        with interrupts_deferred():
            if rows or not interrupted:
                write_rows(rows, part, fmt, vary)
            if not interrupted:
                os.replace(part, out)
    return SweepOutcome(rows=sorted(rows, key=lambda r: r["run"]), planned=len(specs), resumed=len(done), interrupted=interrupted, wall_s=wall, out=out)

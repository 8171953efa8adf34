"""Families of closed-loop runs: plan, run on the batched runner over worker processes, write one
row per run, resume, summarise.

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

Rows (:data:`COLUMN_NAMES`): the inputs (run index, scenario, initial angles, sample, sensor seed,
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

import dataclasses
import hashlib
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .config import ConfigError, to_toml
from .params import ParameterError, PlantParams, RunConfig, ScenarioParams

SPREAD_KEYS = ("thrust_coef", "drag_coef", "voltage_const", "arm_length", "inertia", "rotor_inertia", "motor_time_constant")
ICS_MODES = ("diagonal", "grid")
PAPER_ANGLES = (5.0, 10.0, 15.0, 20.0, 25.0)
PAPER_SCENARIOS = ("pitch", "roll")


# ---------------------------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class SweepSettings:
    """The ``[sweep]`` table."""

    samples: int = 1
    seed: int = 0
    thrust_coef: float = 0.0
    drag_coef: float = 0.0
    voltage_const: float = 0.0
    arm_length: float = 0.0
    inertia: float = 0.0
    rotor_inertia: float = 0.0
    motor_time_constant: float = 0.0
    noise_seeds: bool = True

    def __post_init__(self):
        for key in ("samples", "seed"):
            v = getattr(self, key)
            low = 1 if key == "samples" else 0
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ParameterError(f"sweep.{key}", f"expected a whole number >= {low}, got {v!r}")
        for key in SPREAD_KEYS:
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not 0 <= v < 1:
                raise ParameterError(f"sweep.{key}", f"expected a relative spread in [0, 1), got {v!r}")
            object.__setattr__(self, key, float(v))
        if not isinstance(self.noise_seeds, bool):
            raise ParameterError("sweep.noise_seeds", f"expected true or false, got {self.noise_seeds!r}")

    @property
    def has_spread(self) -> bool:
        return any(getattr(self, k) for k in SPREAD_KEYS)


def sweep_settings(doc: dict | None, overrides: dict[str, Any] | None = None) -> SweepSettings:
    """The validated ``[sweep]`` table of a parsed TOML document; errors as :class:`ConfigError`."""
    table = (doc or {}).get("sweep", {})
    if not isinstance(table, dict):
        raise ConfigError(f"sweep: expected a table [sweep], got {type(table).__name__}")
    fields = [f.name for f in dataclasses.fields(SweepSettings)]
    for key in table:
        if key not in fields:
            raise ConfigError(f"unknown key sweep.{key}; expected one of {', '.join(sorted(fields))}")
    values = {**table, **(overrides or {})}
    for key in SPREAD_KEYS:
        if key in values and isinstance(values[key], int) and not isinstance(values[key], bool):
            values[key] = float(values[key])
    try:
        return SweepSettings(**values)
    except ParameterError as exc:
        raise ConfigError(str(exc)) from None


def parse_angles(text: str) -> tuple[float, ...]:
    """``START:STOP:STEP`` (inclusive STOP) or ``A,B,C`` in degrees."""
    text = text.strip()
    try:
        if ":" in text:
            parts = [float(p) for p in text.split(":")]
            if len(parts) != 3:
                raise ValueError
            start, stop, step = parts
            if not all(math.isfinite(p) for p in parts) or step <= 0 or stop < start:
                raise ValueError
            count = int(math.floor((stop - start) / step + 1e-9)) + 1
            values = tuple(round(start + i * step, 10) for i in range(count))
        else:
            values = tuple(float(p) for p in text.split(","))
            if not all(math.isfinite(v) for v in values):
                raise ValueError
    except ValueError:
        raise ConfigError(f"--angles: expected START:STOP:STEP (STEP > 0, STOP >= START) or A,B,C in degrees, got {text!r}") from None
    if not values:
        raise ConfigError(f"--angles: no angles in {text!r}")
    return values


# ---------------------------------------------------------------------------------------------- plan


@dataclass(frozen=True)
class RunSpec:
    index: int
    scenario: str
    initial_deg: tuple[float, float, float]
    ic_index: int
    sample: int
    config: RunConfig


def initial_conditions(mode: str, angles: Sequence[float]) -> list[tuple[float, float, float]]:
    if mode == "diagonal":
        return [(a, a, a) for a in angles]
    if mode == "grid":
        return [(r, p, y) for r in angles for p in angles for y in angles]
    raise ConfigError(f"--ics: expected one of {', '.join(ICS_MODES)}, got {mode!r}")


def _scenario(base: ScenarioParams, name: str, initial: tuple[float, float, float]) -> ScenarioParams:
    if name == "custom":
        if base.name != "custom":
            raise ConfigError('--scenario custom: needs scenario.name = "custom" in the config (track_axis, step_deg)')
        return dataclasses.replace(base, initial_euler_deg=initial)
    common = dict(duration=base.duration, amplitude_deg=base.amplitude_deg, frequency=base.frequency)
    return ScenarioParams.preset(name, initial_euler_deg=initial, **common)


def sample_plant(nominal: PlantParams, settings: SweepSettings, rng: np.random.Generator) -> PlantParams:
    """One drawn plant: every spread key draws a factor (in SPREAD_KEYS order), used or not."""
    u = rng.uniform(-1.0, 1.0, size=len(SPREAD_KEYS)).tolist()  # Python floats into the params
    f = {k: 1.0 + getattr(settings, k) * u[i] for i, k in enumerate(SPREAD_KEYS)}
    return dataclasses.replace(
        nominal,
        thrust_coef=nominal.thrust_coef * f["thrust_coef"],
        drag_coef=nominal.drag_coef * f["drag_coef"],
        voltage_const=nominal.voltage_const * f["voltage_const"],
        arm_length=nominal.arm_length * f["arm_length"],
        inertia=tuple(j * f["inertia"] for j in nominal.inertia),
        rotor_inertia=nominal.rotor_inertia * f["rotor_inertia"],
        motor_time_constant=nominal.motor_time_constant * f["motor_time_constant"],
    )


def plan(
    base: RunConfig,
    settings: SweepSettings,
    *,
    ics: str = "diagonal",
    angles: Sequence[float] = PAPER_ANGLES,
    scenarios: Sequence[str] = PAPER_SCENARIOS,
) -> list[RunSpec]:
    """Every run of the sweep, in output order: initial condition, then sample, then scenario."""
    conditions = initial_conditions(ics, angles)
    n = settings.samples
    drawn = n > 1
    streams = np.random.SeedSequence(settings.seed).spawn(len(conditions)) if drawn else []
    specs: list[RunSpec] = []
    try:
        for ic_index, initial in enumerate(conditions):
            children = streams[ic_index].spawn(n) if drawn else [None]
            for sample, child in enumerate(children):
                plant, sensor = base.plant, base.sensor
                if child is not None:
                    rng = np.random.default_rng(child)
                    plant = sample_plant(base.plant, settings, rng)
                    seed = int(rng.integers(0, 2**63 - 1))
                    if settings.noise_seeds:
                        sensor = dataclasses.replace(base.sensor, seed=seed)
                for name in scenarios:
                    config = dataclasses.replace(base, plant=plant, sensor=sensor, scenario=_scenario(base.scenario, name, initial))
                    specs.append(RunSpec(len(specs), name, initial, ic_index, sample, config))
    except ParameterError as exc:
        raise ConfigError(str(exc)) from None
    return specs


def plan_hash(base: RunConfig, settings: SweepSettings, ics: str, angles: Sequence[float], scenarios: Sequence[str]) -> str:
    text = "\n".join([to_toml(base), repr(settings), ics, repr(tuple(float(a) for a in angles)), repr(tuple(scenarios))])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# ---------------------------------------------------------------------------------------------- rows


def _columns():
    import pyarrow as pa

    f64, i64, s, b = pa.float64(), pa.int64(), pa.string(), pa.bool_()
    cols = [
        ("run", i64), ("scenario", s), ("roll0_deg", f64), ("pitch0_deg", f64), ("yaw0_deg", f64),
        ("sample", i64), ("seed", pa.uint64()),
        ("b", f64), ("d", f64), ("Kv", f64), ("l", f64), ("J_x", f64), ("J_y", f64), ("J_z", f64),
        ("J_r", f64), ("motor_tau_s", f64), ("lambda_1", f64), ("lambda_2", f64), ("lambda_3", f64),
        ("status", s), ("message", s), ("diverged", b), ("saturated", b),
        ("max_error_deg", f64), ("rms_error_deg", f64),
        ("max_roll_error_deg", f64), ("max_pitch_error_deg", f64), ("max_yaw_error_deg", f64),
        ("rms_roll_error_deg", f64), ("rms_pitch_error_deg", f64), ("rms_yaw_error_deg", f64),
        ("settling_time_s", f64), ("converged", b), ("tail_max_error_deg", f64), ("min_voltage_V", f64), ("max_voltage_V", f64),
        ("saturated_fraction", f64), ("sat_fraction_1", f64), ("sat_fraction_2", f64),
        ("sat_fraction_3", f64), ("sat_fraction_4", f64), ("duration_s", f64), ("plan_hash", s),
    ]  # fmt: skip
    return pa.schema(cols)


COLUMN_NAMES = (
    "run", "scenario", "roll0_deg", "pitch0_deg", "yaw0_deg", "sample", "seed",
    "b", "d", "Kv", "l", "J_x", "J_y", "J_z", "J_r", "motor_tau_s", "lambda_1", "lambda_2", "lambda_3",
    "status", "message", "diverged", "saturated", "max_error_deg", "rms_error_deg",
    "max_roll_error_deg", "max_pitch_error_deg", "max_yaw_error_deg",
    "rms_roll_error_deg", "rms_pitch_error_deg", "rms_yaw_error_deg",
    "settling_time_s", "converged", "tail_max_error_deg", "min_voltage_V", "max_voltage_V", "saturated_fraction",
    "sat_fraction_1", "sat_fraction_2", "sat_fraction_3", "sat_fraction_4", "duration_s", "plan_hash",
)  # fmt: skip


TAIL_FRACTION = 0.25
CONVERGED_DEG = 5.0


def tail_error_deg(result) -> float:
    """Max error angle over the last quarter of the run (nan if it has no rows)."""
    n = result.n
    tail = result.error_angle_deg[int((1 - TAIL_FRACTION) * n) :] if n else np.empty(0)
    return float(np.max(tail)) if tail.size else float("nan")


def converged(result) -> bool:
    """Completed, and the error angle stayed below CONVERGED_DEG over the last quarter of the run."""
    from .result import ExitStatus

    return result.status is ExitStatus.COMPLETED and result.n > 0 and tail_error_deg(result) < CONVERGED_DEG


def result_row(spec: RunSpec, result, hash_: str) -> dict:
    from .metrics import compute
    from .result import ExitStatus

    m = compute(result)
    c, p = spec.config, spec.config.plant
    lam = c.input_gain_mismatch
    row = {
        "run": spec.index, "scenario": spec.scenario,
        "roll0_deg": spec.initial_deg[0], "pitch0_deg": spec.initial_deg[1], "yaw0_deg": spec.initial_deg[2],
        "sample": spec.sample, "seed": c.sensor.seed,
        "b": p.thrust_coef, "d": p.drag_coef, "Kv": p.voltage_const, "l": p.arm_length,
        "J_x": p.inertia[0], "J_y": p.inertia[1], "J_z": p.inertia[2], "J_r": p.rotor_inertia,
        "motor_tau_s": p.motor_time_constant, "lambda_1": lam[0], "lambda_2": lam[1], "lambda_3": lam[2],
        "status": result.status.value, "message": result.message,
        "diverged": result.status is not ExitStatus.COMPLETED, "saturated": m.saturated_fraction > 0,
        "max_error_deg": m.max_error_deg, "rms_error_deg": m.rms_error_deg,
        "max_roll_error_deg": m.max_axis_error_deg[0], "max_pitch_error_deg": m.max_axis_error_deg[1],
        "max_yaw_error_deg": m.max_axis_error_deg[2],
        "rms_roll_error_deg": m.rms_axis_error_deg[0], "rms_pitch_error_deg": m.rms_axis_error_deg[1],
        "rms_yaw_error_deg": m.rms_axis_error_deg[2],
        "settling_time_s": m.settling_time_s, "converged": converged(result), "tail_max_error_deg": tail_error_deg(result),
        "min_voltage_V": m.min_voltage_V, "max_voltage_V": m.max_voltage_V,
        "saturated_fraction": m.saturated_fraction,
        "sat_fraction_1": m.saturated_fraction_per_motor[0], "sat_fraction_2": m.saturated_fraction_per_motor[1],
        "sat_fraction_3": m.saturated_fraction_per_motor[2], "sat_fraction_4": m.saturated_fraction_per_motor[3],
        "duration_s": m.duration_s, "plan_hash": hash_,
    }  # fmt: skip
    return row


def output_format(path: Path) -> str:
    """"parquet" or "csv", from the name (a PATH.part has the format of PATH)."""
    path = Path(path)
    if path.suffix == ".part":
        path = path.with_suffix("")
    suffix = path.suffix.lower()
    if suffix not in (".parquet", ".csv"):
        from .output import OutputError

        raise OutputError(f"--out: expected a .parquet or .csv path, got {path}")
    return suffix[1:]


def part_path(path: Path) -> Path:
    path = Path(path)
    return path.with_name(path.name + ".part")


def write_rows(rows: list[dict], path: Path, fmt: str) -> None:
    """All rows, sorted by run, to ``path`` atomically (temporary name, then rename)."""
    import pyarrow as pa

    from .output import atomic_path

    table = pa.Table.from_pylist(sorted(rows, key=lambda r: r["run"]), schema=_columns())
    with atomic_path(path) as tmp:
        if fmt == "parquet":
            import pyarrow.parquet as pq

            pq.write_table(table, tmp)
        else:
            import pyarrow.csv as pcsv

            pcsv.write_csv(table, tmp)


def read_rows(path: Path) -> list[dict]:
    """Rows of a finished or partial output file (both are complete files: written atomically)."""
    from .output import OutputError

    fmt = output_format(path)
    schema = _columns()
    try:
        if fmt == "parquet":
            import pyarrow.parquet as pq

            table = pq.read_table(path)
        else:
            import pyarrow.csv as pcsv

            opts = pcsv.ConvertOptions(column_types={f.name: f.type for f in schema}, strings_can_be_null=False)
            table = pcsv.read_csv(path, convert_options=opts)
    except Exception as exc:  # pyarrow raises ArrowInvalid, OSError, ...
        raise OutputError(f"--resume: cannot read {path}: {str(exc).splitlines()[0]}") from None
    missing = [n for n in COLUMN_NAMES if n not in table.column_names]
    if missing:
        raise OutputError(f"--resume: {path} is not a sweep output (missing columns {', '.join(missing[:3])})")
    rows = table.select(list(COLUMN_NAMES)).to_pylist()
    for r in rows:  # CSV reads nan as null
        for k, v in r.items():
            if v is None and schema.field(k).type == "double":
                r[k] = float("nan")
            elif v is None and k == "message":
                r[k] = ""
    return rows


# ---------------------------------------------------------------------------------------------- execution


BATCH_MEMORY_BYTES = 1 << 30  # per worker: the batched runner keeps every period of every run of a batch


def runs_per_batch(config: RunConfig) -> int:
    """How many runs of ``config``'s duration fit in one batch's memory budget (ConfigError if none)."""
    from .result import N_STATE_COLS

    per_run = config.n_periods * (N_STATE_COLS + 16 + 8) * 8  # table, controller signals, inputs
    fit = BATCH_MEMORY_BYTES // per_run
    if fit < 1:
        raise ConfigError(
            f"scenario.duration: {config.scenario.duration:g} s per run needs {per_run / 2**30:.1f} GB in the batched runner "
            f"(budget {BATCH_MEMORY_BYTES / 2**30:g} GB per worker); sweep shorter runs, or use hover-twin run for long ones"
        )
    return int(fit)


def _units(specs: Sequence[RunSpec], workers: int, max_batch: int) -> list[list[RunSpec]]:
    """Batches of runs of one structure, about equal, at least ``workers`` of them when possible."""
    from .core.batch import group_key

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


def run_unit(specs: Sequence[RunSpec], hash_: str, nthread: int = 0, progress: Callable[[int], None] | None = None) -> list[dict]:
    """Rows of one batch of runs, advanced together in ``nthread`` threads (0: one per core)."""
    from .core.batch import BatchRun

    n_runs = len(specs)
    report = (lambda periods: progress(periods * n_runs)) if progress is not None else None
    results = BatchRun([s.config for s in specs], nthread=nthread).run(report, copy=False)
    return [result_row(s, r, hash_) for s, r in zip(specs, results)]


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
    hash_: str,
    *,
    workers: int = 0,
    max_batch: int = 128,
    on_rows: Callable[[list[dict]], None] | None = None,
    progress: Progress | None = None,
) -> list[dict]:
    """Run ``specs`` in batches on ``workers`` threads (0: one per core); ``on_rows`` sees the rows
    of every finished batch (to write them out). A KeyboardInterrupt (SIGINT, or SIGTERM turned
    into one by the caller) stops it after the current chunk of periods; the rows reported so far stand.
    """
    threads = workers or os.cpu_count() or 1
    rows: list[dict] = []
    report = (lambda n: progress.add(periods=n)) if progress is not None else None
    for unit in _units(specs, 1, max_batch):
        unit_rows = run_unit(unit, hash_, threads, report)
        rows.extend(unit_rows)
        if progress is not None:
            progress.add(runs=len(unit_rows))
        if on_rows is not None:
            on_rows(unit_rows)
    return rows


# ---------------------------------------------------------------------------------------------- summary


def _pct(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) if values.size else float("nan")


def summarize(rows: Sequence[dict]) -> str:
    """Worst case, percentiles, counts of diverged/faulted and saturated runs."""
    if not rows:
        return "no runs"
    n = len(rows)
    status_counts: dict[str, int] = {}
    for r in rows:
        status_counts[r["status"]] = status_counts.get(r["status"], 0) + 1
    diverged = sum(r["diverged"] for r in rows)
    not_converged = sum(not r["converged"] for r in rows)
    saturated = sum(r["saturated"] for r in rows)
    ok = [r for r in rows if not r["diverged"]]
    lines = [
        f"runs: {n} ({', '.join(f'{v} {k}' for k, v in sorted(status_counts.items()))})",
        f"diverged or faulted: {diverged}; not converged (error >= {CONVERGED_DEG:g} deg over the last quarter): {not_converged}; "
        f"with a motor at V_max: {saturated}",
    ]
    for key, label, unit in (
        ("max_error_deg", "max error angle, t >= 4 s", "deg"),
        ("rms_error_deg", "RMS error angle, t >= 10 s", "deg"),
        ("max_yaw_error_deg", "max |yaw| error, t >= 4 s", "deg"),
        ("settling_time_s", "settling time (error < 2 deg)", "s"),
        ("max_voltage_V", "max voltage", "V"),
    ):
        vals = np.array([r[key] for r in ok], dtype=float)
        never = int(np.isnan(vals).sum())
        vals = vals[~np.isnan(vals)]
        extra = f"; {never} never settled" if key == "settling_time_s" and never else ""
        if vals.size:
            lines.append(
                f"{label}: p50 {_pct(vals, 50):.3f}, p90 {_pct(vals, 90):.3f}, p99 {_pct(vals, 99):.3f}, max {vals.max():.3f} {unit}{extra}"
            )
    rated = [r for r in ok if not math.isnan(r["max_error_deg"])]
    if rated:
        worst = max(rated, key=lambda r: r["max_error_deg"])
        lines.append(
            f"worst case: run {worst['run']} ({worst['scenario']}, initial ({worst['roll0_deg']:g}, {worst['pitch0_deg']:g}, "
            f"{worst['yaw0_deg']:g}) deg, sample {worst['sample']}): max error {worst['max_error_deg']:.3f} deg"
        )
    bad = [r for r in rows if r["diverged"]]
    for r in bad[:5]:
        lines.append(f"  run {r['run']} {r['status']}: {r['message']}")
    if len(bad) > 5:
        lines.append(f"  ... and {len(bad) - 5} more")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------- sweep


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
    from .output import OutputError, check_writable
    from .signals import interrupts_deferred

    specs = plan(base, settings, ics=ics, angles=angles, scenarios=scenarios)
    hash_ = plan_hash(base, settings, ics, angles, scenarios)
    fmt = output_format(out) if out is not None else None
    done: list[dict] = []
    if out is not None:
        check_writable(out, "--out")
        part = part_path(out)
        if resume:
            source = part if part.exists() else (out if out.exists() else None)
            if source is not None:
                existing = read_rows(source)
                foreign = {r["plan_hash"] for r in existing} - {hash_}
                if foreign:
                    raise OutputError(f"--resume: {source} was written by a different sweep (config, [sweep], --ics, --angles or --scenario differ)")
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
                write_rows(rows, part_path(out), fmt)

    if todo:
        max_batch = min(max_batch, runs_per_batch(todo[0].config))
    total_periods = sum(s.config.n_periods for s in todo)
    bar = Progress(total_periods, len(todo), progress)
    start = time.perf_counter()
    interrupted = False
    try:
        if todo:
            # a model problem is bad input: report it before any worker starts
            from .simulate import cached_plant

            cached_plant(todo[0].config.plant, todo[0].config.rates)
            execute(todo, hash_, workers=workers, max_batch=max_batch, on_rows=on_rows, progress=bar)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
    wall = time.perf_counter() - start
    if out is not None:
        part = part_path(out)
        with interrupts_deferred():
            if rows or not interrupted:
                write_rows(rows, part, fmt)
            if not interrupted:
                os.replace(part, out)
    return SweepOutcome(rows=sorted(rows, key=lambda r: r["run"]), planned=len(specs), resumed=len(done), interrupted=interrupted, wall_s=wall, out=out)


# ---------------------------------------------------------------------------------------------- benchmark


def bare_rate(steps: int = 100_000) -> float:
    """Python loop of single mj_step calls on the default compiled model (scripts/bench.py's bare)."""
    import mujoco

    from .simulate import cached_plant, initial_quat

    config = RunConfig()
    model = cached_plant(config.plant, config.rates).model
    data = mujoco.MjData(model)
    data.qpos[:4] = initial_quat(config)
    data.ctrl[:4] = 100.0
    if model.nu > 4:
        data.ctrl[4:] = 10.0
    step = mujoco.mj_step
    t0 = time.perf_counter()
    for _ in range(steps):
        step(model, data)
    return steps / (time.perf_counter() - t0)


def _bare_worker(steps: int) -> float:
    return bare_rate(steps)


def parallel_bare_rate(cores: int, steps: int = 200_000) -> float:
    """Sum of the bare rates of ``cores`` processes stepping at the same time (the machine's ceiling
    as it is now, with whatever else runs on it)."""
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    with ctx.Pool(cores) as pool:
        return float(sum(pool.map(_bare_worker, [steps] * cores)))


def measure_sweep_ratio(repeats: int = 3, workers: int = 0) -> dict:
    """The paper grid (125 initial conditions x pitch, roll x 20 s) against the bare ceiling.

    ``ratio`` = sweep wall time / (physics steps / (cores x bare rate of one core)), the bare rate
    being a Python loop of single mj_step calls on the default model, measured alone before and
    after each sweep (scripts/bench.py's definition). ``ratio_parallel_bare`` divides by the rate of
    ``cores`` bare loops running at the same time instead, which is what the cores deliver when
    all of them are busy (and when other people's processes share the machine). Medians of
    ``repeats``; ``ratio_best`` is the best sweep against the median ceiling.
    """
    cores = workers or os.cpu_count() or 1
    base = RunConfig()
    specs = plan(base, SweepSettings(), ics="grid", angles=PAPER_ANGLES, scenarios=PAPER_SCENARIOS)
    steps = sum(s.config.n_periods * s.config.rates.substeps for s in specs)
    walls, bares, parallel = [], [], []
    rows: list[dict] = []
    for _ in range(repeats):
        bares.append(bare_rate(200_000))
        parallel.append(parallel_bare_rate(cores))
        t0 = time.perf_counter()
        rows = execute(specs, "bench", workers=cores)
        walls.append(time.perf_counter() - t0)
        bares.append(bare_rate(200_000))
    wall = float(np.median(walls))
    bare = float(np.median(bares))
    bare_s = steps / (cores * bare)
    par_s = steps / float(np.median(parallel))
    return {
        "grid_runs": len(specs),
        "completed": sum(not r["diverged"] for r in rows),
        "cores": cores,
        "physics_steps": steps,
        "bare_steps_per_s_per_core": round(bare),
        "parallel_bare_steps_per_s": round(float(np.median(parallel))),
        "wall_s": round(wall, 3),
        "bare_s": round(bare_s, 3),
        "ratio": round(wall / bare_s, 3),
        "ratio_best": round(min(walls) / bare_s, 3),
        "ratio_parallel_bare": round(wall / par_s, 3),
        "repeats": repeats,
    }

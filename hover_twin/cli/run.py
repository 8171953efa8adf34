"""``hover-twin run``: one closed-loop run, its summary, and its CSV and Rerun outputs."""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ..config import ConfigError, load_config
from ..metrics import compute
from ..files import WriteFailed, Writer, check_writable
from ..run_csv import CSV_COLUMNS, CsvSink, csv_table
from .. import controllers
from ..params import IDEAL_OVERRIDES, SCENARIOS, RunConfig
from ..result import ExitStatus, SimResult
from ..signals import terminate_as_interrupt
from .common import EXIT_FAULT, UsageError, exit_code, add_config, finite_float, one_line, whole_number


def register(sub) -> None:
    run = sub.add_parser("run", help="one closed-loop run; prints a summary of the tracking metrics")
    add_config(run)
    run.add_argument("--controller", choices=controllers.NAMES, help=f"{controllers.choices_help()}; overrides [controller] name")
    run.add_argument("--scenario", choices=SCENARIOS, help="pitch (default), roll, pitch-experiment, roll-experiment, custom, square, file")
    run.add_argument(
        "--reference",
        type=Path,
        metavar="PATH",
        help="track a recorded reference: a QUARC folder (its desired angles) or a CSV of time_s, roll/pitch/yaw_des_deg "
        "(scenario file; the run lasts as long as the reference unless --duration says less)",
    )
    run.add_argument("--initial-euler", nargs=3, type=finite_float, metavar=("R", "P", "Y"), help="initial roll pitch yaw, deg")
    run.add_argument("--duration", type=finite_float, metavar="S", help="simulated time, s")
    run.add_argument("--seed", type=whole_number(0), metavar="N", help="seed of the measurement noise")
    run.add_argument("--ideal", action="store_true", help="no quantisation, no noise, V_max = inf, J_r = 0, no lag, no tilt limit")
    run.add_argument("--csv", metavar="PATH", help="write one row per control period (a file, a pipe, a device, or - for standard output)")
    run.add_argument("--model", type=Path, metavar="FILE.xml", help="MJCF of the test bed (default: the packaged models/hover.xml)")
    run.add_argument("--rrd", type=Path, metavar="PATH", help="write a Rerun recording of the run (.rrd)")
    run.add_argument(
        "--quarc-out",
        type=Path,
        metavar="DIR",
        help="write the run as a rig's QUARC log (sample_data_*.mat: Quanser's motor names, yaw sign, encoder grid); needs [sensor] noise = 0",
    )
    run.add_argument(
        "--band",
        type=int,
        metavar="N",
        help="with --csv: also run N twins drawn from the [fit] table of --config (identify --out) and add their 95 %% band "
        "(columns roll/pitch/yaw_p2_5_deg, _p97_5_deg)",
    )
    run.add_argument("--spawn", action="store_true", help="open a Rerun viewer and stream the run to it live")
    run.add_argument(
        "--connect",
        nargs="?",
        const="",
        metavar="URL",
        help="stream the run to a running Rerun viewer or gRPC server (default rerun+http://127.0.0.1:9876/proxy; a bare port means 127.0.0.1)",
    )

    run.set_defaults(func=cmd_run)


def config_from_args(args: argparse.Namespace) -> RunConfig:
    overrides: dict[str, dict[str, Any]] = {}
    if getattr(args, "reference", None) is not None:
        if args.scenario not in (None, "file"):
            raise UsageError(f"--reference: a recorded reference is scenario file, not {args.scenario!r}")
        overrides.setdefault("scenario", {}).update(name="file", reference=str(args.reference))
    elif args.scenario is not None:
        overrides.setdefault("scenario", {})["name"] = args.scenario
    if args.initial_euler is not None:
        overrides.setdefault("scenario", {})["initial_euler_deg"] = tuple(args.initial_euler)
    if args.duration is not None:
        overrides.setdefault("scenario", {})["duration"] = args.duration
    if args.seed is not None:
        overrides.setdefault("sensor", {})["seed"] = args.seed
    if getattr(args, "controller", None) is not None:
        overrides.setdefault("controller", {})["name"] = args.controller
    if args.ideal:  # before validation: an ideal run has no tilt limit to check the start against
        for table, fields in IDEAL_OVERRIDES.items():
            overrides.setdefault(table, {}).update(fields)
    return load_config(args.config, overrides)


def _after(value: float, text: str, start_s: float) -> str:
    return text if math.isfinite(value) else f"- (the run ends before {start_s:g} s)"


def format_summary(result: SimResult, controller: str | None = None) -> str:
    """The summary a run prints; ``controller``: its label, if not the config's controller (a served run's client)."""
    m = compute(result)
    c = result.config
    roll, pitch, yaw = c.scenario.initial_euler_deg
    realtime = m.duration_s / result.wall_time_s if result.wall_time_s > 0 else float("inf")
    rows = [
        ("scenario", f"{c.scenario.name}, {c.scenario.duration:g} s, initial ({roll:g}, {pitch:g}, {yaw:g}) deg, seed {c.sensor.seed}"),
        ("controller", controller if controller is not None else controllers.label(c)),
        ("status", result.status.value + (f" ({result.message})" if result.message else "")),
        ("max error angle, t >= 4 s", _after(m.max_error_deg, f"{m.max_error_deg:.3f} deg", 4)),
        ("RMS error angle, t >= 10 s", _after(m.rms_error_deg, f"{m.rms_error_deg:.3f} deg", 10)),
        ("max |roll|, |pitch|, |yaw| error, t >= 4 s", _after(m.max_error_deg, " / ".join(f"{v:.3f}" for v in m.max_axis_error_deg) + " deg", 4)),
        ("settling time (error < 2 deg)", f"{m.settling_time_s:.2f} s" if math.isfinite(m.settling_time_s) else "- (not within 2 deg to the end)"),
        ("voltage min / max", f"{m.min_voltage_V:.2f} / {m.max_voltage_V:.2f} V"),
        ("periods with a motor at V_max", f"{100 * m.saturated_fraction:.2f} %"),
        ("simulated / wall time", f"{m.duration_s:g} s / {result.wall_time_s:.2f} s ({realtime:.3g}x real time)"),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def cmd_run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    _print_start_note(config)
    if args.band is not None:
        return _run_band(args, config)
    csv_target = check_writable(args.csv, "--csv") if args.csv is not None else None
    recording = args.rrd is not None or args.spawn or args.connect is not None
    rrd_target = check_writable(args.rrd, "--rrd") if args.rrd is not None else None
    if args.quarc_out is not None:
        _check_quarc_out(args.quarc_out, config)
    if args.connect is not None:
        from ..recording import RecordingError, check_reachable, grpc_url

        try:  # a bad URL or no server is bad input: report it before running
            args.connect = grpc_url(args.connect)
            check_reachable(args.connect)
        except RecordingError as exc:
            raise UsageError(one_line(exc)) from None
    from ..plant import DEFAULT_MODEL
    from ..plant import cached_plant
    from ..core.simulation import simulate

    model_path = args.model if args.model is not None else DEFAULT_MODEL
    plant = cached_plant(config.plant, config.rates, model_path)  # a model problem is bad input: before running
    result = None
    # SIGTERM ends the run like SIGINT from before the first output file exists
    with terminate_as_interrupt(), _output_failure() as failure, contextlib.ExitStack() as outputs:
        observers = []
        if args.csv is not None:
            observers.append(outputs.enter_context(CsvSink(csv_target)))
        recorder = None
        if recording:  # rerun is imported only for a recording (it takes half a second)
            from ..recording import RecordingError, open_recording

            try:
                recorder = outputs.enter_context(open_recording(config, rrd=rrd_target, spawn=args.spawn, connect=args.connect, plant=plant))
            except RecordingError as exc:
                raise UsageError(one_line(exc)) from None
            observers.append(recorder)
        result = simulate(config, plant=plant, on_chunk=observers, chunk_periods=recorder.chunk_periods if recorder is not None else None)
        if recorder is not None:
            recorder.finish(result)  # the rest of the rows, the events, the summary
        if args.quarc_out is not None:
            from ..logs.quarc import rig_log, write_quarc

            write_quarc(args.quarc_out, rig_log(result), "--quarc-out")
    if result is None:  # an output failed before the run had a result (its first write): nothing to summarise
        print(f"hover-twin: error: {one_line(failure.error)}", file=sys.stderr)
        return EXIT_FAULT
    if failure.error is not None and result.status is not ExitStatus.OUTPUT_ERROR:  # failed as the file was closed
        result.status, result.message = ExitStatus.OUTPUT_ERROR, str(failure.error)
    # with the CSV on standard output the summary goes to standard error
    summary_stream = sys.stderr if csv_target is not None and csv_target.stdout else sys.stdout
    print(format_summary(result), file=summary_stream)
    return exit_code(result.status, result.message)


def _print_start_note(config: RunConfig) -> None:
    """A recorded reference that does not start at 0 s is run from its first sample: said, not silent."""
    from ..reference import start_note

    note = start_note(config.scenario)
    if note is not None:
        print(f"hover-twin: {note}", file=sys.stderr)


def _check_quarc_out(folder: Path, config: RunConfig) -> None:
    """--quarc-out: a folder (new, or one whose QUARC files are replaced) of a noise-free run, before running."""
    from ..logs.quarc import rig_log_problem

    problem = rig_log_problem(config)
    if problem is not None:
        raise UsageError(f"--quarc-out: {problem}")
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"--quarc-out: {folder} is not a folder")
    check_writable(folder / "sample_data_roll.mat" if folder.is_dir() else folder, "--quarc-out")


class _output_failure(contextlib.AbstractContextManager):
    """Holds a WriteFailed raised while the outputs are closed (after the run), so that the
    summary still appears and the exit code says so."""

    def __init__(self):
        self.error: WriteFailed | None = None

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None and issubclass(exc_type, WriteFailed):
            self.error = exc
            return True
        return False


def _run_band(args: argparse.Namespace, config: RunConfig) -> int:
    """``run --band N --csv OUT``: the nominal run and N drawn twins in one batch, the CSV with the band's columns."""
    from ..band import BandError, band, band_table, check_members, require_fit, BAND_COLUMNS
    from ..fit_table import read_fit

    if args.csv is None or args.rrd is not None or args.spawn or args.connect is not None or args.model is not None:
        raise UsageError("--band: writes a CSV (--csv PATH) and nothing else (no --rrd, --spawn, --connect, --model)")
    try:
        check_members(args.band, "--band")
        fit = require_fit(read_fit(args.config), f"--config {args.config}" if args.config is not None else "the default twin (no --config)", "--band")
    except (BandError, ConfigError) as exc:
        raise UsageError(one_line(exc)) from None
    target = check_writable(args.csv, "--csv")
    with terminate_as_interrupt():
        try:
            nominal, b = band(config, fit, args.band)
        except BandError as exc:
            raise UsageError(one_line(exc)) from None
        table = np.column_stack([csv_table(nominal), band_table(b)])
        text = io.StringIO()
        text.write(",".join(CSV_COLUMNS + BAND_COLUMNS) + "\n")
        np.savetxt(text, table, delimiter=",", fmt="%.10g")
        writer = Writer(target)
        try:
            writer.write(text.getvalue())
        except BaseException:
            writer.abort()
            raise
        writer.commit()
    summary_stream = sys.stderr if target.stdout else sys.stdout
    print(format_summary(nominal), file=summary_stream)
    print(
        f"band: {b.members} twins from {args.config}"
        + (f", {b.faulted} faulted before the end" if b.faulted else "")
        + "; median width roll / pitch / yaw "
        + " / ".join(f"{v:.3f}" for v in b.median_width())
        + " deg",
        file=summary_stream,
    )
    return exit_code(nominal.status, nominal.message)

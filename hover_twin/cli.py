"""The ``hover-twin`` command.

Exit codes: 0 done, 2 bad input (one line on stderr), 3 the run diverged or faulted,
130 interrupted (SIGINT/SIGTERM; what was simulated is still written).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
from pathlib import Path
from typing import Any, Sequence

from . import __version__
from .cli_common import EXIT_FAULT, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, finite_float, raise_terminate, whole_number
from .config import ConfigError, load_config
from .metrics import compute
from .output import CsvSink, OutputError, check_writable
from .params import IDEAL_OVERRIDES, SCENARIOS, RunConfig
from .plant import ModelError
from .result import ExitStatus, SimResult



class UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own prints usage over several lines
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="hover-twin", description="Digital twin of the Quanser 3 DOF Hover with the paper's controller.")
    parser.add_argument("--version", action="version", version=f"hover-twin {__version__}")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)

    run = sub.add_parser("run", help="one closed-loop run; prints a summary of the tracking metrics")
    run.add_argument("--config", type=Path, metavar="FILE.toml", help="configuration file (every key optional)")
    run.add_argument("--scenario", choices=SCENARIOS, help="pitch (default), roll, pitch-experiment, roll-experiment, custom")
    run.add_argument("--initial-euler", nargs=3, type=finite_float, metavar=("R", "P", "Y"), help="initial roll pitch yaw, deg")
    run.add_argument("--duration", type=finite_float, metavar="S", help="simulated time, s")
    run.add_argument("--seed", type=whole_number(0), metavar="N", help="seed of the measurement noise")
    run.add_argument("--ideal", action="store_true", help="no quantisation, no noise, V_max = inf, J_r = 0, no lag, no tilt limit")
    run.add_argument("--csv", type=Path, metavar="PATH", help="write one row per control period")
    run.add_argument("--model", type=Path, metavar="FILE.xml", help="MJCF of the test bed (default: the packaged models/hover.xml)")
    run.add_argument("--rrd", type=Path, metavar="PATH", help="write a Rerun recording of the run (.rrd)")
    run.add_argument("--spawn", action="store_true", help="open a Rerun viewer and stream the run to it live")
    run.add_argument(
        "--connect",
        nargs="?",
        const="",
        metavar="URL",
        help="stream the run to a running Rerun viewer or gRPC server (default rerun+http://127.0.0.1:9876/proxy; a bare port means 127.0.0.1)",
    )

    view = sub.add_parser("view", help="open a Rerun recording (.rrd) in the viewer")
    view.add_argument("path", type=Path, metavar="PATH", help="a recording written by run --rrd")
    from .sweep_cli import register

    register(sub)
    return parser


def config_from_args(args: argparse.Namespace) -> RunConfig:
    overrides: dict[str, dict[str, Any]] = {}
    if args.scenario is not None:
        overrides.setdefault("scenario", {})["name"] = args.scenario
    if args.initial_euler is not None:
        overrides.setdefault("scenario", {})["initial_euler_deg"] = tuple(args.initial_euler)
    if args.duration is not None:
        overrides.setdefault("scenario", {})["duration"] = args.duration
    if args.seed is not None:
        overrides.setdefault("sensor", {})["seed"] = args.seed
    if args.ideal:  # before validation: an ideal run has no tilt limit to check the start against
        for table, fields in IDEAL_OVERRIDES.items():
            overrides.setdefault(table, {}).update(fields)
    return load_config(args.config, overrides)


def format_summary(result: SimResult) -> str:
    m = compute(result)
    c = result.config
    roll, pitch, yaw = c.scenario.initial_euler_deg
    realtime = m.duration_s / result.wall_time_s if result.wall_time_s > 0 else float("inf")
    rows = [
        ("scenario", f"{c.scenario.name}, {c.scenario.duration:g} s, initial ({roll:g}, {pitch:g}, {yaw:g}) deg, seed {c.sensor.seed}"),
        ("status", result.status.value + (f" ({result.message})" if result.message else "")),
        ("max error angle, t >= 4 s", f"{m.max_error_deg:.3f} deg"),
        ("RMS error angle, t >= 10 s", f"{m.rms_error_deg:.3f} deg"),
        ("max |roll|, |pitch|, |yaw| error, t >= 4 s", " / ".join(f"{v:.3f}" for v in m.max_axis_error_deg) + " deg"),
        ("settling time (error < 2 deg)", f"{m.settling_time_s:.2f} s"),
        ("voltage min / max", f"{m.min_voltage_V:.2f} / {m.max_voltage_V:.2f} V"),
        ("periods with a motor at V_max", f"{100 * m.saturated_fraction:.2f} %"),
        ("simulated / wall time", f"{m.duration_s:g} s / {result.wall_time_s:.2f} s ({realtime:.0f}x real time)"),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def cmd_run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    if args.csv is not None:
        check_writable(args.csv, "--csv")
    recording = args.rrd is not None or args.spawn or args.connect is not None
    if args.rrd is not None:
        check_writable(args.rrd, "--rrd")
    if args.connect is not None:
        from .rerun_log import RecordingError, check_reachable, grpc_url

        try:  # a bad URL or no server is bad input: report it before running
            args.connect = grpc_url(args.connect)
            check_reachable(args.connect)
        except RecordingError as exc:
            raise UsageError(str(exc)) from None
    from .plant import DEFAULT_MODEL
    from .simulate import cached_plant, simulate

    model_path = args.model if args.model is not None else DEFAULT_MODEL
    plant = cached_plant(config.plant, config.rates, model_path)  # a model problem is bad input: before running
    # SIGTERM ends the run like SIGINT from before the first output file exists
    previous = signal.signal(signal.SIGTERM, raise_terminate)
    try:
        with contextlib.ExitStack() as outputs:
            observers = []
            if args.csv is not None:
                observers.append(outputs.enter_context(CsvSink(args.csv)))
            recorder = None
            if recording:  # rerun is imported only for a recording (it takes half a second)
                from .rerun_log import RecordingError, open_recording

                try:
                    recorder = outputs.enter_context(open_recording(config, rrd=args.rrd, spawn=args.spawn, connect=args.connect, plant=plant))
                except RecordingError as exc:
                    raise UsageError(str(exc)) from None
                observers.append(recorder)
            result = simulate(config, plant=plant, on_chunk=observers)
            if recorder is not None:
                recorder.finish(result)  # the rest of the rows, the events, the summary
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(format_summary(result))
    if result.status is ExitStatus.INTERRUPTED:
        return EXIT_INTERRUPTED
    return EXIT_OK if result.status.ok else EXIT_FAULT


def cmd_view(args: argparse.Namespace) -> int:
    from .rerun_log import RecordingError, view

    try:
        return view(args.path)
    except RecordingError as exc:
        raise UsageError(str(exc)) from None


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            args = parser.parse_args(["run", *(argv if argv is not None else sys.argv[1:])])
        return args.func(args) if hasattr(args, "func") else {"run": cmd_run, "view": cmd_view}[args.command](args)
    except (UsageError, ConfigError, OutputError, ModelError) as exc:
        print(f"hover-twin: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("hover-twin: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except MemoryError:
        print("hover-twin: error: out of memory (a shorter --duration or fewer runs at once)", file=sys.stderr)
        return EXIT_FAULT
    except BrokenPipeError:  # output piped into e.g. head: not an error of the run
        sys.stdout = open(os.devnull, "w")
        return EXIT_OK


def entry_point() -> None:
    sys.exit(main())

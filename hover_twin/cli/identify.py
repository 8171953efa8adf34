"""``hover-twin identify``: fit the plant to a recorded run; print the estimates, write a [plant] TOML."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..config import load_config
from ..output import atomic_path, check_writable
from ..signals import interrupts_deferred, terminate_as_interrupt
from .common import EXIT_FAULT, EXIT_OK, UsageError, add_config, positive_float


def register(sub) -> None:
    p = sub.add_parser(
        "identify",
        help="fit the plant (default thrust_coef, drag_coef) to a log of time, voltages and measured angles",
        description=(
            "Multiple shooting: the logged voltages are replayed through the twin's model over windows, each from its "
            "own fitted start state, and the plant keys are fitted to the measured angles (scipy least_squares). "
            "Reads only time_s, V1..V4, roll_meas_deg, pitch_meas_deg, yaw_meas_deg."
        ),
    )
    p.add_argument(
        "log",
        type=Path,
        metavar="LOG.csv",
        help="CSV with a header row: time_s, V1..V4, roll/pitch/yaw_meas_deg (more columns are ignored)",
    )
    add_config(
        p, "base configuration: the plant keys not fitted, the sensor, the rates, the estimates of Lambda (every key optional)"
    )
    p.add_argument(
        "--fit",
        metavar="KEY,...",
        help="plant keys to fit (default thrust_coef,drag_coef; also inertia, rotor_inertia, motor_time_constant)",
    )
    p.add_argument(
        "--out", type=Path, metavar="FITTED.toml", help="write the fitted [plant] table (every key) for hover-twin run --config"
    )
    p.add_argument("--rrd", type=Path, metavar="PATH", help="write a Rerun recording of measured and re-simulated angles (.rrd)")
    p.add_argument("--window", type=positive_float, metavar="S", help="window length of the final fit, s (default 2)")
    p.set_defaults(func=cmd_identify)


def cmd_identify(args: argparse.Namespace) -> int:
    from ..identify import (
        MIN_WINDOW_S,
        WINDOW_S,
        FitError,
        FitKeyError,
        LogError,
        format_report,
        identify,
        parse_keys,
        plant_toml,
    )
    from ..identify.report import check_round_trip

    config = load_config(args.config)
    try:
        keys = parse_keys(args.fit)
    except FitKeyError as exc:
        raise UsageError(str(exc)) from None
    if args.out is not None:
        check_writable(args.out, "--out")
    if args.rrd is not None:
        check_writable(args.rrd, "--rrd")
    window = args.window if args.window is not None else WINDOW_S
    if window < MIN_WINDOW_S:
        raise UsageError(
            f"--window: expected at least {MIN_WINDOW_S:g} s (six start numbers per window are fitted), got {window:g}"
        )
    with terminate_as_interrupt():
        try:
            ident = identify(args.log, config, keys, window_s=window)
        except LogError as exc:
            raise UsageError(str(exc)) from None
        except FitError as exc:
            print(f"hover-twin: error: {args.log.name}: {exc}", file=sys.stderr)
            return EXIT_FAULT
        report = format_report(ident)
        toml_text = plant_toml(ident)
        check_round_trip(toml_text, ident)
        with interrupts_deferred():  # an interrupt from here on waits until both files are written
            if args.out is not None:
                with atomic_path(args.out, "--out") as tmp:
                    tmp.write_text(toml_text)
            if args.rrd is not None:
                from ..identify.overlay import write_overlay

                write_overlay(ident, args.rrd, report)
    print(report)
    print()
    if args.out is not None:
        print(f"wrote {args.out} ([plant] table; hover-twin run --config {args.out})")
    else:
        print(toml_text, end="")
    if args.rrd is not None:
        print(f"wrote {args.rrd}")
    return EXIT_OK

"""``hover-twin identify``: fit the plant to a recorded run; print the estimates, write a [plant] TOML."""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

from ..files import atomic_path, check_distinct, check_writable
from .. import controllers
from ..signals import interrupts_deferred, terminate_as_interrupt
from .common import EXIT_FAULT, EXIT_OK, UsageError, add_config, config_for_log, one_line, positive_float


def register(sub) -> None:
    p = sub.add_parser(
        "identify",
        help="fit the plant to a log: the twin's CSV or a real rig's QUARC folder",
        description=(
            "open-loop (default for a CSV): multiple shooting, the logged voltages are replayed through the twin's model "
            "over windows, each from its own fitted start state, and the plant keys are fitted to the measured angles. "
            "closed-loop (default for a QUARC folder): the rig's controller runs the twin on the log's references from its "
            "first attitude, and the keys are fitted to the rig's angles. Both by scipy least_squares, with 95 % intervals. "
            "Reads only time, V1..V4, the measured (and for closed loop the desired) angles."
        ),
    )
    p.add_argument(
        "log",
        type=Path,
        metavar="LOG",
        nargs="+",
        help="a CSV with a header row: time_s, V1..V4, roll/pitch/yaw_meas_deg (and _des_deg), or a QUARC folder; "
        "several logs of one rig are fitted together (closed loop)",
    )
    add_config(
        p, "base configuration: the plant keys not fitted, the sensor, the rates, the estimates of Lambda (every key optional)"
    )
    p.add_argument(
        "--fit",
        metavar="KEY,...",
        help="plant keys to fit, or 'auto': the key set whose fit on some parts of the log predicts the held-out part best "
        "(blocked cross-validation, closed loop; the default for a QUARC folder); for a CSV the default is thrust_coef,drag_coef; "
        "keys: thrust_coef, drag_coef, inertia, rotor_inertia, motor_time_constant, joint_friction, joint_damping, com_offset, "
        "thrust_linear_V, thrust_deadzone_V, joint_breakaway, stribeck_speed, thrust_gain, motor_slew_V_s (docs/rig-physics.md)",
    )
    p.add_argument("--method", choices=("open-loop", "closed-loop"), help="open-loop for a CSV, closed-loop for a QUARC folder by default")
    p.add_argument("--controller", choices=controllers.NAMES, help=f"closed loop: the controller the rig ran (default {controllers.RIG_DEFAULT}, or [controller] name)")
    p.add_argument("--until", type=positive_float, metavar="S", help="fit only the log's first S seconds (compare --from S then judges the rest)")
    p.add_argument(
        "--out", type=Path, metavar="FITTED.toml", help="write the fitted [plant] table (every key) for hover-twin run --config"
    )
    p.add_argument("--rrd", type=Path, metavar="PATH", help="write a Rerun recording of measured and re-simulated angles (.rrd)")
    p.add_argument("--json", type=Path, metavar="PATH", help="write every figure of the report as JSON (estimates, intervals, the selection table)")
    p.add_argument(
        "--suggest",
        type=Path,
        metavar="OUT.csv",
        help="also work out the safe reference (square waves and steps) whose run would shrink the intervals most, "
        "write it as a reference CSV (for run --reference) and print today's and the predicted intervals",
    )
    p.add_argument("--window", type=positive_float, metavar="S", help="window length of the final fit, s (default 2)")
    p.set_defaults(func=cmd_identify)


def cmd_identify(args: argparse.Namespace) -> int:
    from ..identify import (
        AUTO,
        MIN_WINDOW_S,
        WINDOW_S,
        FitError,
        FitKeyError,
        LogError,
        format_report,
        identify_plant,
        default_keys,
        default_method,
        parse_keys,
        read_log,
    )
    from ..identify.record import fitted_toml
    from ..identify.identification import check_round_trip

    try:
        log, *others = (read_log(path) for path in args.log)
    except LogError as exc:
        raise UsageError(one_line(exc)) from None
    if args.until is not None and args.until > log.n * log.dt + 1e-9:  # as compare --from: past the end is an error
        raise UsageError(f"--until: {args.until:g} s is past the log's end ({log.n * log.dt:g} s)")
    config, names_controller = config_for_log(args.config, log)
    method = args.method or default_method(log)
    if method == "closed-loop" and (args.controller or not names_controller):
        config = dataclasses.replace(config, controller=dataclasses.replace(config.controller, name=args.controller or controllers.RIG_DEFAULT))
    auto = args.fit == AUTO if args.fit is not None else method == "closed-loop" and log.source == "quarc" and not others
    if auto and others:
        raise UsageError("--fit auto: the keys are chosen by cross-validation on one log; name them to fit several")
    if auto and method != "closed-loop":
        raise UsageError("--fit auto: the keys are chosen by closed-loop prediction: use --method closed-loop or name the keys")
    if auto and args.fit is None and log.desired_deg is not None:
        from ..identify.selection import parts

        if len(parts(log.head(args.until) if args.until else log)) < 2:  # nothing to hold out: the rig's keys, said
            print(
                "hover-twin: note: the log's references switch fewer than twice: no part to hold out for --fit auto; "
                f"fitting the rig's keys ({', '.join(default_keys(log))})",
                file=sys.stderr,
            )
            auto = False
    try:
        keys = AUTO if auto else parse_keys(args.fit, default_keys(log))
    except FitKeyError as exc:
        raise UsageError(one_line(exc)) from None
    if args.rrd is not None and others:
        raise UsageError("--rrd: the recording shows one log; fit several without it")
    if others and method != "closed-loop":
        raise UsageError("LOG: several logs are fitted together in closed loop only (--method closed-loop)")
    outputs = ((args.out, "--out"), (args.rrd, "--rrd"), (args.json, "--json"), (args.suggest, "--suggest"))
    for path, flag in outputs:
        if path is not None:
            check_writable(path, flag)
    check_distinct(*outputs)
    window = args.window if args.window is not None else WINDOW_S
    if window < MIN_WINDOW_S:
        raise UsageError(
            f"--window: expected at least {MIN_WINDOW_S:g} s (six start numbers per window are fitted), got {window:g}"
        )
    if method == "closed-loop" and log.desired_deg is not None:
        from ..compare.comparison import controller_warning, replay_config

        warning = controller_warning(replay_config(config, log), log)
        if warning is not None:  # the fit would bend the plant to make up for the wrong controller
            print(f"hover-twin: {warning}", file=sys.stderr)
    with terminate_as_interrupt():
        try:
            # a key the log leaves open is dropped and listed: the [fit] table's undetermined, drawn from its prior by a band
            ident = identify_plant(
                log, config, keys, method=method, window_s=window, fit_s=args.until or math.inf, also=tuple(others),
                undetermined="drop", progress=progress_bar() if auto else None,
            )
        except LogError as exc:
            raise UsageError(one_line(exc)) from None
        except FitError as exc:
            print(f"hover-twin: error: {log.path.name}: {exc}", file=sys.stderr)
            return EXIT_FAULT
        report = format_report(ident)
        if ident.undetermined:
            report += (
                f"\nnot determined by the log (left at the base config's values; a band draws them from their prior ranges): "
                f"{', '.join(ident.undetermined)}"
            )
        toml_text = fitted_toml(ident)
        check_round_trip(toml_text, ident)
        suggestion = None
        if args.suggest is not None:
            from ..identify.design import format_suggestion, suggest

            try:
                suggestion = suggest(ident)
            except LogError as exc:
                raise UsageError(f"--suggest: {exc}") from None
            report += "\n\n" + format_suggestion(suggestion, args.suggest)
        with interrupts_deferred():  # an interrupt from here on waits until both files are written
            if args.out is not None:
                with atomic_path(args.out, "--out") as tmp:
                    tmp.write_text(toml_text)
            if suggestion is not None:
                from ..identify.design import write_reference

                write_reference(suggestion, args.suggest)
            if args.rrd is not None:
                from ..identify.overlay import write_overlay

                write_overlay(ident, args.rrd, report)
            if args.json is not None:
                from ..identify import report_dict
                from ..jsonfile import write_json

                write_json(args.json, report_dict(ident), "--json")
    print(report)
    print()
    if args.out is not None:
        print(f"wrote {args.out} ([plant] and [fit] tables; hover-twin run --config {args.out})")
    else:
        print(toml_text, end="")
    for path in (args.rrd, args.json):
        if path is not None:
            print(f"wrote {path}")
    if args.suggest is not None:
        print(f"wrote {args.suggest} (reference for hover-twin run --reference, or a QUARC model's signal source)")
    return EXIT_OK


def progress_bar(stream=None):
    """A one-line progress bar on stderr while the selection fits (only on a terminal: a log file gets none)."""
    stream = stream if stream is not None else sys.stderr
    if not stream.isatty():
        return None
    start = time.perf_counter()

    def show(done: int, total: int, label: str) -> None:
        width = 30
        filled = int(width * done / max(total, 1))
        end = "\n" if label == "done" else ""
        stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} fits, {time.perf_counter() - start:4.0f} s  {label[:50]:<50}{end}")
        stream.flush()

    return show

"""``hover-twin compare``: the twin against a recorded log, in closed loop and open loop; it reports, it does not judge."""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

from .. import controllers
from ..signals import interrupts_deferred, terminate_as_interrupt
from .common import EXIT_FAULT, EXIT_OK, UsageError, add_config, config_for_log, finite_float, one_line, whole_number


def _horizons(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated seconds, got {text!r}") from None
    if not values or any(not (v > 0 and v < 1e6) for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated seconds > 0, got {text!r}")
    return values


def register(sub) -> None:
    p = sub.add_parser(
        "compare",
        help="the twin against a recorded log: closed-loop replay of its references, open-loop prediction from its voltages",
        description=(
            f"Replays the log's references in closed loop with the controller the rig ran ({controllers.RIG_DEFAULT} by default) from "
            "the log's first attitude and reports per axis the RMS and max difference of the twin's encoder angles to the "
            "rig's, over the whole log and from --from on; the error of open-loop predictions of the angles from the logged "
            "voltages over several horizons; and the twin's controller fed the logged angles against the logged voltages."
        ),
    )
    p.add_argument("log", type=Path, metavar="LOG", help="a QUARC folder (the seven sample_data_*.mat files) or a CSV with time_s, V1..V4, roll/pitch/yaw_meas_deg and _des_deg")
    add_config(p, "the twin to compare (e.g. identify's FITTED.toml; every key optional; a QUARC log has no noise unless [sensor] noise says)")
    p.add_argument("--controller", choices=controllers.NAMES, help=f"the controller the rig ran (default: {controllers.RIG_DEFAULT}, or [controller] name of --config)")
    p.add_argument("--from", dest="from_s", type=finite_float, default=0.0, metavar="S", help="also report from S s on (a held-out part)")
    p.add_argument("--horizons", type=_horizons, default=None, metavar="S,...", help="open-loop prediction horizons, s (default 0.1,0.5,2)")
    p.add_argument("--out", type=Path, metavar="REPORT.md", help="write the report (and the figure beside it, REPORT.png)")
    p.add_argument("--figure", type=Path, metavar="PATH.png", help="write the figure here (rig against twin, angles and voltages)")
    p.add_argument("--rrd", type=Path, metavar="PATH", help="write a Rerun recording of rig and twin (.rrd)")
    p.add_argument(
        "--band",
        type=int,
        nargs="?",
        const=64,
        metavar="N",
        help="also replay N twins (default 64) drawn from the [fit] table of --config (identify --out): the 95 %% band, "
        "its median width and the share of the rig's samples inside it, per axis and part",
    )
    p.add_argument("--seed", type=whole_number(0), default=0, metavar="N", help="seed of the band's draws (default 0)")
    p.add_argument("--json", type=Path, metavar="PATH", help="write every figure of the report as JSON")
    p.set_defaults(func=cmd_compare)


def cmd_compare(args: argparse.Namespace) -> int:
    from ..compare import DEFAULT_HORIZONS_S, compare_log
    from ..compare.markdown import format_report, summary_lines
    from ..files import check_distinct, check_figure_format, check_writable, write_text
    from ..logs import LogError, read_log

    try:
        log = read_log(args.log)
    except LogError as exc:
        raise UsageError(one_line(exc)) from None
    config, file_sets_controller = config_for_log(args.config, log)
    controller = args.controller or (None if file_sets_controller else controllers.RIG_DEFAULT)
    if args.from_s < 0:
        raise UsageError(f"--from: expected a time >= 0 s, got {args.from_s:g}")
    if args.from_s >= log.n * log.dt:
        raise UsageError(f"--from: {args.from_s:g} s is past the log's end ({log.n * log.dt:g} s)")
    fit = None
    if args.band is not None:
        from ..band import BandError, check_members, require_fit
        from ..config import ConfigError
        from ..fit_table import read_fit

        try:
            check_members(args.band, "--band")
            fit = require_fit(read_fit(args.config), f"--config {args.config}" if args.config is not None else "the default twin (no --config)", "--band")
        except (BandError, ConfigError) as exc:
            raise UsageError(one_line(exc)) from None
    figure = args.figure
    if figure is None and args.out is not None and importlib.util.find_spec("matplotlib") is not None:
        figure = args.out.with_suffix(".png")
    if args.figure is not None and importlib.util.find_spec("matplotlib") is None:
        raise UsageError("--figure: needs matplotlib (pip install 'hover-twin[report]')")
    outputs = ((args.out, "--out"), (figure, "--figure"), (args.rrd, "--rrd"), (args.json, "--json"))
    for path, flag in outputs:
        if path is not None:
            check_writable(path, flag)
    check_distinct(*outputs)
    if figure is not None:  # before anything is written: --out would be replaced, then the figure refused
        check_figure_format(figure, "--figure" if args.figure is not None else "--out")
    from ..identify.log import check_sampling
    from ..compare.prediction import window_periods

    horizons = args.horizons or DEFAULT_HORIZONS_S
    try:
        check_sampling(log, config, 0.0)
        for horizon in args.horizons or ():  # as --from: a horizon past the log's end is an error, not a "-" in the report
            lead, length = window_periods(horizon, config.rates)
            if log.n - lead < length:
                raise UsageError(
                    f"--horizons: {horizon:g} s is longer than the log after its {lead * log.dt:g} s lead-in "
                    f"({(log.n - lead) * log.dt:g} s)"
                )
        with terminate_as_interrupt():
            result = compare_log(log, config, controller=controller, from_s=args.from_s, horizons_s=horizons)
            banded = None
            if fit is not None:
                from ..band import BandError
                from ..compare.coverage import compare_band

                try:
                    banded = compare_band(result, fit, args.band, args.seed)
                except BandError as exc:
                    raise UsageError(one_line(exc)) from None
    except LogError as exc:
        raise UsageError(one_line(exc)) from None
    twin = result.twin
    if not twin.status.ok:  # rows the twin never reached would compare as zero difference
        print(
            f"hover-twin: error: the twin's replay ended early ({twin.status.value} at {twin.n * log.dt:g} s of the log's "
            f"{log.n * log.dt:g} s{': ' + twin.message if twin.message else ''}); nothing compared",
            file=sys.stderr,
        )
        return EXIT_FAULT
    from ..compare.comparison import CONTROLLER_MISMATCH_V

    if result.controller_rms_V().max() > CONTROLLER_MISMATCH_V:
        from ..compare.comparison import controller_warning

        print(f"hover-twin: {controller_warning(result.config, log)}", file=sys.stderr)
    label = str(args.config) if args.config is not None else "the default twin"
    report = format_report(result, label)
    if banded is not None:
        from ..compare.coverage import format_band

        report += format_band(banded)
    if figure is not None and args.out is not None:
        report += f"\n![rig against twin]({figure.name})\n"
    with interrupts_deferred():  # the outputs of a finished comparison are written whole
        if args.out is not None:
            write_text(args.out, report, "--out")
        if figure is not None:
            from ..compare.figure import write_figure

            write_figure(result, figure, "--figure" if args.figure is not None else "--out", band=banded.band if banded is not None else None)
        if args.rrd is not None:
            from ..compare.overlay import write_overlay

            write_overlay(result, args.rrd, report, band=banded.band if banded is not None else None)
        if args.json is not None:
            from ..compare.json_report import report_dict
            from ..jsonfile import write_json

            write_json(args.json, report_dict(result, banded), "--json")
    print("\n".join(summary_lines(result)))
    if banded is not None:
        from ..compare.coverage import band_summary_lines

        print("\n".join(band_summary_lines(banded)))
    for path in (args.out, figure, args.rrd, args.json):
        if path is not None:
            print(f"wrote {path}")
    if args.out is None:
        print()
        print(report, end="")
    return EXIT_OK

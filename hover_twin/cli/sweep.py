"""``hover-twin sweep``: a family of closed-loop runs, one output row per run.

Exit codes as for ``run``: 0 done (runs that diverged or faulted are rows of the output, not an
error of the command), 2 bad input (one line on stderr; with ``--scheduler`` also a scheduler that
cannot be reached, one without workers, or a worker with other versions), 3 the Dask cluster lost
mid-sweep (``hover-twin: scheduler lost: ...`` or ``workers lost: ...``; every finished run is kept
in ``PATH.part``), 130 interrupted (SIGINT/SIGTERM: every finished run is kept in ``PATH.part``;
``--resume`` continues, with or without ``--scheduler``).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from .. import controllers
from ..params import PAPER_ANGLES, PAPER_SCENARIOS, SCENARIOS
from ..files import OutputError
from ..signals import terminate_as_interrupt
from .common import EXIT_FAULT, EXIT_INTERRUPTED, EXIT_OK, UsageError, add_config, one_line, positive_float, whole_number
from ..files import Target


def register(subparsers) -> None:
    sw = subparsers.add_parser("sweep", help="a family of closed-loop runs, one output row per run")
    add_config(sw, "configuration file; its [sweep] table sets the sampling")
    sw.add_argument("--ics", choices=("diagonal", "grid"), default="diagonal", help="roll = pitch = yaw (default) or every combination")
    paper = f"{PAPER_ANGLES[0]:g}:{PAPER_ANGLES[-1]:g}:{PAPER_ANGLES[1] - PAPER_ANGLES[0]:g}"  # the paper's family
    sw.add_argument("--angles", default=paper, metavar="START:STOP:STEP", help=f"initial angles in deg (default {paper}), or A,B,C")
    sw.add_argument("--scenario", nargs="+", action="extend", choices=SCENARIOS, help=f"one or more, or repeated; default {' and '.join(PAPER_SCENARIOS)}")
    sw.add_argument("--controller", nargs="+", action="extend", choices=controllers.NAMES, help=f"one or more, or repeated: every run once per controller (default: the config's, {controllers.DEFAULT})")
    sw.add_argument("--vary", action="append", metavar="KEY=VALUES", help="repeatable: any config key as an axis, e.g. faults.sensor_delay_periods=0,2,5 or 'disturbance.torque_body=[[0,0,0],[0.1,0,0]]'")
    sw.add_argument("--samples", type=whole_number(1), metavar="N", help="plants drawn per initial condition (overrides sweep.samples)")
    sw.add_argument("--duration", type=positive_float, metavar="S", help="simulated time per run, s")
    sw.add_argument("--out", metavar="PATH", help="output table, .parquet or .csv (a pipe, a device or - take CSV)")
    sw.add_argument("--resume", action="store_true", help="continue PATH.part (or PATH) without redoing its runs")
    sw.add_argument("--workers", type=whole_number(0), default=0, metavar="N", help="threads of the compiled batched core (default 0: one per core; with --scheduler each worker's --nthreads)")
    sw.add_argument("--batch-size", type=whole_number(1), default=128, metavar="N", help="runs advanced together per batch (default 128)")
    sw.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help="run the batches on this Dask cluster (dask scheduler; dask worker tcp://HOST:PORT --nthreads N), "
        "each worker in its own --nthreads; needs pip install 'hover-twin[distributed]'",
    )
    sw.set_defaults(func=cmd_sweep)


def load_config_and_doc(args) -> tuple[Any, dict]:
    from ..config import build_config, read_toml

    doc = read_toml(args.config) if args.config is not None else {}
    overrides: dict[str, dict[str, Any]] = {}
    if getattr(args, "duration", None) is not None:
        overrides.setdefault("scenario", {})["duration"] = args.duration
    return build_config(doc, overrides), doc


def cmd_sweep(args: argparse.Namespace) -> int:
    from ..sweep import SweepRequest, parse_vary, part_path, parse_angles, run_sweep, summarize, sweep_settings

    config, doc = load_config_and_doc(args)
    settings = sweep_settings(doc, {"samples": args.samples} if args.samples is not None else None)
    angles = parse_angles(args.angles)
    vary = tuple(parse_vary(text) for text in args.vary or ())
    if len({a.key for a in vary}) != len(vary):
        from ..config import ConfigError

        raise ConfigError("--vary: each key at most once")
    scenarios = tuple(dict.fromkeys(args.scenario)) if args.scenario else PAPER_SCENARIOS
    controllers = tuple(dict.fromkeys(args.controller)) if args.controller else None
    request = SweepRequest(config, settings, ics=args.ics, angles=angles, scenarios=scenarios, controllers=controllers, vary=vary)
    if args.resume and args.out is None:
        raise OutputError("--resume: needs --out PATH")
    if args.scheduler is not None:
        from ..sweep.dask_runner import quiet_logs

        quiet_logs()  # distributed's own log lines (reconnecting, closing) would bury the one-line messages below
    with terminate_as_interrupt():
        try:
            outcome = run_sweep(
                request,
                out=args.out,
                resume=args.resume,
                workers=args.workers,
                max_batch=args.batch_size,
                progress=sys.stderr.isatty(),
                scheduler=args.scheduler,
            )
        except Exception as exc:
            if args.scheduler is not None:
                from ..sweep.dask_runner import ClusterRefused

                if isinstance(exc, ClusterRefused):  # unreachable, no worker, other versions: one line, exit 2
                    raise UsageError(one_line(exc)) from None
            raise
    head = f"sweep: {len(outcome.rows)} of {outcome.planned} runs"
    if outcome.resumed:
        head += f" ({outcome.resumed} from the earlier output)"
    head += f", {outcome.wall_s:.1f} s"
    text = sys.stderr if args.out == "-" else sys.stdout  # the rows have standard output
    print(head, file=text)
    print(summarize(outcome.rows), file=text)
    if outcome.note:
        print(f"hover-twin: note: {outcome.note}", file=sys.stderr)
    if outcome.output_error:
        print(f"hover-twin: error: {one_line(outcome.output_error, 'out')}", file=sys.stderr)
        return EXIT_FAULT
    if outcome.interrupted:
        kept = args.out is not None and not Target(args.out, "--out").streamed
        where = f"; {len(outcome.rows)} finished runs kept in {part_path(args.out)} (continue with --resume)" if kept else ""
        print(f"hover-twin: {outcome.lost or 'interrupted'}{where}", file=sys.stderr)
        return EXIT_FAULT if outcome.lost else EXIT_INTERRUPTED
    if args.out is not None:
        print(f"wrote {args.out}", file=text)
    return EXIT_OK

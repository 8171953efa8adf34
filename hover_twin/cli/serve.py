"""``hover-twin serve``: the twin in place of the rig, in real time, its I/O over UDP."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ..config import load_config
from ..files import check_writable
from ..result import ExitStatus
from .common import EXIT_FAULT, UsageError, exit_code, add_config, one_line, positive_float, whole_number
from ..files import WriteFailed, write_text


def register(sub) -> None:
    serve = sub.add_parser("serve", help="the twin in place of the rig, in real time: encoder counts out, motor voltages in, over UDP")
    add_config(serve)
    serve.add_argument(
        "--bind", default="127.0.0.1:18920", metavar="HOST:PORT",
        help="address to listen on (default 127.0.0.1:18920; 0.0.0.0:18920 for other machines; port 0: any free one)",
    )  # fmt: skip
    serve.add_argument("--duration", type=positive_float, metavar="S", help="simulated (= wall) time, s")
    serve.add_argument("--budget-ms", type=positive_float, metavar="MS", help="how long a period waits for its command (default half a period)")
    serve.add_argument(
        "--rt-priority", type=whole_number(1), metavar="N",
        help="run the paced loop under SCHED_FIFO at priority N (1..99; needs CAP_SYS_NICE or an rtprio limit)",
    )  # fmt: skip
    serve.add_argument("--csv", metavar="PATH", help="write one row per control period, as hover-twin run")
    serve.add_argument("--rrd", type=Path, metavar="PATH", help="write a Rerun recording (with the timing series)")
    serve.add_argument("--spawn", action="store_true", help="open a Rerun viewer and stream the run to it live")
    serve.add_argument("--connect", nargs="?", const="", metavar="URL", help="stream the run to a running Rerun viewer or gRPC server")
    serve.add_argument("--stats", metavar="PATH.json", help="write the timing and packet statistics as JSON")
    serve.set_defaults(func=cmd_serve)


def cmd_serve(args: argparse.Namespace) -> int:
    from ..realtime.packets import parse_address

    overrides: dict[str, dict[str, Any]] = {}
    if args.duration is not None:
        overrides["scenario"] = {"duration": args.duration}
    config = load_config(args.config, overrides)
    try:
        host, port = parse_address(args.bind, "--bind")
    except ValueError as exc:
        raise UsageError(one_line(exc)) from None
    from ..reference import start_note

    note = start_note(config.scenario)
    if note is not None:
        print(f"hover-twin: {note}", file=sys.stderr)
    csv_target = check_writable(args.csv, "--csv") if args.csv is not None else None
    if args.rrd is not None:
        check_writable(args.rrd, "--rrd")
    stats_target = check_writable(args.stats, "--stats") if args.stats is not None else None
    recording = args.rrd is not None or args.spawn or args.connect is not None
    if args.connect is not None:
        from ..recording import RecordingError, check_reachable, grpc_url

        try:
            args.connect = grpc_url(args.connect)
            check_reachable(args.connect)
        except RecordingError as exc:
            raise UsageError(one_line(exc)) from None
    budget_s = args.budget_ms * 1e-3 if args.budget_ms is not None else None
    if args.rt_priority is not None and args.rt_priority > 99:
        raise UsageError(f"--rt-priority: expected a whole number 1..99, got {args.rt_priority}")
    from ..core.status import physics_warning
    from ..realtime.output_process import OutputFailed, OutputProcess, OutputRefused, RunFeed
    from ..realtime.packets import LISTENING
    from ..realtime.server import Server, StopFlag, open_socket, realtime_priority
    from ..plant import cached_plant
    from .run import format_summary

    plant = cached_plant(config.plant, config.rates)
    try:
        sock = open_socket(host, port)
    except OSError as exc:
        raise UsageError(f"--bind: cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    server = Server(config, plant, sock, budget_s=budget_s)
    try:  # refused now, before anything is written, rather than after the client came
        with realtime_priority(args.rt_priority):
            pass
    except OSError as exc:
        server.close()
        raise UsageError(f"--rt-priority: not allowed here: {exc.strerror or exc} (needs CAP_SYS_NICE or an rtprio limit)") from None
    stop = StopFlag()
    summary_stream = sys.stderr if csv_target is not None and csv_target.stdout else sys.stdout
    feed = None
    try:
        with stop.installed():
            outputs = None
            if csv_target is not None or recording:  # the outputs in a process of their own, opened before the client comes
                try:
                    outputs = OutputProcess(config, server.signal_names, csv=args.csv, rrd=args.rrd, spawn=args.spawn, connect=args.connect)
                except OutputFailed as exc:
                    print(f"hover-twin: error: {one_line(exc, 'csv', 'rrd')}", file=sys.stderr)
                    return EXIT_FAULT
                except OutputRefused as exc:  # the child's text: a recording option's
                    raise UsageError(one_line(exc, "rrd", "spawn", "connect")) from None
            feed = RunFeed(config, server.signal_names, outputs)
            bound_host, bound_port = server.address
            print(f"{LISTENING} {bound_host}:{bound_port} (UDP), waiting for a client", file=sys.stderr, flush=True)
            if server.wait_for_peer(stop):
                print(f"hover-twin serve: client {server.peer[0]}:{server.peer[1]}, running", file=sys.stderr, flush=True)
                with realtime_priority(args.rt_priority):
                    status, message = server.run(feed, stop)
            else:
                status, message = ExitStatus.INTERRUPTED, "interrupted before a client came"
            server.send_final(status)
            result = feed.finish(status, message, server.rows, physics_warning(server.lanes.faults[0], server.lanes.data[0]))
            result.wall_time_s = server.stats.wall_s
    finally:
        server.close()
        if feed is not None:
            feed.close()
    client = f"{server.peer[0]}:{server.peer[1]}" if server.peer is not None else "none"
    print(format_summary(result, controller=f"external: UDP client {client} (voltages)"), file=summary_stream)
    print(server.stats.format(), file=summary_stream)
    if stats_target is not None:
        try:
            write_text(args.stats, server.stats.to_json(), "--stats")
        except WriteFailed as exc:
            print(f"hover-twin: error: {exc}", file=sys.stderr)
            return EXIT_FAULT
    return exit_code(result.status, result.message)

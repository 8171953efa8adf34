"""``hover-twin drive``: one of the twin's controllers as a client of ``hover-twin serve``."""

from __future__ import annotations

import argparse
import contextlib
import sys
from typing import Any

from ..config import load_config
from .. import controllers
from ..signals import terminate_as_interrupt
from .common import EXIT_FAULT, EXIT_INTERRUPTED, EXIT_OK, UsageError, add_config, one_line, positive_float, whole_number


def register(sub) -> None:
    drive = sub.add_parser("drive", help="run a registered controller against hover-twin serve, over UDP")
    add_config(drive, "configuration file (the server's, for the same controller, reference and limits)")
    drive.add_argument("--controller", choices=controllers.NAMES, help=f"{controllers.choices_help()}; overrides [controller] name")
    drive.add_argument("--server", default="127.0.0.1:18920", metavar="HOST:PORT", help="the server (default 127.0.0.1:18920)")
    drive.add_argument(
        "--rt-priority", type=whole_number(1), metavar="N",
        help="answer under SCHED_FIFO at priority N (1..99; needs CAP_SYS_NICE or an rtprio limit)",
    )  # fmt: skip
    drive.add_argument("--timeout", type=positive_float, default=10.0, metavar="S", help="how long to wait for the server, s (default 10)")
    drive.set_defaults(func=cmd_drive)


def cmd_drive(args: argparse.Namespace) -> int:
    from ..realtime.packets import COMPLETED, INTERRUPTED, parse_address

    overrides: dict[str, dict[str, Any]] = {}
    if args.controller is not None:
        overrides["controller"] = {"name": args.controller}
    config = load_config(args.config, overrides)
    try:
        server = parse_address(args.server, "--server")
    except ValueError as exc:
        raise UsageError(one_line(exc)) from None
    from ..realtime.client import Client, Driver, ServerSilent
    from ..realtime.server import realtime_priority

    if args.rt_priority is not None and args.rt_priority > 99:
        raise UsageError(f"--rt-priority: expected a whole number 1..99, got {args.rt_priority}")

    try:
        client = Client(server, timeout_s=args.timeout)
    except OSError as exc:
        raise UsageError(f"--server: {server[0]}:{server[1]}: {exc.strerror or exc}") from None
    with terminate_as_interrupt(), client, contextlib.ExitStack() as stack:
        driver = Driver(config)  # compiled before the first state comes
        try:
            stack.enter_context(realtime_priority(args.rt_priority))
        except OSError as exc:
            raise UsageError(f"--rt-priority: not allowed here: {exc.strerror or exc} (needs CAP_SYS_NICE or an rtprio limit)") from None
        try:
            result = driver.run(client, args.timeout)
        except OSError as exc:  # ServerSilent, a refused or unreachable address
            text = str(exc) if isinstance(exc, ServerSilent) else f"{server[0]}:{server[1]}: {exc.strerror or exc}"
            if not client.started:  # nobody there: the address is wrong, or the server is not up
                raise UsageError(f"--server: {text}") from None
            print(f"hover-twin: error: lost the server: {text}", file=sys.stderr)
            return EXIT_FAULT
    final = result.final
    print(
        f"hover-twin drive: {result.answered} states answered ({result.skipped} never came); "
        f"server: {final.status_name} at t = {final.time_s:.3f} s (period {final.k})"
    )
    if final.status == COMPLETED:
        return EXIT_OK
    if final.status == INTERRUPTED:
        return EXIT_INTERRUPTED
    return EXIT_FAULT

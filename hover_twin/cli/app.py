"""The parser and :func:`main` of the ``hover-twin`` command (see :mod:`hover_twin.cli`)."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Sequence

from .. import __version__
from ..config import ConfigError
from ..files import OutputError, WriteFailed
from ..params import ParameterError
from ..plant import ModelError
from ..signals import exit_deadline
from . import check_gains, compare, drive, identify, run, serve, sweep, view
from .common import EXIT_FAULT, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, UsageError, one_line
from .run import config_from_args, format_summary

__all__ = ["main", "build_parser", "config_from_args", "format_summary"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own prints usage over several lines
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="hover-twin", description="Digital twin of the Quanser 3 DOF Hover with the paper's controller.")
    parser.add_argument("--version", action="version", version=f"hover-twin {__version__}")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    for module in (run, view, sweep, check_gains, identify, compare, serve, drive):
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    with exit_deadline():
        return _main(argv)


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            args = parser.parse_args(["run", *(argv if argv is not None else sys.argv[1:])])
        return args.func(args)
    except (UsageError, ConfigError, OutputError, ModelError, ParameterError) as exc:
        print(f"hover-twin: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except WriteFailed as exc:  # an output that failed while the work went on (a command's own cases say more)
        print(f"hover-twin: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_FAULT
    except KeyboardInterrupt:
        print("hover-twin: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except MemoryError:
        print("hover-twin: error: out of memory (a shorter --duration or fewer runs at once)", file=sys.stderr)
        return EXIT_FAULT
    except BrokenPipeError:  # output piped into e.g. head: not an error of the run
        sys.stdout = open(os.devnull, "w")
        return EXIT_OK

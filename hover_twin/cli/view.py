"""``hover-twin view``: open a recording in the Rerun viewer."""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import UsageError, one_line


def register(sub) -> None:
    view = sub.add_parser("view", help="open a Rerun recording (.rrd) in the viewer")
    view.add_argument("path", type=Path, metavar="PATH", help="a recording written by run --rrd")
    view.set_defaults(func=cmd_view)


def cmd_view(args: argparse.Namespace) -> int:
    from ..recording import RecordingError, view

    try:
        return view(args.path)
    except RecordingError as exc:
        raise UsageError(one_line(exc)) from None

"""What the hover-twin subcommands share: exit codes and argument types."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

EXIT_OK, EXIT_USAGE, EXIT_FAULT, EXIT_INTERRUPTED = 0, 2, 3, 130


def finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def positive_float(text: str) -> float:
    value = finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return value


def whole_number(low: int):
    """An argument type for whole numbers >= ``low``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number >= {low}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected a whole number >= {low}, got {text!r}")
        return value

    return parse


class UsageError(Exception):
    """Bad input found by a subcommand: one line for the user, exit code 2."""


def add_config(parser: argparse.ArgumentParser, help_text: str = "configuration file (every key optional)") -> None:
    parser.add_argument("--config", type=Path, metavar="FILE.toml", help=help_text)

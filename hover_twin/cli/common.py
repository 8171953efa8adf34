"""What the hover-twin subcommands share: exit codes and argument types."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from ..errors import HoverTwinError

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


class UsageError(HoverTwinError):
    """Bad input found by a subcommand: one line for the user, exit code 2."""


# A library message starts with the argument it is about, as a Python caller wrote it
# (HoverTwinError.argument); the command line says the flag the user typed there instead.
FLAGS = {
    "model": "--model", "config": "--config", "fit keys": "--fit", "out": "--out", "resume": "--resume",
    "scheduler": "--scheduler", "vary": "--vary", "angles": "--angles", "ics": "--ics", "scenarios": "--scenario",
    "connect": "--connect", "spawn": "--spawn", "rrd": "--rrd", "csv": "--csv", "json": "--json",
    "figure": "--figure", "suggest": "--suggest",
}  # fmt: skip


def one_line(error: BaseException | str, *arguments: str) -> str:
    """The one line the command prints for a library error: its text, with the argument it begins
    with (the error's ``argument``, or one of ``arguments`` for a result's message, which is text
    only) said as the command's flag."""
    text = str(error)
    for name in (getattr(error, "argument", None), *arguments):
        if name in FLAGS and text.startswith(name) and text[len(name) : len(name) + 1] in (":", " "):
            return FLAGS[name] + text[len(name) :]
    return text


def add_config(parser: argparse.ArgumentParser, help_text: str = "configuration file (every key optional)") -> None:
    parser.add_argument("--config", type=Path, metavar="FILE.toml", help=help_text)


def config_for_log(config_path: Path | None, log) -> tuple:
    """(the config of ``--config`` for a recorded log, whether the file names a controller).

    A real rig's log (a QUARC folder) has no noise model: the encoder quantisation is its only
    measurement noise, unless the file sets ``[sensor] noise``."""
    from ..config import load_config, read_toml

    doc = read_toml(config_path) if config_path is not None else {}
    overrides = {}
    sensor = doc.get("sensor", {}) if isinstance(doc.get("sensor", {}), dict) else {}
    if log.source == "quarc" and "noise" not in sensor:
        overrides["sensor"] = {"noise": 0.0}
    controller = doc.get("controller", {})
    return load_config(config_path, overrides), isinstance(controller, dict) and "name" in controller


def exit_code(status, message: str) -> int:
    """The exit code of a run's status (an output error also said in one line on stderr)."""
    from ..result import ExitStatus

    if status is ExitStatus.OUTPUT_ERROR:
        print(f"hover-twin: error: {one_line(message, 'csv', 'rrd')}", file=sys.stderr)
        return EXIT_FAULT
    if status is ExitStatus.INTERRUPTED:
        return EXIT_INTERRUPTED
    return EXIT_OK if status.ok else EXIT_FAULT

"""The controller registry: every controller a config can name, and the one place that lists them.

A controller is one module under this package and one :class:`ControllerEntry` in :data:`REGISTRY`.
Its module provides

- ``KIND`` (a number unique among the compiled controllers) and ``control``, its compiled period
  (``control(params, state, q_meas, q_des, cmd, internals)``), which :mod:`.dispatch` reaches through
  the registry;
- ``make(config)``: the :class:`~.base.CompiledController` with its parameters from the config;
- ``label(config)``: one line for a run's summary;
- ``SIGNAL_GROUPS`` (:class:`~.base.SignalGroup`), ``recorded_parameters(config)`` and
  ``bias_voltage(config)``: what a recording of a run shows of it (its internal signals with units,
  its parameters, and the voltage a motor holds at zero command, drawn with the voltages; for a
  virtual-input controller that is eq. (6)'s ``actuator.bias_voltage``, which the core applies).

Its entry names the config tables it reads (fields of :class:`~hover_twin.params.RunConfig`, each a
dataclass of :mod:`hover_twin.params`: the schema of the config file). Everything else (the
``[controller] name`` check, ``--controller`` choices and help, the compiled dispatch, the tables a
closed-loop fit records, the recording) is derived from here. This module stays light (standard
library only): :mod:`hover_twin.params` validates names against it, and a module is imported only
when its controller is used.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from types import ModuleType
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..params import RunConfig
    from .base import CompiledController, SignalGroup


@dataclass(frozen=True)
class ControllerEntry:
    name: str  # [controller] name and --controller
    module: str  # its module in this package
    tables: tuple[str, ...]  # the RunConfig tables it reads
    summary: str  # what it is, for --help
    runs_on_rig: bool = False  # the controller a rig's QUARC log is taken to have run (compare, identify)


REGISTRY: tuple[ControllerEntry, ...] = (
    ControllerEntry("paper", "paper", ("gains", "estimates"), "the paper's quaternion output feedback"),
    ControllerEntry("lqr", "lqr", ("lqr",), "Quanser's LQR", runs_on_rig=True),
    ControllerEntry("policy", "policy", ("policy",), "a learned MLP policy ([policy] weights = FILE.npz)"),
)

NAMES: tuple[str, ...] = tuple(e.name for e in REGISTRY)
DEFAULT: str = NAMES[0]
RIG_DEFAULT: str = next(e.name for e in REGISTRY if e.runs_on_rig)
CONTROLLER_TABLES: tuple[str, ...] = tuple(t for e in REGISTRY for t in e.tables)  # every controller's config tables


def entry(name: str) -> ControllerEntry:
    for e in REGISTRY:
        if e.name == name:
            return e
    raise ValueError(f"controller.name: expected one of {', '.join(NAMES)}, got {name!r}")


def module(name: str) -> ModuleType:
    """The module of the controller ``name`` (imported on first use)."""
    return importlib.import_module(f"{__name__}.{entry(name).module}")


def modules() -> tuple[ModuleType, ...]:
    """Every registered controller's module, in registry order."""
    return tuple(module(name) for name in NAMES)


def choices_help(default: str | None = DEFAULT) -> str:
    """The registered controllers for a --controller help text."""
    return "; ".join(f"{e.name}{' (default)' if e.name == default else ''}: {e.summary}" for e in REGISTRY)


def make_controller(config: RunConfig) -> CompiledController:
    """The controller ``config.controller.name`` names, with its parameters from the config."""
    return module(config.controller.name).make(config)


def label(config: RunConfig) -> str:
    """One line naming the config's controller, for a run's summary."""
    return f"{config.controller.name} ({module(config.controller.name).label(config)})"


def signal_groups(name: str) -> tuple[SignalGroup, ...]:
    """What a recording shows of the controller ``name``'s internal signals."""
    return module(name).SIGNAL_GROUPS


def recorded_parameters(config: RunConfig) -> tuple[list[str], dict]:
    """(markdown lines, flat values) of the config's controller, for a recording."""
    return module(config.controller.name).recorded_parameters(config)


def bias_voltage(config: RunConfig) -> float:
    """The config's controller's bias voltage (the line drawn with the voltages)."""
    return module(config.controller.name).bias_voltage(config)


__all__ = [
    "ControllerEntry", "REGISTRY", "NAMES", "DEFAULT", "RIG_DEFAULT", "CONTROLLER_TABLES", "entry", "module", "modules", "choices_help",
    "make_controller", "label", "signal_groups", "recorded_parameters", "bias_voltage",
]  # fmt: skip

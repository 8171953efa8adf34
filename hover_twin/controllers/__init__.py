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

A controller with parameters has a second, light module (standard library only, no numba; the
entry's ``params``), so that reading a config stays fast. It provides

- ``TABLES``: config table name -> frozen dataclass, in the order a config's TOML text writes them.
  Each becomes a field of :class:`~hover_twin.params.RunConfig` (``config.<table>``) and a table of
  the config file; the compiled module imports its dataclasses from here;
- optionally ``SWEEP_COLUMNS``: (name, value of a run's config) pairs, the sweep's float64 columns
  of this controller's runs (NaN in another controller's rows);
- optionally ``fit_report(base, fitted, relative_95)``: (lines, JSON fields) that identify's report
  says of this controller with the identified plant.

Everything else (the ``[controller] name`` check, ``--controller`` choices and help, the config's
tables, the compiled dispatch, the tables a closed-loop fit records, the recording, the sweep's
columns, identify's report) is derived from here. This module stays light (standard library only,
and the light ``params`` modules): :mod:`hover_twin.params` builds ``RunConfig`` from it, and a
controller's compiled module is imported only when its controller is used.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from types import ModuleType
from typing import TYPE_CHECKING, Callable

if TYPE_CHECKING:
    from ..params import RunConfig
    from .base import CompiledController, SignalGroup


@dataclass(frozen=True)
class ControllerEntry:
    """One registered controller.

    Attributes:
        name: its ``[controller] name`` and ``--controller`` choice.
        module: its compiled module in this package.
        summary: what it is, for ``--help``.
        params: its light module of parameter tables in this package (``TABLES``, ...); ``""``: it has none.
        tables_after: the shared table its tables follow in a config's TOML text (and so in a
            sweep's plan hash); ``""``: after every table before it. Only the first controllers
            need one, to keep the text (and every plan hash) as it was written before the registry.
        runs_on_rig: the controller a rig's QUARC log is taken to have run (compare, identify).
    """

    name: str
    module: str
    summary: str
    params: str = ""
    tables_after: str = ""
    runs_on_rig: bool = False

    @property
    def params_module(self) -> ModuleType | None:
        """Its light module of parameter tables (imported on first use), or None."""
        return importlib.import_module(f"{__name__}.{self.params}") if self.params else None

    @property
    def table_types(self) -> dict[str, type]:
        """Its config tables: name -> dataclass, in TOML order (empty: it has none)."""
        m = self.params_module
        return dict(m.TABLES) if m is not None else {}

    @property
    def tables(self) -> tuple[str, ...]:
        """The names of the RunConfig tables it reads (its own)."""
        return tuple(self.table_types)


REGISTRY: tuple[ControllerEntry, ...] = (
    ControllerEntry("paper", "paper", "the paper's quaternion output feedback", params="paper_params", tables_after="plant"),
    ControllerEntry("lqr", "lqr", "Quanser's LQR", params="lqr_params", tables_after="controller", runs_on_rig=True),
    ControllerEntry("policy", "policy", "a learned MLP policy ([policy] weights = FILE.npz)", params="policy_params"),
)

NAMES: tuple[str, ...] = tuple(e.name for e in REGISTRY)
DEFAULT: str = NAMES[0]
RIG_DEFAULT: str = next(e.name for e in REGISTRY if e.runs_on_rig)
CONTROLLER_TABLES: tuple[str, ...] = tuple(t for e in REGISTRY for t in e.tables)  # every controller's config tables


def config_tables(shared: dict[str, type]) -> dict[str, type]:
    """Every table of a run's config, name -> dataclass: the ``shared`` ones (in their order) with each
    controller's own placed after its ``tables_after`` (else at the end), in registry order."""
    names = [t for e in REGISTRY for t in e.tables]
    if len(set(names)) != len(names) or set(names) & set(shared):
        raise ValueError(f"a config table belongs to one controller, and is not shared: {names}")
    for e in REGISTRY:
        if e.tables_after and e.tables_after not in shared:
            raise ValueError(f"controller {e.name}: tables_after {e.tables_after!r} is not a shared table ({', '.join(shared)})")
    out: dict[str, type] = {}
    for table, cls in shared.items():
        out[table] = cls
        for e in REGISTRY:
            if e.tables_after == table:
                out.update(e.table_types)
    for e in REGISTRY:
        if not e.tables_after:
            out.update(e.table_types)
    return out


def sweep_columns() -> tuple[tuple[str, str, Callable[[RunConfig], float]], ...]:
    """The sweep's controller columns: every registered controller's ``SWEEP_COLUMNS``, in registry
    order, as (name, owning controller, value of a config)."""
    out = []
    for e in REGISTRY:
        for name, value in getattr(e.params_module, "SWEEP_COLUMNS", ()):
            out.append((name, e.name, value))
    return tuple(out)


def fit_report(base: RunConfig, fitted: RunConfig, relative_95: dict[str, float]) -> tuple[list[str], dict]:
    """(lines, JSON fields) identify's report says of ``base``'s controller with the identified plant
    (``fitted``: base with the fitted plant; ``relative_95``: each fitted key's 95 % half width over
    its estimate); ([], {}) for a controller that says nothing."""
    report = getattr(entry(base.controller.name).params_module, "fit_report", None)
    return report(base, fitted, relative_95) if report is not None else ([], {})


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
    "ControllerEntry", "REGISTRY", "NAMES", "DEFAULT", "RIG_DEFAULT", "CONTROLLER_TABLES", "config_tables", "sweep_columns", "fit_report",
    "entry", "module", "modules", "choices_help", "make_controller", "label", "signal_groups", "recorded_parameters", "bias_voltage",
]  # fmt: skip

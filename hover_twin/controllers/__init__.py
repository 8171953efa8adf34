"""Attitude controllers: the paper's law and Quanser's LQR (compiled), and the plain-Python protocol."""

from __future__ import annotations

from ..params import RunConfig
from .base import OUTPUT_VIRTUAL, OUTPUT_VOLTAGE, CompiledController, Controller
from .paper import PaperController


def _module(name: str):
    """The module of a named controller: its step, SIGNAL_GROUPS, recorded_parameters and bias_voltage."""
    if name == "paper":
        from . import paper

        return paper
    if name == "lqr":
        from . import lqr

        return lqr
    raise ValueError(f"controller.name: unknown controller {name!r}")


def signal_groups(name: str) -> tuple[tuple[str, str, tuple[str, ...], str], ...]:
    """(key, title, signal names, unit) of what a recording shows of the controller ``name``."""
    return _module(name).SIGNAL_GROUPS


def recorded_parameters(config: RunConfig) -> tuple[list[str], dict]:
    """(markdown lines, flat values) of the config's controller, for a recording."""
    return _module(config.controller.name).recorded_parameters(config)


def bias_voltage(config: RunConfig) -> float:
    """The config's controller's bias voltage (the line drawn with the voltages)."""
    return _module(config.controller.name).bias_voltage(config)


def make_controller(config: RunConfig) -> CompiledController:
    """The controller ``config.controller.name`` names, with its parameters from the config."""
    name = config.controller.name
    if name == "paper":
        return PaperController(config.gains, config.estimates, config.rates.control_dt)
    if name == "lqr":
        from .lqr import LqrController

        return LqrController(config.lqr, config.rates.control_dt)
    raise ValueError(f"controller.name: unknown controller {name!r}")


__all__ = ["bias_voltage", "recorded_parameters", "signal_groups", "make_controller", "CompiledController", "Controller", "PaperController", "OUTPUT_VIRTUAL", "OUTPUT_VOLTAGE"]

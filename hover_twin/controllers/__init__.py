"""Attitude controllers: the paper's law and Quanser's LQR (compiled), and the plain-Python protocol."""

from __future__ import annotations

from ..params import RunConfig
from .base import OUTPUT_VIRTUAL, OUTPUT_VOLTAGE, CompiledController, Controller
from .paper import PaperController


def make_controller(config: RunConfig) -> CompiledController:
    """The controller ``config.controller.name`` names, with its parameters from the config."""
    name = config.controller.name
    if name == "paper":
        return PaperController(config.gains, config.estimates, config.rates.control_dt)
    if name == "lqr":
        from .lqr import LqrController

        return LqrController(config.lqr, config.rates.control_dt)
    raise ValueError(f"controller.name: unknown controller {name!r}")


__all__ = ["make_controller", "CompiledController", "Controller", "PaperController", "OUTPUT_VIRTUAL", "OUTPUT_VOLTAGE"]

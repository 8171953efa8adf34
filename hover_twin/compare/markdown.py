"""The Markdown report of ``hover-twin compare``."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..params import PlantParams
from .comparison import Comparison


def _f(values, digits: int = 3) -> list[str]:
    return [f"{v:.{digits}f}" if np.isfinite(v) else "-" for v in values]


def plant_changes(plant: PlantParams) -> str:
    """The plant keys that differ from the default twin's, as TOML-like text."""
    default = PlantParams()
    out = []
    for f in dataclasses.fields(plant):
        value = getattr(plant, f.name)
        if value != getattr(default, f.name):
            shown = "[" + ", ".join(f"{v:.4g}" for v in value) + "]" if isinstance(value, tuple) else f"{value:.4g}" if isinstance(value, float) else str(value)
            out.append(f"{f.name} = {shown}")
    return ", ".join(out) if out else "the default twin (no key changed)"


def format_report(c: Comparison, config_label: str = "default") -> str:
    log, cfg = c.log, c.config
    duration = c.difference_deg.shape[0] * cfg.rates.control_dt
    held = c.from_s > 0
    rig_zero, twin_zero = c.zero_voltage_fraction()
    n = c.difference_deg.shape[0]
    lines = [
        f"# hover-twin compare {log.path.name}",
        "",
        f"- log: {log.path.name} ({'QUARC folder' if log.source == 'quarc' else 'CSV'}), {log.n} rows, {log.n * log.dt:g} s at {1 / log.dt:.4g} Hz",
        f"- twin: {config_label}; controller {cfg.controller.name}; plant: {plant_changes(cfg.plant)}",
        f"- sensor: {cfg.sensor.counts_per_rev} counts/rev, noise {cfg.sensor.noise:g}; from the log's first attitude "
        f"({', '.join(f'{a:.3g}' for a in cfg.scenario.initial_euler_deg)}) deg, at rest",
        f"- twin run: {c.twin.status.value}" + (f" ({c.twin.message})" if c.twin.message else "") + f", {duration:g} s",
        "",
        "## Closed loop: the log's references, the twin's encoder angles against the rig's (deg)",
        "",
        "| part | roll RMS | pitch RMS | yaw RMS | roll max | pitch max | yaw max |",
        "|---|---|---|---|---|---|---|",
        f"| whole log (0-{duration:g} s) | " + " | ".join(_f(c.rms_deg()) + _f(c.max_deg())) + " |",
    ]
    if held:
        lines.append(f"| held out ({c.from_s:g}-{duration:g} s) | " + " | ".join(_f(c.rms_deg(True)) + _f(c.max_deg(True))) + " |")
    lines += [
        "",
        f"Motor-periods at 0 V: rig {100 * rig_zero:.1f} %, twin {100 * twin_zero:.1f} %. Mean voltages V1..V4: rig "
        + ", ".join(_f(log.voltage_V[:n].mean(axis=0), 2))
        + " V; twin "
        + ", ".join(_f(c.twin.voltage_V[:n].mean(axis=0), 2))
        + " V.",
        "",
        "## The controller: the twin's, fed the logged angles, against the logged voltages",
        "",
        "RMS difference per rotor V1..V4: " + ", ".join(_f(c.controller_rms_V(), 3)) + " V. "
        "A difference of volts says the configured controller is not the one that ran (gains, bias, limits).",
        "",
        "## Open loop: the angles predicted from the logged voltages, from the log's state (deg)",
        "",
        "| horizon (s) | windows | roll RMS | pitch RMS | yaw RMS | roll max | pitch max | yaw max |"
        + (" held-out windows | roll RMS | pitch RMS | yaw RMS |" if held else ""),
        "|---|---|---|---|---|---|---|---|" + ("---|---|---|---|" if held else ""),
    ]
    for p in c.predictions:
        row = [f"{p.horizon_s:g}", str(p.windows)] + _f(p.rms_deg) + _f(p.max_deg)
        if held:
            row += [str(p.held_out_windows)] + _f(p.held_out_rms_deg)
        lines.append("| " + " | ".join(row) + " |")
    faulted = [p for p in c.predictions if p.faulted]
    if faulted:
        lines += ["", "Windows whose replay left the physical range: " + ", ".join(f"{p.faulted} of {p.windows} at {p.horizon_s:g} s" for p in faulted)]
    return "\n".join(lines) + "\n"


def summary_lines(c: Comparison) -> list[str]:
    """A few lines for the terminal."""
    out = [f"closed loop, whole log     RMS roll / pitch / yaw {' / '.join(_f(c.rms_deg()))} deg"]
    if c.from_s > 0:
        out.append(f"closed loop, from {c.from_s:g} s" + " " * max(1, 9 - len(f"{c.from_s:g}")) + f"RMS roll / pitch / yaw {' / '.join(_f(c.rms_deg(True)))} deg")
    for p in c.predictions:
        out.append(f"open loop, {p.horizon_s:g} s windows" + " " * max(1, 10 - len(f"{p.horizon_s:g}")) + f"RMS roll / pitch / yaw {' / '.join(_f(p.rms_deg))} deg")
    out.append("controller check           RMS V1..V4 " + " / ".join(_f(c.controller_rms_V())) + " V")
    return out

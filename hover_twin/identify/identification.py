"""What ``hover-twin identify`` prints and writes: the estimates, what the controller says of the fitted plant, the TOML."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass

import numpy as np

from .. import controllers
from ..config import build_config, to_toml
from ..params import RunConfig
from .fitting import LEVEL
from .parameters import ADDITIVE, FITTABLE
from .plant_fit import PlantFit
from ..logs import FlightLog
from .selection import Selection, format_selection, selection_dict


@dataclass(frozen=True)
class Identification:
    """A fit with the configs it was made for: the base and the base with the fitted plant."""

    log: FlightLog
    base: RunConfig
    fitted: RunConfig
    result: PlantFit  # a FitResult (open loop) or a ClosedLoopFit
    undetermined: tuple[str, ...] = ()  # components the log did not determine (their keys left out of the fit)
    selection: Selection | None = None  # the cross-validation that chose the keys (identify --fit auto)

    def relative_95(self) -> dict[str, float]:
        """Each fitted key's 95 % half width over its estimate (what a controller's report lines scale by)."""
        r = self.result
        return {name: hw / est for name, est, hw in zip(r.names, r.estimate, r.half_width) if est != 0}

    def controller_report(self) -> tuple[list[str], dict]:
        """(lines, JSON fields) the base config's controller says of the identified plant (its module's
        ``fit_report``; the paper's: Lambda and the gain condition (43); none for the LQR)."""
        return controllers.fit_report(self.base, self.fitted, self.relative_95())


def identification(
    log: FlightLog, base: RunConfig, result: PlantFit, undetermined: tuple[str, ...] = (), selection: Selection | None = None
) -> Identification:
    return Identification(
        log=log, base=base, fitted=dataclasses.replace(base, plant=result.plant), result=result, undetermined=undetermined, selection=selection
    )


CLOSED_LOOP_TABLES = ("controller", *controllers.CONTROLLER_TABLES, "actuator", "sensor", "rates")  # what a closed-loop fit assumed


def plant_toml(ident: Identification) -> str:
    """The ``[plant]`` table of the fitted config, every key, with a comment of where it came from; after a
    closed-loop fit also the controller, actuator, sensor and rates it assumed (so that compare replays the same)."""
    text = to_toml(ident.fitted)
    lines = text.splitlines()

    def table(name: str) -> list[str]:
        start = lines.index(f"[{name}]")
        end = next((i for i in range(start + 1, len(lines)) if not lines[i].strip()), len(lines))
        return lines[start:end]

    body = table("plant")
    if ident.result.method == "closed-loop":
        body += ["", "# the closed loop the fit ran"]
        for name in CLOSED_LOOP_TABLES:
            body += [""] + table(name)
    r = ident.result
    fitted = ", ".join(f"{n} = {e:.6g} +/- {h:.2g}" for n, e, h in zip(r.names, r.estimate, r.half_width))
    header = [
        f"# hover-twin identify {ident.log.path.name}: fitted {fitted} ({100 * LEVEL:g} % intervals);",
        f"# residual {r.rms_deg:.4g} deg RMS; the other keys as in the base config",
    ]
    return "\n".join(header + body) + "\n"


def check_round_trip(text: str, ident: Identification) -> None:
    """The written table gives back the fitted plant (raises if the formatting lost a digit)."""
    plant = build_config(tomllib.loads(text)).plant
    if plant != ident.fitted.plant:  # pragma: no cover - to_toml writes repr() of every float
        raise AssertionError(f"the [plant] table does not round-trip: {plant} != {ident.fitted.plant}")


def _sensor_line(base: RunConfig) -> str:
    noise = base.sensor.noise
    sensor = f"encoders {base.sensor.counts_per_rev} counts/rev" if base.sensor.counts_per_rev else "unquantised angles"
    return sensor + (
        f", {100 * noise:g} % relative quaternion noise (its bias on the angles is modelled)" if noise else ", no added noise"
    )


def _fitting_row(r: FitResult, base: RunConfig) -> tuple[str, str]:
    """What the fit compared: the closed loop over the log, or open-loop windows of it."""
    if r.method == "closed-loop":
        return (
            "closed loop",
            (
                f"the {base.controller.name} controller on the log's references from its first attitude, "
                f"{r.fit_s:g} s ({base.rates.periods(r.fit_s)} periods)"
            ),
        )
    w = r.windows
    return (
        "windows",
        (
            f"{w.count} of {w.length * base.rates.control_dt:g} s from t = {w.lead_in * base.rates.control_dt:g} s "
            f"({w.n_periods} periods), each from its own fitted attitude and rates"
        ),
    )


def _inputs(ident: Identification) -> list[str]:
    """The log, the fit's method, the sensor model and the keys taken from the base config, aligned."""
    r, log, base = ident.result, ident.log, ident.base
    p = r.parameterization
    fixed = [
        k
        for k in dict.fromkeys(("thrust_coef", "drag_coef", "inertia", "voltage_const", "arm_length", *FITTABLE))
        if k not in p.keys
    ]
    read = "time_s, V1..V4, roll/pitch/yaw_meas_deg" if log.source == "csv" else "the seven sample_data_*.mat files"
    rows = [
        ("log", f"{log.path.name}: {log.n} rows, {log.duration_s:g} s at {1 / log.dt:.4g} Hz; read {read}"),
        _fitting_row(r, base),
        ("sensor model (base config)", _sensor_line(base)),
        ("from the base config", ", ".join(fixed)),
    ]
    width = max(len(k) for k, _ in rows)
    return [f"{k:<{width}}  {v}" for k, v in rows]


def _estimates(ident: Identification) -> list[str]:
    """The table of the fitted keys (estimate, interval, relative width, base value, unit) and their correlations."""
    r = ident.result
    p = r.parameterization
    table = [("key", "estimate", f"{100 * LEVEL:g} % interval", "+/-", "base", "unit")]
    for name, unit, est, hw, b in zip(r.names, p.units, r.estimate, r.half_width, p.values(ident.base.plant)):
        rel = f"{100 * hw / abs(est):.3g} %" if est and name.split("[")[0] not in ADDITIVE else f"{hw:.3g}"
        table.append((name, f"{est:.6g}", f"[{est - hw:.6g}, {est + hw:.6g}]", rel, f"{b:.5g}", unit))
    widths = [max(len(row[i]) for row in table) for i in range(6)]
    out = []
    for row in table:
        cells = [
            row[0].ljust(widths[0]),
            row[1].rjust(widths[1]),
            row[2].ljust(widths[2]),
            row[3].rjust(widths[3]),
            row[4].rjust(widths[4]),
            row[5],
        ]
        out.append("  ".join(cells).rstrip())
    if r.correlation.shape[0] > 1:
        pairs = [
            f"{r.names[i]}/{r.names[j]} {r.correlation[i, j]:+.2f}"
            for i in range(len(r.names))
            for j in range(i + 1, len(r.names))
        ]
        out.append("correlation: " + ", ".join(pairs))
    return out


def _residual(r: FitResult) -> str:
    """The fit's residual against the base plant's, per axis."""
    axes = " / ".join(f"{v:.4g}" for v in r.rms_axis_deg)
    if r.method == "closed-loop":
        base_axes = " / ".join(f"{v:.4g}" for v in r.rms_base_axis_deg)
        return (
            f"fit residual   {r.rms_deg:.4g} deg RMS (roll / pitch / yaw {axes}); "
            f"the base plant's, in the same closed loop: {r.rms_base_deg:.4g} deg ({base_axes})"
        )
    return (
        f"fit residual   {r.rms_deg:.4g} deg RMS (roll / pitch / yaw {axes}); "
        f"the base plant's, in {r.short_window_s:g} s windows from fitted states: {r.rms_base_deg:.4g} deg"
    )


def format_report(ident: Identification) -> str:
    """The printed report: what was fitted from what, the estimates, the residual, what the base config's
    controller says of the identified plant, the fit's cost and (``--fit auto``) the selection."""
    r = ident.result
    what = "closed-loop runs" if r.method == "closed-loop" else "replays of the log"
    out = [*_inputs(ident), "", *_estimates(ident), "", _residual(r)]
    out += ident.controller_report()[0]
    out += ["", f"fit: {r.evaluations} {what}, {r.wall_time_s:.1f} s"]
    if ident.selection is not None:
        out += ["", format_selection(ident.selection)]
    return "\n".join(out)


def report_dict(ident: Identification) -> dict:
    """``identify --json``: every figure of :func:`format_report` as plain values."""
    from ..jsonfile import log_summary, per_axis

    r, p = ident.result, ident.result.parameterization
    out = {
        "log": log_summary(ident.log),
        "method": r.method,
        "controller": ident.base.controller.name,
        "fit_s": r.fit_s,
        "keys": [
            {"name": n, "unit": u, "estimate": e, "half_width_95": h, "interval_95": [e - h, e + h], "base": b, "std_error": s}
            for n, u, e, h, b, s in zip(r.names, p.units, r.estimate, r.half_width, p.values(ident.base.plant), r.std_error)
        ],
        "fixed_components": sorted(p.fixed),
        "undetermined": list(ident.undetermined),
        "correlation": r.correlation,
        "residual_rms_deg": {"all": r.rms_deg, **per_axis(r.rms_axis_deg)},
        "base_residual_rms_deg": r.rms_base_deg,
        **ident.controller_report()[1],
        "evaluations": r.evaluations,
        "wall_time_s": r.wall_time_s,
    }
    if ident.selection is not None:
        out["selection"] = selection_dict(ident.selection)
    return out


def relative_half_width(result: PlantFit) -> np.ndarray:
    """Each 95 % half width against its key's magnitude (the estimate; for a key whose ideal value is 0,
    at least its typical scale: a friction of 0.0001 +/- 0.0003 N m is determined, to be about 0)."""
    magnitude = result.parameterization.magnitudes(result.estimate)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(magnitude != 0, result.half_width / magnitude, math.inf)

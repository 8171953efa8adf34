"""Names, colours and the default layout of a recording: entity paths, series styles, blueprint.

Everything a reader of a recording (or a test) needs to find a signal is defined here; the other
modules of the package only use these names.
"""

from __future__ import annotations

import math

import rerun as rr
import rerun.blueprint as rrb

from ..controllers import DEFAULT as DEFAULT_CONTROLLER, bias_voltage, signal_groups
from ..params import AXES, RunConfig

APPLICATION_ID = "hover_twin"
TIMELINE = "sim_time"

SPIN_DISPLAY_SCALE = 1.0 / 50.0  # logged rotor angle = true hinge angle * this (see the package docstring)
THRUST_ARROW_M_PER_N = 0.25  # arrow length per newton of thrust (2 V: 12 mm, 10 V: 0.3 m, 24 V: 1.7 m)
GHOST_RGBA = (40, 190, 80, 110)
GHOST_INFLATE = (1.0, 1.0, 1.0)  # ghost arm half sizes = arm half sizes * this + GHOST_PAD
GHOST_PAD = 0.008  # m: the ghost shows around the arms when it covers them

# entity paths
WORLD = "world"
STAND = "world/stand"
FRAME_BODY = "hover"
DESIRED = "world/desired"
EVENTS = "events"
ATTITUDE = {axis: f"attitude/{axis}" for axis in AXES}
ATTITUDE_SERIES = ("actual", "desired", "measured")
ERROR_ANGLE = "error/angle"
ERROR_EV = "error/e_v"
VOLTAGE = "voltage/V"
VOLTAGE_REF = "voltage/reference"
ROTOR_SPEED = "rotors/speed"
DISTURBANCE = "disturbance/torque_B"  # only for runs with a [disturbance]
# only for `hover-twin serve` (hover_twin.realtime): per period, us (latency NaN without a command in time), and 1 when
# the period's command was late or missing (the previous voltages held)
TIMING = {"lateness": "timing/lateness_us", "latency": "timing/latency_us", "late": "timing/late"}
CONTROLLER_U = "controller/u"  # the virtual input u of every run (eq. 5 of a voltage controller's command)


def controller_entity(key: str) -> str:
    """The entity of a controller's signal group (:class:`~hover_twin.controllers.base.SignalGroup`)."""
    return f"controller/{key}"


def series_colors(n: int) -> tuple:
    """Colours of n series: components 1..3 red, green, blue; four as the motors; more from a palette."""
    if n <= 3:
        return TRIPLE[:n]
    return QUAD if n == 4 else tuple(PALETTE[i % len(PALETTE)] for i in range(n))
META_CONFIG = "metadata/config"
META_PARAMETERS = "metadata/parameters"
META_SUMMARY = "metadata/summary"

BLUE, ORANGE, GREY, RED = (31, 119, 180), (255, 127, 14), (150, 150, 150, 150), (214, 39, 40)
TRIPLE = ((214, 39, 40), (44, 160, 44), (31, 119, 180))  # components 1, 2, 3: red, green, blue
QUAD = ((31, 119, 180), (214, 39, 40), (23, 190, 207), (255, 127, 14))  # V1..V4 / rotors 1..4
THRUST_RGB = (235, 180, 0)
PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75), (227, 119, 194), (127, 127, 127))


def series_styles(config: RunConfig) -> list[tuple[str, rr.SeriesLines]]:
    """(entity, SeriesLines) of every time series entity: names and colours, logged once, static."""
    styles: list[tuple[str, rr.SeriesLines]] = []

    def style(entity: str, names, colors, widths=None):
        styles.append((entity, rr.SeriesLines(names=list(names), colors=list(colors), widths=widths)))

    for axis in AXES:
        style(ATTITUDE[axis], ATTITUDE_SERIES, [BLUE, ORANGE, GREY], [2.0, 2.0, 1.0])
    style(ERROR_ANGLE, ["error angle"], [RED])
    style(ERROR_EV, ["e_v1", "e_v2", "e_v3"], TRIPLE)
    style(VOLTAGE, [f"V{i}" for i in range(1, 5)], QUAD)
    refs = [f"bias {bias_voltage(config):g} V"] + (["limit V_max"] if math.isfinite(config.actuator.max_voltage) else [])
    style(VOLTAGE_REF, refs, [(90, 90, 90), (0, 0, 0)][: len(refs)], [1.0] * len(refs))
    style(ROTOR_SPEED, [f"rotor {i}" for i in range(1, 5)], QUAD)
    style(CONTROLLER_U, ["u1", "u2", "u3"], TRIPLE)
    for group in signal_groups(config.controller.name):
        style(controller_entity(group.key), group.series_names, series_colors(len(group.signals)))
    if config.disturbance.active:
        style(DISTURBANCE, ["tau_x (roll)", "tau_y (pitch)", "tau_z (yaw)"], TRIPLE)
    return styles


def timing_styles() -> list[tuple[str, rr.SeriesLines]]:
    """(entity, SeriesLines) of the real-time server's timing series."""
    names = {"lateness": "period start lateness", "latency": "command latency", "late": "command late or missing"}
    return [(TIMING[key], rr.SeriesLines(names=[names[key]], colors=[color])) for key, color in zip(names, (BLUE, ORANGE, RED))]


def blueprint(active_tab: int | str = 0, disturbance: bool = False, timing: bool = False, controller: str = DEFAULT_CONTROLLER) -> rrb.Blueprint:
    """The default layout: the 3D test bed large, the time series in tabs beside it (with a
    ``disturbance`` tab for runs that have one, a ``Timing`` tab for a real-time server's), the
    Controller tab with the signals of ``controller``."""

    def plot(origin: str, name: str, unit: str = "") -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(origin=origin, name=f"{name} [{unit}]" if unit else name, plot_legend=rrb.PlotLegend(visible=True))

    attitude = rrb.Vertical(*(plot(ATTITUDE[a], a.capitalize(), "deg") for a in AXES), name="Attitude")
    error = rrb.Vertical(plot(ERROR_ANGLE, "Attitude error angle", "deg"), plot(ERROR_EV, "Error quaternion e_v"), name="Error")
    voltages = rrb.Vertical(
        rrb.TimeSeriesView(origin="voltage", name="Motor voltages V1..V4, bias and limit [V]", plot_legend=rrb.PlotLegend(visible=True)),
        plot(ROTOR_SPEED, "Rotor speeds", "rad/s"),
        row_shares=[3, 2],
        name="Voltages",
    )
    controller_tab = rrb.Vertical(
        plot(CONTROLLER_U, "Virtual input u", "V^2"),
        *(plot(controller_entity(g.key), g.title, g.unit) for g in signal_groups(controller)),
        name="Controller",
    )
    info = rrb.Vertical(
        rrb.TextDocumentView(origin=META_SUMMARY, name="Summary"),
        rrb.Horizontal(
            rrb.TextDocumentView(origin=META_PARAMETERS, name="Parameters"),
            rrb.TextDocumentView(origin=META_CONFIG, name="Configuration (TOML)"),
        ),
        name="Run info",
    )
    scene = rrb.Spatial3DView(
        origin=WORLD,
        name="Test bed (frame, desired attitude in green, thrust arrows)",
        background=(245, 245, 245),
        eye_controls=rrb.EyeControls3D(position=(0.55, -0.75, 0.85), look_target=(0.0, 0.0, 0.45), eye_up=(0.0, 0.0, 1.0)),
    )
    left = rrb.Vertical(scene, rrb.TextLogView(origin=EVENTS, name="Events"), row_shares=[5, 1])
    panels = [attitude, error, voltages, controller_tab]
    if disturbance:
        panels.append(rrb.Vertical(plot(DISTURBANCE, "External torque on the frame, body axes", "N m"), name="Disturbance"))
    if timing:
        panels.append(
            rrb.Vertical(
                plot(TIMING["lateness"], "Period start lateness", "us"),
                plot(TIMING["latency"], "Command latency (state sent to command received)", "us"),
                plot(TIMING["late"], "Command late or missing (voltages held)"),
                name="Timing",
            )
        )
    tabs = rrb.Tabs(*panels, info, active_tab=active_tab)
    return rrb.Blueprint(
        rrb.Horizontal(left, tabs, column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE),
        collapse_panels=False,
    )

"""Rerun recordings of a run: the test bed in 3D, the signals as time series, metadata, a layout.

One explicit :class:`rerun.RecordingStream` per run (never the global one): application id
``hover_twin``, a fresh recording id per run, one timeline ``sim_time`` (a duration, seconds of
simulated time). Row k of a :class:`~hover_twin.result.SimResult` is logged at ``sim_time = k dt``
(``dt`` the control period, rounded to whole nanoseconds), so every temporal entity below holds one
row per control period, except ``voltage/reference`` (two rows per batch) and ``events`` (one row
per event). The recording's name (a recording property) says scenario, duration, initial angles
and seed.

Entity paths
------------

3D (world z up, metres; poses at control rate):

=============================  ===============================================================
``world``                      ViewCoordinates RIGHT_HAND_Z_UP (static)
``world/stand/<geom>``         the fixed stand: the world body's geoms of the MJCF (static)
``world/hover``                Transform3D of the frame: translation = pivot (0, 0, 0.5), rotation
                               = true attitude quat_wxyz (sent as xyzw)
``world/hover/<geom>``         the frame's geoms (arms, pivot housing, motor housings; static)
``world/hover/rotor<i>``       Transform3D of rotor i = 1..4 about its hinge axis (z_B) by the
                               *display* angle (see below); ``.../rotor<i>/prop<i>`` its propeller
``world/hover/thrust``         Arrows3D, one per rotor, from above each propeller along +z_B,
                               length THRUST_ARROW_M_PER_N * b (Kv V_i)^2
``world/desired``              Transform3D of the desired attitude quat_des_wxyz at the pivot, with
                               an axis triad (TransformAxes3D, 0.3 m, static) and a translucent
                               green ghost of the arms (``world/desired/ghost/<geom>``, static)
=============================  ===============================================================

Every geom is read from the compiled model (``Plant.model``: geom_type/size/pos/quat/rgba, body
tree), so the 3D view and the MJCF cannot disagree. Entity paths mirror the body tree
(``world/<body>/<child body>/<geom name>``); the world body's geoms go under ``world/stand``.

Rotor angle: at 500 Hz and 100-1300 rad/s the true hinge angle advances 0.2-2.6 rad per row and
aliases into a random-looking (even backwards) flicker at any viewer frame rate. The logged rotation
is the true hinge angle times SPIN_DISPLAY_SCALE (1/50): a visible spin at 1/50 of the simulated
speed, in the direction of the rotor table (rotors 1 and 3 about -z_B, 2 and 4 about +z_B). The
true speeds are in ``rotors/speed``.

Thrust arrows show b (Kv V_i)^2 of the applied (limited) voltage of the period, i.e. the thrust
the motor settles at; with ``plant.motor_time_constant > 0`` the simulated thrust lags it.

Time series (Scalars; styling logged once, static, with SeriesLines names and colours):

=======================  ==========================================================  =========
entity                   series (in this order)                                      unit
=======================  ==========================================================  =========
``attitude/roll``        actual, desired, measured (quantised, noisy) roll           deg
                         (Z-Y-X Euler angles of quat_wxyz, quat_des_wxyz and of the
                         measured quaternion the controller sees, quat_meas_wxyz)
``attitude/pitch``       actual, desired, measured pitch                             deg
``attitude/yaw``         actual, desired, measured yaw (wrapped to (-180, 180])      deg
``error/angle``          attitude error angle 2 acos|e_s|                            deg
``error/e_v``            e_v1, e_v2, e_v3 (true error quaternion's vector part)      1
``voltage/V``            V1, V2, V3, V4 applied (after the limit)                    V
``voltage/reference``    bias V_b, limit V_max (V_max omitted when infinite)         V
``controller/u``         u1, u2, u3 (virtual input, eqs. 5 and 30-31)                V^2
``controller/p``         p1, p2, p3 (filter state, eqs. 17-18)                       1
``controller/eta``       eta1, eta2, eta3 (filter state, eqs. 17-18)                 1
``controller/e_f``       ef1, ef2, ef3 (filtered error, eq. 19)                      1
``rotors/speed``         rotor 1..4 speed relative to the frame about z_B            rad/s
``events``               TextLog: "a motor reached V_max", the exit status           -
=======================  ==========================================================  =========

The ``controller/*`` entities are logged only for the signals the run's controller has.

Metadata (all static):

=========================  ===================================================================
``metadata/config``        TextDocument: the effective configuration as TOML (config.to_toml)
``metadata/parameters``    TextDocument (markdown): plant truth vs estimates, B, B_hat, Lambda,
                           gains, limits; plus AnyValues with the same numbers
``metadata/summary``       TextDocument (markdown): exit status, metrics, versions; plus
                           AnyValues (hover_twin_version, rerun_sdk_version, mujoco_version,
                           status, message, rows, every field of metrics.Metrics); written when
                           the run ends ("run in progress" until then)
=========================  ===================================================================

A default blueprint goes with the recording (:func:`blueprint`): the 3D view large on the left
with the event log under it, and on the right tabs "Attitude", "Error", "Voltages",
"Controller", "Run info".

Python use::

    rec = new_recording(result.config)
    rec.save("run.rrd")                  # or rec.connect_grpc(url), rec.spawn(), ...
    log_result(rec, result)              # a finished SimResult, column-wise, with the blueprint
    rec.disconnect()                     # writes the footer

or live, as a chunk observer of :func:`~hover_twin.simulate.simulate`::

    with open_recording(config, rrd="run.rrd", connect=DEFAULT_GRPC_URL) as sink:
        result = simulate(config, on_chunk=sink)
        sink.finish(result)

Bulk data is sent with ``send_columns`` only, one call per entity and batch. :class:`RecordingSink`
sends the rows that are new since its last send whenever ``batch_s`` (5 s) of simulated time have
accumulated or ``latency_s`` (0.25 s) of wall time have passed, so a live viewer updates while the
run goes on and the sink holds at most one batch of rows whatever the duration.

Cost (2-core machine, default 20 s run, see :func:`measure_recording_overhead`): the file is about
6.2 MB; the recording adds about 40 ms to a 120 ms run, of which ~8 ms blueprint, ~2 ms static
content, ~15-20 ms the rows (19 entities x 10,000 rows), ~2 ms summary, ~6 ms closing the file.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.parse
import uuid
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Iterator

import mujoco
import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from . import __version__, quat
from .config import to_toml
from .metrics import MetricsAccumulator
from .output import publish
from .params import RunConfig
from .simulate import interrupts_deferred
from .result import COL_CONTROLLER, COL_QUAT, COL_ROTOR_ANGLE, COL_ROTOR_SPEED, COL_VOLTAGE, ExitStatus, SimResult

APPLICATION_ID = "hover_twin"
TIMELINE = "sim_time"
DEFAULT_GRPC_URL = "rerun+http://127.0.0.1:9876/proxy"

SPIN_DISPLAY_SCALE = 1.0 / 50.0  # logged rotor angle = true hinge angle * this (see the docstring)
THRUST_ARROW_M_PER_N = 0.25  # arrow length per newton of thrust (2 V: 12 mm, 10 V: 0.3 m, 24 V: 1.7 m)
GHOST_RGBA = (40, 190, 80, 110)
GHOST_INFLATE = (1.0, 1.0, 1.0)  # ghost arm half sizes = arm half sizes * this + GHOST_PAD
GHOST_PAD = 0.008  # m: the ghost shows around the arms when it covers them
DEFAULT_BATCH_S = 5.0  # simulated seconds per send_columns batch at most
DEFAULT_LATENCY_S = 0.25  # wall seconds between sends at most (live viewers)

# entity paths
WORLD = "world"
STAND = "world/stand"
FRAME_BODY = "hover"
DESIRED = "world/desired"
EVENTS = "events"
AXES = ("roll", "pitch", "yaw")
ATTITUDE = {axis: f"attitude/{axis}" for axis in AXES}
ATTITUDE_SERIES = ("actual", "desired", "measured")
ERROR_ANGLE = "error/angle"
ERROR_EV = "error/e_v"
VOLTAGE = "voltage/V"
VOLTAGE_REF = "voltage/reference"
ROTOR_SPEED = "rotors/speed"
CONTROLLER = {"u": "controller/u", "p": "controller/p", "eta": "controller/eta", "ef": "controller/e_f"}
META_CONFIG = "metadata/config"
META_PARAMETERS = "metadata/parameters"
META_SUMMARY = "metadata/summary"

_BLUE, _ORANGE, _GREY, _RED = (31, 119, 180), (255, 127, 14), (150, 150, 150, 150), (214, 39, 40)
_TRIPLE = ((214, 39, 40), (44, 160, 44), (31, 119, 180))  # components 1, 2, 3: red, green, blue
_QUAD = ((31, 119, 180), (214, 39, 40), (23, 190, 207), (255, 127, 14))  # V1..V4 / rotors 1..4


class RecordingError(ValueError):
    """A recording option cannot be used (bad URL, no server); one line for the user."""


# --------------------------------------------------------------------------------------------
# streams and layout


def new_recording(config: RunConfig | None = None, *, recording_id: str | uuid.UUID | None = None) -> rr.RecordingStream:
    """A fresh recording stream (not global): application ``hover_twin``, a new recording id per run."""
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id if recording_id is not None else uuid.uuid4())
    if config is not None:
        s = config.scenario
        rec.send_recording_name(f"{s.name} {s.duration:g} s, initial {tuple(s.initial_euler_deg)} deg, seed {config.sensor.seed}")
    return rec


def blueprint(active_tab: int | str = 0) -> rrb.Blueprint:
    """The default layout: the 3D test bed large, the time series in tabs beside it."""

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
    controller = rrb.Vertical(
        plot(CONTROLLER["u"], "Virtual input u", "V^2"),
        plot(CONTROLLER["p"], "Filter state p"),
        plot(CONTROLLER["eta"], "Filter state eta"),
        plot(CONTROLLER["ef"], "Filtered error e_f"),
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
    tabs = rrb.Tabs(attitude, error, voltages, controller, info, active_tab=active_tab)
    return rrb.Blueprint(
        rrb.Horizontal(left, tabs, column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE),
        collapse_panels=False,
    )


# --------------------------------------------------------------------------------------------
# static content


def _rgba8(rgba) -> tuple[int, int, int, int]:
    return tuple(int(round(255 * min(1.0, max(0.0, float(c))))) for c in rgba)  # type: ignore[return-value]


def body_paths(model: mujoco.MjModel) -> dict[int, str]:
    """Entity path of every body, mirroring the body tree; the world body is ``world``."""
    paths = {0: WORLD}
    for b in range(1, model.nbody):  # MuJoCo orders parents before children
        name = model.body(b).name or f"body{b}"
        paths[b] = f"{paths[int(model.body_parentid[b])]}/{rr.escape_entity_path_part(name)}"
    return paths


def geom_archetype(model: mujoco.MjModel, g: int, rgba=None):
    """The Rerun archetype of geom g in its body's frame, or None for a type not drawn."""
    kind = model.geom_type[g]
    size = model.geom_size[g]
    pos = [model.geom_pos[g]]
    rot = [rr.Quaternion(xyzw=quat.to_xyzw(model.geom_quat[g]))]
    color = [rgba if rgba is not None else _rgba8(model.geom_rgba[g])]
    solid = rr.components.FillMode.Solid
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], centers=pos, quaternions=rot, colors=color, fill_mode=solid)
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], centers=pos, quaternions=rot, colors=color, fill_mode=solid)
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], centers=pos, quaternions=rot, colors=color, fill_mode=solid)
    if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], centers=pos, quaternions=rot, colors=color, fill_mode=solid)
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=pos, quaternions=rot, colors=color)
    return None


def _visible_geoms(model: mujoco.MjModel) -> list[int]:
    # what MuJoCo's viewer shows by default: groups 0..2, not fully transparent
    return [g for g in range(model.ngeom) if model.geom_group[g] <= 2 and model.geom_rgba[g][3] > 0]


def _diag(values) -> str:
    return "diag(" + ", ".join(f"{v:.5g}" for v in values) + ")"


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, tuple):
        return "(" + ", ".join(_fmt(v) for v in value) + ")"
    return str(value)


def parameters(config: RunConfig) -> dict[str, float | list[float] | str]:
    """The parameters that shape a run, flat, with the derived B, B_hat and Lambda diagonals."""
    p, e, g, a = config.plant, config.estimates, config.gains, config.actuator
    return {
        "b": p.thrust_coef,
        "d": p.drag_coef,
        "Kv": p.voltage_const,
        "l": p.arm_length,
        "b_hat": e.thrust_coef,
        "d_hat": e.drag_coef,
        "Kv_hat": e.voltage_const,
        "l_hat": e.arm_length,
        "J": list(p.inertia),
        "J_r": p.rotor_inertia,
        "B_diag": list(p.input_gain),
        "B_hat_diag": list(e.input_gain),
        "Lambda_diag": list(config.input_gain_mismatch),
        "alpha": list(g.alpha),
        "k": list(g.k),
        "V_b": a.bias_voltage,
        "V_max": a.max_voltage,
        "control_hz": config.rates.control_hz,
        "physics_hz": config.rates.physics_hz,
    }


def parameters_markdown(config: RunConfig) -> str:
    p, e = config.plant, config.estimates
    rows = [
        ("b, thrust coefficient [N/(rad/s)^2]", p.thrust_coef, e.thrust_coef),
        ("d, drag coefficient [N m/(rad/s)^2]", p.drag_coef, e.drag_coef),
        ("Kv, voltage-to-speed [rad/(s V)]", p.voltage_const, e.voltage_const),
        ("l, pivot to motor [m]", p.arm_length, e.arm_length),
    ]
    lines = ["# Parameters", "", "| parameter | plant (truth) | controller estimate |", "|---|---|---|"]
    lines += [f"| {name} | {truth:.6g} | {est:.6g} |" for name, truth, est in rows]
    lines += [
        "",
        f"- B = {_diag(p.input_gain)} N m/V^2",
        f"- B_hat = {_diag(e.input_gain)} N m/V^2",
        f"- **Lambda = B B_hat^-1 = {_diag(config.input_gain_mismatch)}**",
        f"- J = {_fmt(p.inertia)} kg m^2, J_r = {p.rotor_inertia:g} kg m^2, motor lag {p.motor_time_constant:g} s",
        f"- gains alpha = {_fmt(config.gains.alpha)}, k = {_fmt(config.gains.k)}, filter init {config.gains.filter_init}",
        f"- V_b = {config.actuator.bias_voltage:g} V, V_max = {config.actuator.max_voltage:g} V",
        f"- encoder {config.sensor.counts_per_rev} counts/rev, noise {config.sensor.noise:g}, seed {config.sensor.seed}",
        f"- control {config.rates.control_hz:g} Hz, physics {config.rates.physics_hz:g} Hz",
    ]
    return "\n".join(lines)


def summary(result: SimResult, metrics=None, rows: int | None = None) -> dict:
    """Exit status, metrics (computed from ``result`` unless given) and versions of a run, flat (for AnyValues)."""
    from .metrics import compute

    values: dict = {"hover_twin_version": __version__, "rerun_sdk_version": rr.__version__, "mujoco_version": mujoco.__version__}
    values["status"] = result.status.value
    values["message"] = result.message
    values["rows"] = rows if rows is not None else result.first_period + result.n
    for key, value in (metrics if metrics is not None else compute(result)).as_dict().items():
        values[key] = list(value) if isinstance(value, tuple) else value
    return values


def summary_markdown(result: SimResult, values: dict) -> str:
    c = result.config
    status = result.status.value + (f" ({result.message})" if result.message else "")
    lines = [
        f"# hover_twin {values['hover_twin_version']}: {c.scenario.name}, {c.scenario.duration:g} s",
        "",
        f"- **status: {status}**",
        f"- initial Euler angles {_fmt(c.scenario.initial_euler_deg)} deg, seed {c.sensor.seed}",
        f"- Lambda = {_diag(c.input_gain_mismatch)}",
        "",
        "| metric | value |",
        "|---|---|",
    ]
    skip = {"hover_twin_version", "rerun_sdk_version", "mujoco_version", "status", "message"}
    for key, value in values.items():
        if key not in skip:
            text = ", ".join(_fmt(float(v)) for v in value) if isinstance(value, list) else _fmt(value)
            lines.append(f"| {key} | {text} |")
    lines += ["", f"rerun-sdk {values['rerun_sdk_version']}, mujoco {values['mujoco_version']}"]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# the sink


@dataclass(frozen=True)
class Scene:
    """What the sink needs from the compiled model, and the static content built from it once."""

    frame_path: str
    frame_pos: np.ndarray  # (3,) float32, the pivot in the world
    rotors: tuple  # per rotor: (entity path, translation (3,) float32, unit hinge axis (3,), rest quat_wxyz or None)
    static: tuple  # (entity path, archetype) pairs, logged static


@lru_cache(maxsize=16)
def scene(plant, config: RunConfig) -> Scene:
    """The 3D test bed, series styles and configuration metadata of a (plant, config), built once."""
    m = plant.model
    paths = body_paths(m)
    frame_id = int(m.body(FRAME_BODY).id)
    frame_path = paths[frame_id]
    rotor_ids = [int(m.body(f"rotor{i}").id) for i in range(1, 5)]
    rotors = []
    for b in rotor_ids:
        joint = int(m.body_jntadr[b])
        axis = np.array(m.jnt_axis[joint] if m.body_jntnum[b] > 0 else (0.0, 0.0, 1.0), dtype=float)
        body_quat = np.asarray(m.body_quat[b], dtype=float)  # wxyz, rest orientation in the frame
        rest = None if np.allclose(body_quat, (1.0, 0.0, 0.0, 0.0)) else body_quat
        rotors.append((paths[b], np.asarray(m.body_pos[b], dtype=np.float32), axis / np.linalg.norm(axis), rest))
    origins = []  # thrust arrows start at the thrust sites, lifted above the propeller tops
    for i, b in enumerate(rotor_ids, start=1):
        site = np.array(m.site_pos[m.site(f"thrust{i}").id], dtype=float)
        tops = [m.geom_pos[g][2] + m.geom_size[g][2] for g in range(m.ngeom) if m.geom_bodyid[g] == b]
        site[2] += (max(tops) if tops else 0.0) + 0.005
        origins.append(site)

    static: list = [(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP)]
    for g in _visible_geoms(m):
        b = int(m.geom_bodyid[g])
        arch = geom_archetype(m, g)
        if arch is not None:
            static.append((f"{STAND if b == 0 else paths[b]}/{rr.escape_entity_path_part(m.geom(g).name or f'geom{g}')}", arch))
    for b in range(1, m.nbody):  # bodies without a joint (none in hover.xml): their pose once
        if m.body_jntnum[b] == 0 and b != frame_id and b not in rotor_ids:
            static.append((paths[b], rr.Transform3D(translation=m.body_pos[b], quaternion=rr.Quaternion(xyzw=quat.to_xyzw(m.body_quat[b])))))
    static.append((DESIRED, rr.TransformAxes3D(0.3)))
    for g in _visible_geoms(m):
        if m.geom_bodyid[g] == frame_id and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            ghost = rr.Boxes3D(
                half_sizes=[np.asarray(m.geom_size[g]) * GHOST_INFLATE + GHOST_PAD],
                centers=[m.geom_pos[g]],
                quaternions=[rr.Quaternion(xyzw=quat.to_xyzw(m.geom_quat[g]))],
                colors=[GHOST_RGBA],
                fill_mode=rr.components.FillMode.Solid,
            )
            static.append((f"{DESIRED}/ghost/{rr.escape_entity_path_part(m.geom(g).name or f'geom{g}')}", ghost))
    static.append(
        (
            f"{frame_path}/thrust",
            # no static vectors: static data would hide the per-row ones
            rr.Arrows3D.from_fields(origins=np.array(origins), colors=[(235, 180, 0)] * 4, radii=[0.006], labels=["F1", "F2", "F3", "F4"], show_labels=False),
        )
    )

    def style(entity: str, names, colors, widths=None):
        static.append((entity, rr.SeriesLines(names=list(names), colors=list(colors), widths=widths)))

    for axis in AXES:
        style(ATTITUDE[axis], ATTITUDE_SERIES, [_BLUE, _ORANGE, _GREY], [2.0, 2.0, 1.0])
    style(ERROR_ANGLE, ["error angle"], [_RED])
    style(ERROR_EV, ["e_v1", "e_v2", "e_v3"], _TRIPLE)
    style(VOLTAGE, [f"V{i}" for i in range(1, 5)], _QUAD)
    refs = ["bias V_b"] + (["limit V_max"] if math.isfinite(config.actuator.max_voltage) else [])
    style(VOLTAGE_REF, refs, [(90, 90, 90), (0, 0, 0)][: len(refs)], [1.0] * len(refs))
    style(ROTOR_SPEED, [f"rotor {i}" for i in range(1, 5)], _QUAD)
    for prefix, entity in CONTROLLER.items():
        label = "e_f" if prefix == "ef" else prefix
        style(entity, [f"{label}{i}" for i in (1, 2, 3)], _TRIPLE)

    static.append((META_CONFIG, rr.TextDocument(to_toml(config), media_type=rr.MediaType.TEXT)))
    static.append((META_PARAMETERS, rr.TextDocument(parameters_markdown(config), media_type=rr.MediaType.MARKDOWN)))
    static.append((META_PARAMETERS, rr.AnyValues(**parameters(config))))
    static.append((META_SUMMARY, rr.TextDocument(f"# hover_twin {__version__}\n\nrun in progress", media_type=rr.MediaType.MARKDOWN)))
    return Scene(frame_path, np.asarray(m.body_pos[frame_id], dtype=np.float32), tuple(rotors), tuple(static))


class _Arrow:
    """A ready pyarrow array as a ComponentBatchLike (the protocol ``rr.ComponentColumn`` wraps)."""

    __slots__ = ("array",)

    def __init__(self, array: pa.Array):
        self.array = array

    def as_arrow_array(self) -> pa.Array:
        return self.array


@lru_cache(maxsize=None)
def _descriptor(component: str) -> rr.ComponentDescriptor:
    """The full descriptor (archetype, component type) of e.g. ``"Transform3D:quaternion"``."""
    samples = {
        "Transform3D": lambda: rr.Transform3D.columns(translation=[[0.0, 0.0, 0.0]], quaternion=[[0.0, 0.0, 0.0, 1.0]]),
        "Arrows3D": lambda: rr.Arrows3D.columns(vectors=[[0.0, 0.0, 1.0]]),
        "Scalars": lambda: rr.Scalars.columns(scalars=[0.0]),
    }
    for column in samples[component.split(":")[0]]():
        if column.component_descriptor().component == component:
            return column.component_descriptor()
    raise KeyError(component)


_F32 = pa.field("item", pa.float32(), nullable=False)


def _time_column(seconds) -> rr.TimeColumn:
    """``sim_time`` for times in seconds, rounded to whole nanoseconds (Rerun would truncate floats:
    2.05 s would become 2.049999999 s)."""
    ns = np.round(np.asarray(seconds, dtype=np.float64) * 1e9).astype(np.int64)
    return rr.TimeColumn(TIMELINE, duration=ns.astype("timedelta64[ns]"))


@lru_cache(maxsize=64)
def _offsets(rows: int, per_row: int) -> np.ndarray:
    return np.arange(0, rows * per_row + 1, per_row, dtype=np.int32)


def _multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamilton product of (n, 4) quat_wxyz arrays."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.column_stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def _owned(values, dtype) -> np.ndarray:
    """A C-contiguous array of ``dtype`` that nothing else writes to.

    pyarrow wraps numpy memory without a copy and Rerun encodes the chunk later, on its own
    thread: an array handed over must never change afterwards (a reused buffer would turn up as
    the last values written into it).
    """
    a = np.asarray(values)
    if a.dtype != dtype or not a.flags.c_contiguous or not a.flags.owndata:
        a = np.array(a, dtype=dtype, order="C", copy=True)
    return a


def _vector_column(component: str, values: np.ndarray, per_row: int = 1) -> rr.ComponentColumn:
    """(n * per_row, d) float vectors as a column of n rows of ``per_row`` fixed-size float32 lists.

    The same arrow layout as ``rr.Transform3D.columns`` etc. build, at a third of the cost. ``values``
    must not be written to afterwards if it is already float32 and contiguous (see :func:`_owned`).
    """
    d = values.shape[-1]
    flat = pa.array(_owned(values, np.float32).reshape(-1))
    batch = pa.FixedSizeListArray.from_arrays(flat, type=pa.list_(_F32, d))
    return rr.ComponentColumn(_descriptor(component), _Arrow(batch), offsets=_offsets(len(batch) // per_row, per_row))


def _scalar_column(values: np.ndarray) -> rr.ComponentColumn:
    """(n,) or (n, k) float64 as n rows of k scalars (``rr.Scalars.columns`` layout)."""
    values = _owned(values, np.float64)
    n = values.shape[0]
    k = values.size // n if n else 1
    return rr.ComponentColumn(_descriptor("Scalars:scalars"), _Arrow(pa.array(values.reshape(-1))), offsets=_offsets(n, k))


class RecordingSink:
    """Sends a run to a recording stream column-wise, as a chunk observer of ``simulate``.

    ``sink(chunk, k0, k1)`` is called by ``simulate(..., on_chunk=sink)`` after each chunk with a
    result holding the run's rows k0..k1-1 (row k at ``raw[k - first_period]``; a result holding all
    rows from 0 works too). The sink sends the rows [sent, k1) that are new since its last send, one
    ``send_columns`` per entity, once ``batch_s`` of simulated time are pending or ``latency_s`` of
    wall time have passed (``batch_s=0``: every chunk at once); rows not yet due are copied, so at
    most one batch (plus one chunk) is held. ``finish(result)`` sends the rest, the events, the exit
    status and the summary. Static content (model, styles, configuration) is sent on creation.
    SIGINT/SIGTERM are held while a batch is being sent, so an interrupt never splits one.
    """

    def __init__(
        self,
        rec: rr.RecordingStream,
        config: RunConfig,
        *,
        plant=None,
        batch_s: float = DEFAULT_BATCH_S,
        latency_s: float = DEFAULT_LATENCY_S,
        send_blueprint: bool = False,
    ):
        if plant is None:
            from .simulate import cached_plant

            plant = cached_plant(config.plant, config.rates)
        self.rec = rec
        self.config = config
        self.scene = scene(plant, config)
        self.dt = config.rates.control_dt
        self.batch_rows = max(1, int(round(batch_s / self.dt))) if batch_s > 0 else 1
        self.latency_s = latency_s
        self.max_rows = max(self.batch_rows, int(round(DEFAULT_BATCH_S / self.dt)))  # rows per send_columns at most
        self.sent = 0  # run rows [0, sent) are out
        self.buffered_to = 0  # rows [sent, buffered_to) are in ``pending``
        self.pending: list[tuple[int, np.ndarray, np.ndarray]] = []  # (first row, raw rows, quat_des rows)
        self.signals: tuple[str, ...] | None = None
        self._constants: dict = {}  # translation columns of fixed joints' bodies, by (entity, rows)
        self.signal_cols: dict = {}
        self.metrics = MetricsAccumulator(config)  # the summary metrics, from the rows as they are sent
        self.events_sent = 0
        self.finished = False
        p, a = config.plant, config.actuator
        self.thrust_per_V2 = p.thrust_coef * p.voltage_const**2  # F = b (Kv V)^2
        self.refs = np.array([a.bias_voltage] + ([a.max_voltage] if math.isfinite(a.max_voltage) else []))
        if send_blueprint:
            rec.send_blueprint(blueprint(), make_active=False, make_default=True)
        for entity, archetype in self.scene.static:
            rec.log(entity, archetype, static=True, strict=True)
        self.last_send = time.perf_counter()

    # -- rows -------------------------------------------------------------------------------
    # The observer contract of simulate: each call gets a result holding (at least) the run's rows
    # k0..k1-1, row k at raw[k - first_period]. Rows not yet due are copied into ``pending``.

    def __call__(self, chunk: SimResult, k0: int, k1: int) -> None:
        self._take(chunk, k0, k1)
        due = self.buffered_to - self.sent >= self.batch_rows or time.perf_counter() - self.last_send >= self.latency_s
        if due:
            self.flush(chunk)
        elif self.pending:  # the run may reuse its table for the next chunk: keep a copy
            k, raw, q_des = self.pending[-1]
            if raw.base is not None or q_des.base is not None:
                self.pending[-1] = (k, raw.copy(), q_des.copy())

    def _take(self, result: SimResult, k0: int, k1: int) -> None:
        first = result.first_period
        k0 = max(k0, first, self.buffered_to)
        k1 = min(k1, first + result.n)
        if k1 <= k0:
            return
        if k0 > self.buffered_to:  # rows the sink never saw (cannot happen with simulate): skip them
            self.flush(None)
            self.sent = self.buffered_to = k0
        if self.signals is None:
            self.signals = tuple(result.controller_signals)
            self.signal_cols = {prefix: _signal_columns(self.signals, prefix) for prefix in CONTROLLER}
        self.pending.append((k0, result.raw[k0 - first : k1 - first], result.quat_des_wxyz[k0 - first : k1 - first]))
        self.buffered_to = k1

    def flush(self, current: SimResult | None = None) -> None:
        """Send every pending row and the new events now (in batches of at most ``max_rows``)."""
        with interrupts_deferred():
            if self.pending:
                # a single piece due at once goes straight from the run's table, without a copy
                if len(self.pending) == 1:
                    k0, raw, q_des = self.pending[0]
                else:
                    k0 = self.pending[0][0]
                    raw = np.concatenate([piece[1] for piece in self.pending])
                    q_des = np.concatenate([piece[2] for piece in self.pending])
                for i in range(0, raw.shape[0], self.max_rows):
                    self._send_rows(k0 + i, raw[i : i + self.max_rows], q_des[i : i + self.max_rows])
                    self.sent = k0 + min(i + self.max_rows, raw.shape[0])
                self.pending = []
            if current is not None:
                self._send_events(current)
        self.last_send = time.perf_counter()

    def _send_rows(self, a: int, raw: np.ndarray, q_des: np.ndarray) -> None:
        send, sc, n = self.rec.send_columns, self.scene, raw.shape[0]
        index = [_time_column(np.arange(a, a + n) * self.dt)]
        q = raw[:, COL_QUAT]
        volts = raw[:, COL_VOLTAGE]

        # 3D: poses (translation per row too: a Transform3D row replaces the whole transform)
        pivot = self._constant_translation(sc.frame_path, sc.frame_pos, n)
        send(sc.frame_path, index, [pivot, _vector_column("Transform3D:quaternion", quat.to_xyzw(q))], strict=True)
        send(DESIRED, index, [pivot, _vector_column("Transform3D:quaternion", quat.to_xyzw(q_des))], strict=True)
        half = (0.5 * SPIN_DISPLAY_SCALE) * raw[:, COL_ROTOR_ANGLE]
        sin_half, cos_half = np.sin(half), np.cos(half)
        for i, (path, pos, axis, rest) in enumerate(sc.rotors):
            xyzw = np.empty((n, 4), dtype=np.float32)  # a new buffer per send: Rerun reads it later
            xyzw[:, :3] = sin_half[:, i : i + 1] * axis
            xyzw[:, 3] = cos_half[:, i]
            if rest is not None:  # body pose = rest orientation (x) hinge rotation
                spin = np.column_stack([xyzw[:, 3], xyzw[:, :3]]).astype(float)
                xyzw = quat.to_xyzw(_multiply(np.broadcast_to(rest, spin.shape), spin)).astype(np.float32)
            send(path, index, [self._constant_translation(path, pos, n), _vector_column("Transform3D:quaternion", xyzw)], strict=True)
        vectors = np.zeros((n, 4, 3), dtype=np.float32)
        vectors[:, :, 2] = (THRUST_ARROW_M_PER_N * self.thrust_per_V2) * volts * volts
        send(f"{sc.frame_path}/thrust", index, [_vector_column("Arrows3D:vectors", vectors.reshape(-1, 3), per_row=4)], strict=True)

        # time series, derived through a SimResult of the batch: the same formulas as the result's,
        # and the metrics accumulator reuses them
        batch = SimResult(config=self.config, raw=raw, controller_signals=self.signals, quat_des_wxyz=q_des, first_period=a)
        # (axis, row, series): each axis's [actual, desired, measured] block contiguous
        angles = np.stack([batch.euler_deg, batch.euler_des_deg, batch.euler_meas_deg], axis=0).transpose(2, 1, 0).copy()
        for i, axis in enumerate(AXES):
            send(ATTITUDE[axis], index, [_scalar_column(angles[i])], strict=True)
        send(ERROR_ANGLE, index, [_scalar_column(batch.error_angle_deg)], strict=True)
        send(ERROR_EV, index, [_scalar_column(batch.e_v)], strict=True)
        send(VOLTAGE, index, [_scalar_column(volts)], strict=True)
        send(ROTOR_SPEED, index, [_scalar_column(raw[:, COL_ROTOR_SPEED])], strict=True)
        for prefix, entity in CONTROLLER.items():
            cols = self.signal_cols.get(prefix)
            if cols is not None:
                send(entity, index, [_scalar_column(raw[:, cols])], strict=True)
        ends = np.array(sorted({a, a + n - 1}))
        send(VOLTAGE_REF, [_time_column(ends * self.dt)], [_scalar_column(np.tile(self.refs, (len(ends), 1)))], strict=True)
        if self.metrics is not None:
            if self.metrics.rows == a:
                self.metrics.update(batch)
            else:  # a gap: the run's own rows will have to do
                self.metrics = None

    def _constant_translation(self, path: str, pos: np.ndarray, n: int) -> rr.ComponentColumn:
        key = (path, n)
        column = self._constants.get(key)
        if column is None:
            if len(self._constants) > 64:
                self._constants.clear()
            column = self._constants[key] = _vector_column("Transform3D:translation", np.broadcast_to(pos, (n, 3)))
        return column

    def _send_events(self, result: SimResult) -> None:
        new = result.events[self.events_sent :]
        if not new:
            return
        status_prefix = f"{result.status.value}:"
        levels = [_status_level(result.status) if text.startswith(status_prefix) else rr.TextLogLevel.WARN for _, text in new]
        self.rec.send_columns(
            EVENTS,
            indexes=[_time_column([t for t, _ in new])],
            columns=rr.TextLog.columns(text=[text for _, text in new], level=levels),
            strict=True,
        )
        self.events_sent = len(result.events)

    def finish(self, result: SimResult) -> None:
        """Send the rest (rows of ``result`` not seen yet too), the exit status and the summary. Once."""
        if self.finished:
            return
        self._take(result, 0, result.first_period + result.n)
        self.flush(result)
        with interrupts_deferred():
            t_end = self.sent * self.dt
            if not any(text.startswith(f"{result.status.value}:") for _, text in result.events):
                text = f"exit status: {result.status.value}" + (f" ({result.message})" if result.message else "") + f" after {t_end:g} s"
                self.rec.send_columns(
                    EVENTS,
                    indexes=[_time_column([t_end])],
                    columns=rr.TextLog.columns(text=[text], level=[_status_level(result.status)]),
                    strict=True,
                )
            metrics = result.summary  # a streamed run's running summary
            if metrics is None and self.metrics is not None and self.metrics.rows == self.sent:
                metrics = self.metrics.result()  # else computed from the result's rows
            values = summary(result, metrics, rows=self.sent)
            self.rec.log(META_SUMMARY, rr.TextDocument(summary_markdown(result, values), media_type=rr.MediaType.MARKDOWN), static=True, strict=True)
            self.rec.log(META_SUMMARY, rr.AnyValues(**values), static=True, strict=True)
        self.finished = True


def _status_level(status: ExitStatus) -> str:
    if status is ExitStatus.COMPLETED:
        return rr.TextLogLevel.INFO
    if status is ExitStatus.INTERRUPTED:
        return rr.TextLogLevel.WARN
    return rr.TextLogLevel.ERROR


def _signal_columns(signals: tuple[str, ...], prefix: str) -> list[int] | None:
    """Raw-table columns of the controller signals prefix1..prefix3, or None if the controller lacks them."""
    names = [f"{prefix}{i}" for i in (1, 2, 3)]
    if not all(name in signals for name in names):
        return None
    return [COL_CONTROLLER + signals.index(name) for name in names]


def log_result(rec: rr.RecordingStream, result: SimResult, *, plant=None, send_blueprint: bool = True) -> RecordingSink:
    """Log a finished run to ``rec``: static content, every row column-wise, events and summary."""
    sink = RecordingSink(rec, result.config, plant=plant, send_blueprint=send_blueprint)
    sink.finish(result)
    return sink


# --------------------------------------------------------------------------------------------
# sinks for the command line


def rerun_binary() -> str | None:
    """The ``rerun`` CLI/viewer binary that rerun-sdk installs (``$RERUN_CLI_PATH`` first), or None."""
    if os.environ.get("RERUN_CLI_PATH"):
        return os.environ["RERUN_CLI_PATH"]
    try:
        import rerun_cli

        bundled = Path(rerun_cli.__file__).resolve().parent / "rerun"
        if bundled.is_file():
            return str(bundled)
    except ImportError:
        pass
    return shutil.which("rerun")


def grpc_url(text: str | None) -> str:
    """A gRPC proxy URL from ``--connect``'s argument: none = the default, a port = on 127.0.0.1."""
    if text is None or text == "":
        return DEFAULT_GRPC_URL
    if text.isdigit():
        port = int(text)
        if not 0 < port < 65536:
            raise RecordingError(f"--connect: port out of range: {text}")
        return f"rerun+http://127.0.0.1:{port}/proxy"
    try:
        rr.GrpcSink(text)
    except Exception as exc:
        raise RecordingError(f"--connect: {str(exc).splitlines()[0]}") from None
    return text


def check_reachable(url: str, timeout_s: float = 2.0, flag: str = "--connect") -> None:
    """Fail before simulating if nothing listens at the URL's host and port."""
    parsed = urllib.parse.urlsplit(url.replace("rerun+", "", 1).replace("rerun://", "https://", 1))
    host = parsed.hostname or "127.0.0.1"
    try:
        port = parsed.port or (443 if parsed.scheme == "https" else 80)
    except ValueError:
        raise RecordingError(f"{flag}: bad port in {url}") from None
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        raise RecordingError(f"{flag}: no Rerun server at {url} ({exc.strerror or exc})") from None


SPAWN_PORT = 9876  # where ``--spawn`` starts the viewer (Rerun's default)


def spawn_viewer(rec: rr.RecordingStream, port: int | None = None) -> str:
    """Start a Rerun viewer listening on ``port`` (reused if one runs there); return its proxy URL."""
    port = SPAWN_PORT if port is None else port
    try:
        rr.spawn(port=port, connect=False, executable_path=rerun_binary(), recording=rec)
    except Exception as exc:
        raise RecordingError(f"--spawn: cannot start the viewer: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    try:  # rr.spawn waits for the port a few seconds and only warns: a viewer without a display dies
        check_reachable(url, timeout_s=1.0, flag="--spawn")
    except RecordingError:
        raise RecordingError(f"--spawn: the viewer did not start listening on port {port} (no display?)") from None
    return url


@contextlib.contextmanager
def open_recording(
    config: RunConfig,
    *,
    rrd: Path | str | None = None,
    spawn: bool = False,
    connect: str | None = None,
    plant=None,
    recording_id: str | uuid.UUID | None = None,
    batch_s: float = DEFAULT_BATCH_S,
    latency_s: float = DEFAULT_LATENCY_S,
    flush_timeout_s: float = 30.0,
) -> Iterator[RecordingSink]:
    """A recording stream with the requested sinks and the default blueprint; yields its sink.

    ``rrd``: the recording goes to a temporary file beside ``rrd`` that is renamed onto it only after
    the stream is closed (footer written): a crash never leaves a half file under the final name.
    The block ending normally or by KeyboardInterrupt (what was sent is a valid recording) keeps
    the file; any other exception removes it. Interrupts are held while the file is closed.
    ``spawn``: start a viewer and stream to it. ``connect``: a gRPC proxy URL to stream to.
    ``plant``: the compiled model the run uses (default: the one ``simulate`` would build).
    """
    rrd = Path(rrd) if rrd is not None else None
    tmp: Path | None = None
    if rrd is not None:
        fd, name = tempfile.mkstemp(prefix=f".{rrd.name}.", suffix=".part", dir=rrd.parent if str(rrd.parent) else ".")
        os.close(fd)
        tmp = Path(name)
    rec = None
    try:
        rec = new_recording(config, recording_id=recording_id)
        urls = []
        if spawn:
            urls.append(spawn_viewer(rec))
        if connect is not None:
            urls.append(grpc_url(connect))
        sinks = [rr.FileSink(str(tmp))] if tmp is not None else []
        sinks += [rr.GrpcSink(url) for url in dict.fromkeys(urls)]  # no duplicate sinks
        rec.set_sinks(*sinks, default_blueprint=blueprint())
        sink = RecordingSink(rec, config, plant=plant, batch_s=batch_s, latency_s=latency_s)
        yield sink
    except BaseException as exc:
        keep = isinstance(exc, KeyboardInterrupt)
        with interrupts_deferred():
            if rec is not None:
                rec.disconnect()
            if tmp is not None:
                if keep and rrd is not None:
                    publish(tmp, rrd)
                else:
                    with contextlib.suppress(FileNotFoundError):
                        os.unlink(tmp)
        raise
    else:
        with interrupts_deferred():
            if urls:
                _flush_quietly(rec, flush_timeout_s)
            rec.disconnect()  # closes the file: footer written
            if tmp is not None:
                publish(tmp, rrd)


def _flush_quietly(rec: rr.RecordingStream, timeout_s: float) -> None:
    try:
        rec.flush(timeout_sec=timeout_s)
    except Exception as exc:  # a viewer that went away must not cost the run's files
        print(f"hover-twin: warning: streaming: {str(exc).splitlines()[0] if str(exc) else exc}", file=sys.stderr)


def is_rrd(path: Path | str) -> bool:
    """Whether ``path`` starts like a Rerun recording (magic ``RRF``)."""
    try:
        with open(path, "rb") as f:
            return f.read(3) == b"RRF"
    except OSError:
        return False


def record_run(config: RunConfig, *, plant=None, **sinks) -> SimResult:
    """Simulate ``config`` and record it (``rrd=``, ``spawn=``, ``connect=`` as in :func:`open_recording`)."""
    from .simulate import simulate

    with open_recording(config, plant=plant, **sinks) as sink:
        result = simulate(config, plant=plant, on_chunk=sink)
        sink.finish(result)
    return result


def launch_viewer(argv: list[str]) -> int:
    """Run the viewer binary with ``argv`` and wait for it (a seam for tests)."""
    return subprocess.call(argv)


def view(path: Path | str) -> int:
    """Open a recording in the Rerun viewer; returns the viewer's exit code."""
    path = Path(path)
    if not path.exists():
        raise RecordingError(f"view: no such file: {path}")
    if path.is_dir():
        raise RecordingError(f"view: {path} is a directory")
    if not is_rrd(path):
        raise RecordingError(f"view: {path} is not a Rerun recording (.rrd)")
    binary = rerun_binary()
    if binary is None:
        raise RecordingError("view: the Rerun viewer is not installed (it comes with rerun-sdk)")
    if sys.platform.startswith("linux") and not any(os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")):
        raise RecordingError(f"view: no display here (DISPLAY and WAYLAND_DISPLAY unset); try: rerun --web-viewer {path}")
    return launch_viewer([binary, str(path)])


def measure_recording_overhead(config: RunConfig | None = None, *, repeats: int = 5, folder: Path | str | None = None) -> dict:
    """Wall time of a run with an .rrd recording against the same run without; medians of ``repeats``.

    Returns ``overhead_fraction`` (median recorded / median plain - 1), ``file_bytes`` (size of the
    .rrd), the two medians ``plain_s`` and ``recorded_s``, and ``repeats``.
    """
    from .simulate import cached_plant, simulate

    config = config if config is not None else RunConfig()
    cached_plant(config.plant, config.rates)
    simulate(config)  # warm up: model compile, lookup tables, imports
    plain, recorded = [], []
    size = 0
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        record_run(config, rrd=Path(tmp) / "warmup.rrd")  # warm up rerun
        for i in range(repeats):
            # a new file each time: renaming onto an existing file makes ext4 write it out at once
            # (auto_da_alloc), a cost of overwriting, not of recording
            path = Path(tmp) / f"run{i}.rrd"
            start = time.perf_counter()
            simulate(config)
            plain.append(time.perf_counter() - start)
            start = time.perf_counter()
            record_run(config, rrd=path)
            recorded.append(time.perf_counter() - start)
            size = os.path.getsize(path)
    plain_s, recorded_s = statistics.median(plain), statistics.median(recorded)
    return {
        "overhead_fraction": recorded_s / plain_s - 1.0,
        "file_bytes": size,
        "plain_s": plain_s,
        "recorded_s": recorded_s,
        "repeats": repeats,
    }

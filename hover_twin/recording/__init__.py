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
``voltage/reference``    the controller's bias (V_b; the LQR's V_bias), limit V_max  V
                         (V_max omitted when infinite)
``controller/u``         u1, u2, u3 (virtual input, eqs. 5 and 30-31)                V^2
``controller/p``         p1, p2, p3 (filter state, eqs. 17-18)                       1
``controller/eta``       eta1, eta2, eta3 (filter state, eqs. 17-18)                 1
``controller/e_f``       ef1, ef2, ef3 (filtered error, eq. 19)                      1
``rotors/speed``         rotor 1..4 speed relative to the frame about z_B            rad/s
``disturbance/torque_B`` tau_x, tau_y, tau_z: the external torque on the frame in    N m
                         body axes at t_k (only for a run with a [disturbance])
``events``               TextLog: "a motor reached V_max", the exit status           -
=======================  ==========================================================  =========

The ``controller/*`` entities are logged only for the signals the run's controller has: the
paper's p, eta, e_f above, or the LQR's ``controller/angles``, ``controller/rates`` and
``controller/reference`` (its SIGNAL_GROUPS); the parameters document shows the controller's own
parameters (the paper's gains, B_hat, Lambda; the LQR's K, Q, R, V_bias, filter, rate limit).

Metadata (all static):

=========================  ===================================================================
``metadata/config``        TextDocument: the effective configuration as TOML (config.to_toml)
``metadata/parameters``    TextDocument (markdown): the plant, B, the controller's own parameters
                           (the paper's gains, B_hat, Lambda; the LQR's K, Q, R, ...), limits;
                           plus AnyValues with the same numbers
``metadata/summary``       TextDocument (markdown): exit status, metrics, versions; plus
                           AnyValues (hover_twin_version, rerun_sdk_version, mujoco_version,
                           status, message, rows, every field of metrics.Metrics); written when
                           the run ends ("run in progress" until then)
=========================  ===================================================================

A default blueprint goes with the recording (:func:`blueprint`): the 3D view large on the left
with the event log under it, and on the right tabs "Attitude", "Error", "Voltages",
"Controller", "Run info".

Modules: :mod:`.layout` (entity paths, colours, series styles, blueprint), :mod:`.scene` (the 3D
test bed from the compiled model), :mod:`.metadata` (configuration, parameters, summary),
:mod:`.columns` (Arrow columns and record batches), :mod:`.sink` (:class:`RecordingSink`,
:func:`log_result`), :mod:`.transport` (files, viewers, gRPC; :func:`open_recording`,
:func:`record_run`, :func:`view`).

Python use::

    rec = new_recording(result.config)
    rec.save("run.rrd")                  # or rec.connect_grpc(url), rec.spawn(), ...
    log_result(rec, result)              # a finished SimResult, column-wise, with the blueprint
    rec.disconnect()                     # writes the footer

or live, as a chunk observer of :func:`~hover_twin.core.simulation.simulate`::

    with open_recording(config, rrd="run.rrd", connect=DEFAULT_GRPC_URL) as sink:
        result = simulate(config, on_chunk=sink, chunk_periods=sink.chunk_periods)
        sink.finish(result)

Bulk data goes out column-wise only: per batch, one Arrow record batch holding every per-period
entity, split by Rerun into one chunk per entity (the same chunks as one ``send_columns`` per
entity). :class:`RecordingSink` sends the rows that are new since its last send whenever
``batch_s`` (5 s) of simulated time have accumulated or ``latency_s`` (0.25 s) of wall time have
passed, so a live viewer updates while the run goes on and the sink holds at most one batch of
rows whatever the duration.

Cost: see ``scripts/bench_recording.py`` (``measure_recording_overhead``) for the wall time a
recording adds to a run and the file size (a default 20 s run: about 6.2 MB).
"""

from __future__ import annotations

from . import transport
from .layout import (
    APPLICATION_ID,
    ATTITUDE,
    ATTITUDE_SERIES,
    AXES,
    CONTROLLER_U,
    controller_entity,
    DESIRED,
    DISTURBANCE,
    ERROR_ANGLE,
    ERROR_EV,
    EVENTS,
    FRAME_BODY,
    META_CONFIG,
    META_PARAMETERS,
    META_SUMMARY,
    ROTOR_SPEED,
    SPIN_DISPLAY_SCALE,
    STAND,
    THRUST_ARROW_M_PER_N,
    TIMELINE,
    VOLTAGE,
    VOLTAGE_REF,
    WORLD,
    blueprint,
    series_styles,
)
from .metadata import parameters, parameters_markdown, summary, summary_markdown
from .scene import Scene, body_paths, geom_archetype, scene
from .sink import DEFAULT_BATCH_S, DEFAULT_LATENCY_S, RecordingSink, log_result, new_recording
from .transport import (
    DEFAULT_GRPC_URL,
    RecordingError,
    check_reachable,
    grpc_url,
    is_rrd,
    open_recording,
    record_run,
    rerun_binary,
    spawn_viewer,
    view,
)

# Settings that transport's functions read at call time (SPAWN_PORT, launch_viewer) live in
# :mod:`.transport` only: set them there.

__all__ = [
    "APPLICATION_ID",
    "ATTITUDE",
    "ATTITUDE_SERIES",
    "AXES",
    "CONTROLLER_U",
    "controller_entity",
    "DEFAULT_BATCH_S",
    "DEFAULT_GRPC_URL",
    "DEFAULT_LATENCY_S",
    "DESIRED",
    "DISTURBANCE",
    "ERROR_ANGLE",
    "ERROR_EV",
    "EVENTS",
    "FRAME_BODY",
    "META_CONFIG",
    "META_PARAMETERS",
    "META_SUMMARY",
    "ROTOR_SPEED",
    "SPIN_DISPLAY_SCALE",
    "STAND",
    "THRUST_ARROW_M_PER_N",
    "TIMELINE",
    "VOLTAGE",
    "VOLTAGE_REF",
    "WORLD",
    "RecordingError",
    "RecordingSink",
    "Scene",
    "blueprint",
    "body_paths",
    "check_reachable",
    "geom_archetype",
    "grpc_url",
    "is_rrd",
    "log_result",
    "new_recording",
    "open_recording",
    "parameters",
    "parameters_markdown",
    "record_run",
    "rerun_binary",
    "scene",
    "series_styles",
    "spawn_viewer",
    "summary",
    "summary_markdown",
    "view",
]

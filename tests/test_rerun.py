"""Rerun recordings: file validity, entities and values, blueprint, metadata, streaming, interrupts."""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.util
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from hover_twin import __version__, cli, quat, recording
from hover_twin.config import to_toml
from hover_twin.metrics import compute
from hover_twin.params import DisturbanceParams, RunConfig, ScenarioParams
from hover_twin.plant import ROTOR_SPIN_SIGNS
from hover_twin.recording import transport
from hover_twin.result import ExitStatus
from hover_twin.core.simulation import simulate

ROOT = Path(__file__).resolve().parent.parent
RERUN_CLI = Path(sys.executable).parent / "rerun"  # the wrapper rerun-sdk installs beside python
SHORT = RunConfig(scenario=ScenarioParams(duration=2.0))

SCALAR_ENTITIES = {  # entity: number of series per row
    recording.ATTITUDE["roll"]: 3,
    recording.ATTITUDE["pitch"]: 3,
    recording.ATTITUDE["yaw"]: 3,
    recording.ERROR_ANGLE: 1,
    recording.ERROR_EV: 3,
    recording.VOLTAGE: 4,
    recording.ROTOR_SPEED: 4,
    recording.CONTROLLER_U: 3,
    recording.controller_entity("p"): 3,
    recording.controller_entity("eta"): 3,
    recording.controller_entity("e_f"): 3,
}
POSE_ENTITIES = ["world/hover", recording.DESIRED] + [f"world/hover/rotor{i}" for i in range(1, 5)]
PER_PERIOD_ENTITIES = list(SCALAR_ENTITIES) + POSE_ENTITIES + ["world/hover/thrust"]


# ---------------------------------------------------------------------------------------------
# reading a recording back


class Recording:
    """The chunks of an .rrd's recording store, by entity path (without the leading slash)."""

    def __init__(self, path: Path, store=None):
        reader = RrdReader(path)
        self.reader = reader
        self.static: dict[str, list[pa.RecordBatch]] = {}
        self.temporal: dict[str, list[pa.RecordBatch]] = {}
        for chunk in reader.stream(store=store).to_chunks():
            entity = chunk.entity_path.lstrip("/")
            (self.static if chunk.is_static else self.temporal).setdefault(entity, []).append(chunk.to_record_batch())

    def entities(self) -> set[str]:
        return set(self.static) | set(self.temporal)

    def _column(self, entity: str, component: str) -> tuple[np.ndarray, pa.Array]:
        batches = [b for b in self.temporal[entity] if component in b.schema.names and "sim_time" in b.schema.names]
        times = np.concatenate([b.column("sim_time").cast(pa.int64()).to_numpy(zero_copy_only=False) for b in batches])
        values = pa.concat_arrays([b.column(component) for b in batches])
        order = np.argsort(times, kind="stable")
        return times[order], values.take(pa.array(order))

    def times_ns(self, entity: str, component: str) -> np.ndarray:
        return self._column(entity, component)[0]

    def values(self, entity: str, component: str, width: int) -> np.ndarray:
        """(rows, width): the numbers of each row of a list<float> or list<fixed_size_list<float>> column."""
        _, values = self._column(entity, component)
        flat = values.flatten()
        if pa.types.is_fixed_size_list(flat.type):
            flat = flat.flatten()
        return flat.to_numpy(zero_copy_only=False).reshape(len(values), width)

    def static_value(self, entity: str, component: str):
        """The last static value of a component; a one-element batch comes back as its element."""
        for batch in reversed(self.static.get(entity, [])):
            if component in batch.schema.names:
                value = batch.column(component).to_pylist()[-1]
                return value[0] if isinstance(value, list) and len(value) == 1 else value
        raise KeyError(f"{entity} {component}")

    def static_field(self, entity: str, field: str):
        """An AnyValues field by its name (the column is ``<archetype>:<field>``)."""
        for batch in reversed(self.static.get(entity, [])):
            for name in batch.schema.names:
                if name.split(":")[-1] == field:
                    return self.static_value(entity, name)
        raise KeyError(f"{entity} {field}")


def _texts(r: Recording) -> list[str]:
    values = [t for b in r.temporal.get(recording.EVENTS, []) for t in b.column("TextLog:text").to_pylist()]
    return [t[0] if isinstance(t, list) else t for t in values]


def _verify(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(RERUN_CLI), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)


def _time_ns(k: np.ndarray, dt: float) -> np.ndarray:
    return np.round(np.asarray(k) * dt * 1e9).astype(np.int64)


# ---------------------------------------------------------------------------------------------
# a default run through the command line


@pytest.fixture(scope="module")
def default_rrd(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("rrd") / "default.rrd"
    assert cli.main(["run", "--rrd", str(path)]) == 0
    return path


@pytest.fixture(scope="module")
def default_recording(default_rrd) -> Recording:
    return Recording(default_rrd)


@pytest.fixture(scope="module")
def default_result():
    return simulate(RunConfig())  # deterministic: the same rows as the command's run


def test_default_rrd_passes_rerun_verify_and_leaves_no_temporary_file(default_rrd):
    assert RERUN_CLI.exists(), f"rerun CLI not found beside {sys.executable}"
    done = _verify(default_rrd)
    assert done.returncode == 0, done.stdout + done.stderr
    assert [p.name for p in default_rrd.parent.iterdir()] == [default_rrd.name]
    assert default_rrd.stat().st_size < 10_000_000  # the size target for a default run
    assert default_rrd.stat().st_mode & 0o044, "the recording should be readable like any file (not 0600)"


def test_one_recording_store_with_the_application_id(default_recording):
    stores = default_recording.reader.recordings()
    assert len(stores) == 1
    assert stores[0].application_id == recording.APPLICATION_ID


def test_documented_entities_hold_one_row_per_control_period_on_sim_time(default_recording, default_result):
    r, n, dt = default_recording, default_result.n, default_result.config.rates.control_dt
    assert n == 10_000
    expected = _time_ns(np.arange(n), dt)
    for entity in SCALAR_ENTITIES:
        np.testing.assert_array_equal(r.times_ns(entity, "Scalars:scalars"), expected, err_msg=entity)
    for entity in POSE_ENTITIES:
        np.testing.assert_array_equal(r.times_ns(entity, "Transform3D:quaternion"), expected, err_msg=entity)
        np.testing.assert_array_equal(r.times_ns(entity, "Transform3D:translation"), expected, err_msg=entity)
    np.testing.assert_array_equal(r.times_ns("world/hover/thrust", "Arrows3D:vectors"), expected)
    static_geoms = {"world/stand/stand_base", "world/stand/stand_post", "world/hover/arm_x", "world/hover/arm_y", "world/hover/pivot_housing"}
    static_geoms |= {f"world/hover/housing{i}" for i in range(1, 5)} | {f"world/hover/rotor{i}/prop{i}" for i in range(1, 5)}
    assert static_geoms <= set(r.static), static_geoms - set(r.static)
    assert {recording.EVENTS, recording.VOLTAGE_REF, recording.META_CONFIG, recording.META_PARAMETERS, recording.META_SUMMARY} <= r.entities()


def test_series_values_equal_the_result_arrays(default_recording, default_result):
    r, res = default_recording, default_result
    for i, axis in enumerate(("roll", "pitch", "yaw")):
        got = r.values(recording.ATTITUDE[axis], "Scalars:scalars", 3)
        expected = np.column_stack([res.euler_deg[:, i], res.euler_des_deg[:, i], res.euler_meas_deg[:, i]])
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12, err_msg=axis)
    np.testing.assert_array_equal(r.values(recording.VOLTAGE, "Scalars:scalars", 4), res.voltage_V)
    np.testing.assert_allclose(r.values(recording.ERROR_ANGLE, "Scalars:scalars", 1)[:, 0], res.error_angle_deg, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.values(recording.ERROR_EV, "Scalars:scalars", 3), res.e_v, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(r.values(recording.CONTROLLER_U, "Scalars:scalars", 3), res.u)
    for key, prefix in (("p", "p"), ("eta", "eta"), ("e_f", "ef")):
        np.testing.assert_array_equal(r.values(recording.controller_entity(key), "Scalars:scalars", 3), res.controller_block(prefix))
    np.testing.assert_array_equal(r.values(recording.ROTOR_SPEED, "Scalars:scalars", 4), res.rotor_speed_rad_s)


def test_poses_thrust_arrows_and_spin_follow_the_result(default_recording, default_result):
    r, res = default_recording, default_result
    f32 = np.float32
    np.testing.assert_array_equal(r.values("world/hover", "Transform3D:quaternion", 4), quat.to_xyzw(res.quat_wxyz).astype(f32))
    np.testing.assert_array_equal(r.values(recording.DESIRED, "Transform3D:quaternion", 4), quat.to_xyzw(res.quat_des_wxyz).astype(f32))
    np.testing.assert_array_equal(r.values("world/hover", "Transform3D:translation", 3), np.tile(f32([0, 0, 0.5]), (res.n, 1)))
    p = res.config.plant
    thrust = p.thrust_coef * (p.voltage_const * res.voltage_V) ** 2
    vectors = r.values("world/hover/thrust", "Arrows3D:vectors", 12).reshape(res.n, 4, 3)
    np.testing.assert_array_equal(vectors[:, :, :2], 0)
    np.testing.assert_allclose(vectors[:, :, 2], recording.THRUST_ARROW_M_PER_N * thrust, rtol=1e-6)
    for i in range(4):
        xyzw = r.values(f"world/hover/rotor{i + 1}", "Transform3D:quaternion", 4).astype(float)
        np.testing.assert_array_equal(xyzw[:, :2], 0)  # about z_B only
        angle = 2 * np.unwrap(np.arctan2(xyzw[:, 2], xyzw[:, 3]), period=2 * np.pi)
        np.testing.assert_allclose(angle, recording.SPIN_DISPLAY_SCALE * res.rotor_angle_rad[:, i], rtol=0, atol=1e-5)
        # the visible spin turns the way the rotor table says (rotors 1, 3 about -z_B; 2, 4 about +z_B)
        assert np.sign(angle[-1] - angle[0]) == ROTOR_SPIN_SIGNS[i]
        assert 1.0 < abs(angle[-1] - angle[0]) / res.config.scenario.duration < 60.0  # rad/s: visible, not a blur


def test_blueprint_is_in_the_file_with_the_views(default_rrd):
    reader = RrdReader(default_rrd)
    stores = reader.blueprints()
    assert len(stores) == 1 and stores[0].application_id == recording.APPLICATION_ID
    names, kinds = set(), set()
    for chunk in reader.stream(store=stores[0]).to_chunks():
        batch = chunk.to_record_batch()
        if "ViewBlueprint:display_name" in batch.schema.names:
            names |= {v[0] if isinstance(v, list) else v for v in batch.column("ViewBlueprint:display_name").to_pylist() if v}
            kinds |= {v[0] if isinstance(v, list) else v for v in batch.column("ViewBlueprint:class_identifier").to_pylist() if v}
    assert {"3D", "TimeSeries", "TextLog", "TextDocument"} <= kinds
    assert {"Roll [deg]", "Pitch [deg]", "Yaw [deg]", "Attitude error angle [deg]"} <= names
    assert any(name.startswith("Test bed") for name in names)


def test_metadata_is_static_and_complete(default_recording, default_result):
    r = default_recording
    for entity in (recording.META_CONFIG, recording.META_PARAMETERS, recording.META_SUMMARY):
        assert entity in r.static and entity not in r.temporal, entity
    assert r.static_value(recording.META_CONFIG, "TextDocument:text") == to_toml(RunConfig())
    assert "Lambda" in r.static_value(recording.META_PARAMETERS, "TextDocument:text")
    lam = r.static_field(recording.META_PARAMETERS, "Lambda_diag")
    from hover_twin.controllers.paper_params import input_gain_mismatch

    np.testing.assert_allclose(lam, input_gain_mismatch(RunConfig()), rtol=1e-12)
    np.testing.assert_allclose(lam, (0.16655, 0.16655, 0.1), rtol=2e-4)
    assert r.static_field(recording.META_SUMMARY, "hover_twin_version") == __version__
    assert r.static_field(recording.META_SUMMARY, "status") == "completed"
    assert r.static_field(recording.META_SUMMARY, "rows") == default_result.n
    metrics = compute(default_result)
    assert math.isclose(r.static_field(recording.META_SUMMARY, "max_error_deg"), metrics.max_error_deg, rel_tol=1e-12)
    assert math.isclose(r.static_field(recording.META_SUMMARY, "rms_error_deg"), metrics.rms_error_deg, rel_tol=1e-9)
    assert "status: completed" in r.static_value(recording.META_SUMMARY, "TextDocument:text")
    # the series styling is static too: names on the attitude plots
    names = r.static_value(recording.ATTITUDE["pitch"], "SeriesLines:names")
    assert names == list(recording.ATTITUDE_SERIES)


def test_events_carry_the_exit_status(default_recording):
    texts = _texts(default_recording)
    assert any(t.startswith("exit status: completed") for t in texts), texts


def test_limit_event_is_logged_when_a_motor_saturates(tmp_path):
    config = dataclasses.replace(SHORT, actuator=dataclasses.replace(SHORT.actuator, max_voltage=8.0))
    result = recording.record_run(config, rrd=tmp_path / "sat.rrd")
    assert result.saturated.any()
    texts = _texts(Recording(tmp_path / "sat.rrd"))
    assert any("V_max" in t for t in texts), texts


def _view_names(path: Path) -> set[str]:
    reader = RrdReader(path)
    names = set()
    for chunk in reader.stream(store=reader.blueprints()[0]).to_chunks():
        batch = chunk.to_record_batch()
        if "ViewBlueprint:display_name" in batch.schema.names:
            names |= {v[0] if isinstance(v, list) else v for v in batch.column("ViewBlueprint:display_name").to_pylist() if v}
    return names


@pytest.mark.parametrize("splice", ["kernel", "refused", "absent"])
def test_an_rrd_file_is_the_same_whether_or_not_the_kernel_splices(tmp_path, monkeypatch, splice):
    """The relay moves Rerun's bytes into a regular file by splice(2); where that is refused
    (EINVAL) or missing it reads and writes, and the file is the same recording."""
    import errno

    if splice == "refused":

        def refuse(*args, **kwargs):
            raise OSError(errno.EINVAL, "Invalid argument")

        monkeypatch.setattr(os, "splice", refuse)
    elif splice == "absent":
        monkeypatch.delattr(os, "splice")
    path = tmp_path / "run.rrd"
    result = recording.record_run(SHORT, rrd=path)
    assert _verify(path).returncode == 0
    r = Recording(path)
    np.testing.assert_array_equal(r.values(recording.VOLTAGE, "Scalars:scalars", 4), result.voltage_V)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.rrd"]


def test_a_disturbance_is_a_series_at_the_control_rate_with_its_own_view(tmp_path, default_recording, default_rrd):
    d = DisturbanceParams(torque_body=(0.0, 0.0, 0.02), torque_start=0.5, sinusoid_amplitude=(0.01, 0.0, 0.0), sinusoid_frequency=3.0)
    config = dataclasses.replace(SHORT, disturbance=d)
    result = recording.record_run(config, rrd=tmp_path / "dist.rrd")
    r = Recording(tmp_path / "dist.rrd")
    np.testing.assert_array_equal(r.times_ns(recording.DISTURBANCE, "Scalars:scalars"), _time_ns(np.arange(result.n), SHORT.rates.control_dt))
    torque = r.values(recording.DISTURBANCE, "Scalars:scalars", 3)
    np.testing.assert_array_equal(torque, result.disturbance_torque_B)
    assert np.ptp(torque[:, 0]) > 0.015 and torque[0, 2] == 0.0 and torque[-1, 2] == pytest.approx(0.02)
    assert "External torque on the frame, body axes [N m]" in _view_names(tmp_path / "dist.rrd")
    # a run without one has neither the entity nor the view
    assert recording.DISTURBANCE not in default_recording.entities()
    assert not any(name.startswith("External torque") for name in _view_names(default_rrd))


# ---------------------------------------------------------------------------------------------
# the Python API


def test_log_result_writes_the_same_rows_as_the_streamed_run(tmp_path):
    result = simulate(SHORT)
    rec = recording.new_recording(SHORT)
    rec.save(tmp_path / "api.rrd")  # the blueprint comes with log_result
    recording.log_result(rec, result)
    rec.disconnect()
    assert _verify(tmp_path / "api.rrd").returncode == 0
    a = Recording(tmp_path / "api.rrd")
    recording.record_run(SHORT, rrd=tmp_path / "streamed.rrd")
    b = Recording(tmp_path / "streamed.rrd")
    for entity in SCALAR_ENTITIES:
        np.testing.assert_array_equal(a.values(entity, "Scalars:scalars", SCALAR_ENTITIES[entity]), b.values(entity, "Scalars:scalars", SCALAR_ENTITIES[entity]))
    np.testing.assert_array_equal(a.values(recording.VOLTAGE, "Scalars:scalars", 4), result.voltage_V)
    assert RrdReader(tmp_path / "api.rrd").blueprints()


def test_sink_sends_each_chunk_with_send_columns_and_keeps_no_rows(tmp_path):
    rec = recording.new_recording(SHORT)
    rec.save(tmp_path / "chunks.rrd")
    sink = recording.RecordingSink(rec, SHORT, batch_s=0)
    seen = []

    def observer(chunk, k0, k1):
        sink(chunk, k0, k1)
        seen.append((k0, k1, sink.sent, len(sink.pending)))

    result = simulate(SHORT, on_chunk=observer, chunk_periods=100)
    sink.finish(result)
    rec.disconnect()
    assert [s[:3] for s in seen] == [(k, k + 100, k + 100) for k in range(0, 1000, 100)]  # sent at once
    assert all(pending == 0 for *_, pending in seen)
    r = Recording(tmp_path / "chunks.rrd")
    assert len(r.temporal[recording.VOLTAGE]) >= 10  # one send_columns per chunk, not one log per row
    np.testing.assert_array_equal(r.times_ns(recording.VOLTAGE, "Scalars:scalars"), _time_ns(np.arange(1000), SHORT.rates.control_dt))


def test_sink_batches_chunks_but_holds_at_most_one_batch(tmp_path):
    rec = recording.new_recording(SHORT)
    rec.save(tmp_path / "batched.rrd")
    sink = recording.RecordingSink(rec, SHORT, batch_s=0.5, latency_s=math.inf)
    peak = []

    def observer(chunk, k0, k1):
        sink(chunk, k0, k1)
        peak.append(sum(piece[1].shape[0] for piece in sink.pending))

    result = simulate(SHORT, on_chunk=observer, chunk_periods=50)
    sink.finish(result)
    rec.disconnect()
    assert max(peak) < 250  # 0.5 s at 500 Hz
    r = Recording(tmp_path / "batched.rrd")
    np.testing.assert_array_equal(r.times_ns(recording.ERROR_ANGLE, "Scalars:scalars"), _time_ns(np.arange(1000), SHORT.rates.control_dt))
    np.testing.assert_allclose(r.values(recording.ERROR_ANGLE, "Scalars:scalars", 1)[:, 0], result.error_angle_deg, atol=1e-12)


def test_a_threaded_sink_records_the_same_data(tmp_path):
    config = RunConfig(scenario=ScenarioParams(duration=12.0), actuator=dataclasses.replace(SHORT.actuator, max_voltage=9.0))  # with an event
    recording.record_run(config, rrd=tmp_path / "inline.rrd", threaded=False, batch_s=0.3)
    recording.record_run(config, rrd=tmp_path / "threaded.rrd", threaded=True, batch_s=0.3)
    a, b = Recording(tmp_path / "inline.rrd"), Recording(tmp_path / "threaded.rrd")
    assert _verify(tmp_path / "threaded.rrd").returncode == 0
    for entity in PER_PERIOD_ENTITIES:
        component = "Scalars:scalars" if entity in SCALAR_ENTITIES else ("Arrows3D:vectors" if entity.endswith("thrust") else "Transform3D:quaternion")
        width = SCALAR_ENTITIES.get(entity, 12 if entity.endswith("thrust") else 4)
        np.testing.assert_array_equal(a.times_ns(entity, component), b.times_ns(entity, component), err_msg=entity)
        np.testing.assert_array_equal(a.values(entity, component, width), b.values(entity, component, width), err_msg=entity)
    assert _texts(a) == _texts(b) and any("V_max" in t for t in _texts(b))
    for field in ("status", "rows", "max_error_deg", "rms_error_deg", "saturated_fraction"):
        assert a.static_field(recording.META_SUMMARY, field) == b.static_field(recording.META_SUMMARY, field), field


def test_an_error_in_the_worker_thread_reaches_the_run(tmp_path, monkeypatch):
    rec = recording.new_recording(SHORT)
    rec.save(tmp_path / "broken.rrd")
    sink = recording.RecordingSink(rec, SHORT, batch_s=0, threaded=True)

    def broken(*args):
        raise RuntimeError("send failed")

    monkeypatch.setattr(sink, "_send_rows", broken)
    with pytest.raises(RuntimeError, match="send failed"):
        simulate(SHORT, on_chunk=sink, chunk_periods=100)
        sink.wait()
    sink.close(raise_error=False)
    rec.disconnect()


def test_a_failing_block_leaves_no_file(tmp_path):
    target = tmp_path / "never.rrd"
    with pytest.raises(RuntimeError):
        with recording.open_recording(SHORT, rrd=target) as sink:
            sink(simulate(SHORT), 0, 10)
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def _bench_recording():
    spec = importlib.util.spec_from_file_location("bench_recording", ROOT / "scripts" / "bench_recording.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_measure_recording_overhead_reports_fraction_and_size(tmp_path):
    out = _bench_recording().measure_recording_overhead(RunConfig(scenario=ScenarioParams(duration=1.0)), repeats=1, folder=tmp_path)
    assert set(out) >= {"overhead_fraction", "file_bytes", "plain_s", "recorded_s"}
    assert out["file_bytes"] > 10_000 and out["plain_s"] > 0 and math.isfinite(out["overhead_fraction"])
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------------
# the command line


def _run_cli(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "hover_twin", *argv], capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "--rrd", "/nonexistent-folder/x.rrd"], "--rrd: folder does not exist"),
        (["run", "--connect", "http://127.0.0.1:9/proxy"], "--connect: invalid endpoint"),
        (["run", "--connect", "99999"], "--connect: port out of range"),
        (["view", "/nonexistent-folder/x.rrd"], "view: no such file"),
        (["view", str(ROOT / "pyproject.toml")], "is not a Rerun recording"),
    ],
)
def test_bad_recording_options_are_one_line_errors(argv, message, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("hover-twin: error: ") and message in err and err.count("\n") == 1


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_connect_to_a_closed_port_fails_before_simulating(capsys):
    start = time.perf_counter()
    assert cli.main(["run", "--duration", "600", "--connect", str(_free_port())]) == 2
    assert time.perf_counter() - start < 10
    assert "no Rerun server" in capsys.readouterr().err


def test_view_opens_the_recording_in_the_viewer(default_rrd, monkeypatch):
    calls = []
    monkeypatch.setattr(transport, "launch_viewer", lambda argv: calls.append(argv) or 0)
    monkeypatch.setenv("DISPLAY", ":0")
    assert cli.main(["view", str(default_rrd)]) == 0
    assert len(calls) == 1 and calls[0][-1] == str(default_rrd) and Path(calls[0][0]).name.startswith("rerun")


def test_view_without_a_display_says_so_in_one_line(default_rrd, monkeypatch, capsys):
    monkeypatch.setattr(transport, "launch_viewer", lambda argv: pytest.fail("viewer started"))
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(var, raising=False)
    assert cli.main(["view", str(default_rrd)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no display" in err and "--web-viewer" in err


def test_transport_settings_live_in_transport_only():
    """A setting the package re-exported would be set there in vain: its functions read transport's."""
    assert transport.SPAWN_PORT == 9876 and callable(transport.launch_viewer)
    assert not hasattr(recording, "SPAWN_PORT") and not hasattr(recording, "launch_viewer")


@contextlib.contextmanager
def _grpc_server(save: Path):
    """A real headless Rerun gRPC server on 127.0.0.1 that saves what it receives; always stopped."""
    binary = transport.rerun_binary()
    assert binary, "no rerun binary"
    port = _free_port()
    log = open(save.with_suffix(".log"), "w")
    proc = subprocess.Popen([binary, "--bind", "127.0.0.1", "--port", str(port), "--save", str(save)], stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 30
        while True:
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=0.5):
                break
            assert proc.poll() is None, save.with_suffix(".log").read_text()
            assert time.monotonic() < deadline, "rerun server did not start"
            time.sleep(0.1)
        yield f"rerun+http://127.0.0.1:{port}/proxy"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)  # its own session: only the server we started
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)
        log.close()


def _saved_rows(path: Path, entity: str) -> int:
    if not path.exists() or path.stat().st_size == 0:
        return 0
    try:
        return sum(b.num_rows for b in Recording(path).temporal.get(entity, []))
    except Exception:  # still being written
        return 0


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # a saving server ends without one
def test_streaming_to_a_grpc_server_with_connect(tmp_path):
    saved = tmp_path / "received.rrd"
    with _grpc_server(saved) as url:
        done = _run_cli("run", "--duration", "2", "--connect", url, timeout=120)
        assert done.returncode == 0, done.stderr
        deadline = time.monotonic() + 30
        while _saved_rows(saved, recording.VOLTAGE) < 1000 and time.monotonic() < deadline:
            time.sleep(0.2)
    r = Recording(saved)
    assert r.reader.recordings()[0].application_id == recording.APPLICATION_ID
    np.testing.assert_array_equal(r.times_ns(recording.VOLTAGE, "Scalars:scalars"), _time_ns(np.arange(1000), 0.002))
    expected = simulate(RunConfig(scenario=ScenarioParams(duration=2.0)))
    np.testing.assert_array_equal(r.values(recording.VOLTAGE, "Scalars:scalars", 4), expected.voltage_V)
    assert recording.META_SUMMARY in r.static and "world/hover/arm_x" in r.static


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_spawn_starts_a_viewer_and_streams_to_it(tmp_path):
    """--spawn with a stand-in viewer: the real rerun binary, headless, saving what it receives."""
    binary = transport.rerun_binary()
    port = _free_port()
    saved, pidfile, fake = tmp_path / "viewer.rrd", tmp_path / "viewer.pid", tmp_path / "fake-viewer"
    fake.write_text(
        "#!/bin/sh\n"
        f'for a in "$@"; do [ "$a" = --version ] && exec "{binary}" "$@"; done\n'  # rr.spawn asks the version first
        f'echo $$ > "{pidfile}"\n'
        f'exec "{binary}" --bind 127.0.0.1 --port {port} --save "{saved}"\n'
    )
    fake.chmod(0o755)
    code = f"import sys; from hover_twin import cli; from hover_twin.recording import transport; transport.SPAWN_PORT = {port}; sys.exit(cli.main(['run', '--duration', '1', '--spawn']))"
    env = dict(os.environ, PYTHONPATH=str(ROOT), RERUN_CLI_PATH=str(fake))
    try:
        # output to a file, not a pipe: the detached viewer inherits it and would keep a pipe open
        with open(tmp_path / "run.log", "w") as log:
            done = subprocess.run([sys.executable, "-c", code], stdout=log, stderr=subprocess.STDOUT, timeout=120, env=env, cwd=ROOT)
        assert done.returncode == 0, (tmp_path / "run.log").read_text()
        deadline = time.monotonic() + 30
        while _saved_rows(saved, recording.VOLTAGE) < 500 and time.monotonic() < deadline:
            time.sleep(0.2)
    finally:
        if pidfile.exists():  # the viewer outlives the run (rr.spawn detaches it): stop it by its pid
            pid = int(pidfile.read_text())
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGTERM)
                for _ in range(50):
                    os.kill(pid, 0)
                    time.sleep(0.1)
                os.kill(pid, signal.SIGKILL)
    assert pidfile.exists(), "the viewer was not started"
    np.testing.assert_array_equal(Recording(saved).times_ns(recording.VOLTAGE, "Scalars:scalars"), _time_ns(np.arange(500), 0.002))


def test_an_interrupted_run_leaves_a_valid_recording_of_what_was_simulated(tmp_path):
    target = tmp_path / "interrupted.rrd"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-m", "hover_twin", "run", "--rrd", str(target), "--duration", "600"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT,
    )  # fmt: skip
    try:
        # a sign of progress, not a time: the recording's temporary file holds rows (the scene and
        # the blueprint alone are about 90 KB; rows come in megabytes)
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline:
            parts = list(tmp_path.glob(f".{target.name}.*.part"))
            if parts and parts[0].exists() and parts[0].stat().st_size > 1_000_000:
                break
            time.sleep(0.01)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 130, err
    assert [p.name for p in tmp_path.iterdir()] == [target.name]  # no .part left behind
    done = _verify(target)
    assert done.returncode == 0, done.stdout + done.stderr
    r = Recording(target)
    times = r.times_ns(recording.VOLTAGE, "Scalars:scalars")
    rows = len(times)
    assert 0 < rows < 300_000
    np.testing.assert_array_equal(times, _time_ns(np.arange(rows), 0.002))  # from 0, no gap, no duplicate
    for entity in PER_PERIOD_ENTITIES:  # every per-period entity got the same rows
        component = "Scalars:scalars" if entity in SCALAR_ENTITIES else ("Arrows3D:vectors" if entity.endswith("thrust") else "Transform3D:quaternion")
        assert len(r.times_ns(entity, component)) == rows, entity
    assert r.static_field(recording.META_SUMMARY, "status") == ExitStatus.INTERRUPTED.value
    assert r.static_field(recording.META_SUMMARY, "rows") == rows
    assert "interrupted" in out
    simulated = float(out.split("simulated / wall time")[1].split()[0])  # what the run reports it simulated
    assert rows == round(simulated / 0.002)


def test_an_lqr_runs_recording_shows_the_lqrs_own_parameters_signals_and_bias(tmp_path, default_recording, default_rrd):
    """Each controller's recording shows its own: the LQR's K, Q, R, V_bias, filter and rate limit and
    its measured angles, filtered rates and rate-limited reference, with its bias line; the paper's its
    alpha, k, B_hat, Lambda and p, eta, e_f."""
    from hover_twin.controllers.lqr import SIGNAL_GROUPS, twin_gain_matrix
    from hover_twin.controllers.lqr_params import LqrParams
    from hover_twin.params import ControllerParams
    from hover_twin.result import COL_CONTROLLER

    lqr = LqrParams(bias_voltage=3.5)
    config = dataclasses.replace(SHORT, controller=ControllerParams("lqr"), lqr=lqr)
    result = recording.record_run(config, rrd=tmp_path / "lqr.rrd")
    r = Recording(tmp_path / "lqr.rrd")
    text = r.static_value(recording.META_PARAMETERS, "TextDocument:text")
    assert "Quanser's LQR" in text and "Q = diag(150.0, 100.0, 100.0, 0.0, 20.0, 20.0)" in text and "V_bias = 3.5 V" in text
    assert "alpha" not in text and "B_hat" not in text and "Lambda" not in text
    np.testing.assert_allclose(r.static_field(recording.META_PARAMETERS, "K"), twin_gain_matrix(lqr).ravel(), rtol=1e-12)
    assert r.static_field(recording.META_PARAMETERS, "V_bias") == 3.5
    for key, _, names, *_ in SIGNAL_GROUPS:
        idx = [result.controller_signals.index(n) for n in names]
        np.testing.assert_array_equal(r.values(f"controller/{key}", "Scalars:scalars", 3), result.raw[:, [COL_CONTROLLER + i for i in idx]])
    for key in ("p", "eta", "e_f"):
        assert recording.controller_entity(key) not in r.entities()
    np.testing.assert_array_equal(r.values(recording.VOLTAGE_REF, "Scalars:scalars", 2)[0], [3.5, config.actuator.max_voltage])
    names = _view_names(tmp_path / "lqr.rrd")
    assert {"Filtered rates (Quanser's filter) [rad/s]", "Rate-limited reference [rad]"} <= names and "Filter state p" not in names
    paper = default_recording.static_value(recording.META_PARAMETERS, "TextDocument:text")
    assert "alpha" in paper and "Lambda" in paper and "Quanser" not in paper
    assert {"Filter state p", "Filtered error e_f"} <= _view_names(default_rrd)

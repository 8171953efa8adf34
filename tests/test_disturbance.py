"""Disturbances and injected faults: body-axis torques, their timing, gusts, a weak motor, delays,
dropouts, and --vary rows equal to single runs."""

import dataclasses
import math

import numpy as np
import pytest

from hover_twin import quat
from hover_twin.config import ConfigError, build_config
from hover_twin.controllers.base import OUTPUT_VOLTAGE
from hover_twin.core.disturbance import advance_gust, disturbance_params
from hover_twin.core.inputs import RunInputs
from hover_twin.params import DisturbanceParams, FaultParams, ParameterError, RunConfig, ScenarioParams
from hover_twin.result import FAULT_DELAY, FAULT_DROPOUT, FAULT_MOTOR, ExitStatus
from hover_twin.plant import cached_plant
from hover_twin.core.simulation import ClosedLoop, simulate
from shims import GimbalSensor


def _config(duration=1.0, **tables) -> RunConfig:
    return build_config({"scenario": {"duration": duration}, **tables})


class Off:
    """A controller that commands 0 V on every motor: no thrust, the frame left to the disturbance."""

    signal_names = ("u1", "u2", "u3")
    output = OUTPUT_VOLTAGE

    def reset(self):
        pass

    def control(self, q, qd):
        return (0.0, 0.0, 0.0, 0.0)


def test_body_torque_turns_with_the_frame():
    """At a tilted, yawed attitude and rest, the angular acceleration is J^-1 tau in body axes."""
    torque = (0.03, -0.02, 0.015)
    start = (20.0, -15.0, 60.0)
    config = dataclasses.replace(
        _config(0.01, disturbance={"torque_body": list(torque)}).ideal(),
        scenario=ScenarioParams.preset("custom", track_axis="none", initial_euler_deg=start, duration=0.01),
    )
    r = simulate(config, controller=Off())
    assert r.status is ExitStatus.COMPLETED
    np.testing.assert_array_equal(r.disturbance_torque_B, np.tile(torque, (r.n, 1)))
    t = r.time_s[1]
    expected_B = np.array(torque) / np.array(config.plant.inertia) * t
    np.testing.assert_allclose(r.omega_B[1], expected_B, rtol=1e-3)
    # the same torque in world axes would give another body rate: the test tells them apart
    w, x, y, z = quat.from_euler(*np.radians(start))
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])  # fmt: skip
    world_as_B = R.T @ np.array(torque) / np.array(config.plant.inertia) * t
    assert np.max(np.abs(r.omega_B[1] - world_as_B)) > 0.1 * np.max(np.abs(expected_B))


def test_torque_window_is_exact_to_the_control_period():
    config = _config(3.0, disturbance={"torque_body": [0.02, 0.0, 0.0], "torque_start": 1.0, "torque_end": 2.0})
    r = simulate(config)
    on = r.disturbance_torque_B[:, 0] != 0.0
    np.testing.assert_array_equal(np.nonzero(on)[0], np.arange(500, 1000))
    # the physics felt it: the runs agree until the torque starts, then differ
    clean = simulate(_config(3.0))
    np.testing.assert_array_equal(r.raw[:501, :24], clean.raw[:501, :24])
    assert not np.array_equal(r.omega_B[502], clean.omega_B[502])
    events = [text for t, text in r.events if "disturbance" in text]
    assert [t for t, text in r.events if "disturbance" in text] == [1.0, 2.0] and "on" in events[0] and "off" in events[1]


def test_sinusoid_is_a_sin_of_w_t_plus_phase():
    amp, w, phase = (0.0, 0.01, 0.02), 3.0, 0.5
    r = simulate(_config(2.0, disturbance={"sinusoid_amplitude": list(amp), "sinusoid_frequency": w, "sinusoid_phase": phase}))
    np.testing.assert_allclose(r.disturbance_torque_B, np.outer(np.sin(w * r.time_s + phase), amp), atol=1e-15)


def test_gust_process_has_its_standard_deviation_and_correlation_time():
    """The exact OU update over a long draw: std within 2 %, autocorrelation at lag T near exp(-1)."""
    sigma, T, dt = (0.02, 0.05, 0.1), 0.05, 0.001
    params = disturbance_params(DisturbanceParams(gust_std=sigma, gust_time_constant=T), dt)
    rng = np.random.default_rng(1)
    n = 400_000
    normals = rng.standard_normal((n, 3))
    gust = np.asarray(sigma) * rng.standard_normal(3)
    out = np.empty((n, 3))
    for i in range(n):  # through the compiled update, as the loop does
        advance_gust(params, gust, normals[i])
        out[i] = gust
    np.testing.assert_allclose(out.std(axis=0), sigma, rtol=0.02)
    lag = int(round(T / dt))
    for axis in range(3):
        x = out[:, axis] - out[:, axis].mean()
        rho = np.dot(x[:-lag], x[lag:]) / np.dot(x, x)
        assert rho == pytest.approx(math.exp(-1.0), abs=0.03)


def test_gusts_in_a_run_and_their_own_stream():
    gusty = _config(20.0, disturbance={"gust_std": [0.02, 0.01, 0.005], "gust_time_constant": 0.05})
    r = simulate(gusty)
    np.testing.assert_allclose(r.disturbance_torque_B.std(axis=0), [0.02, 0.01, 0.005], rtol=0.15)
    # the sensor noise is the same with gusts on or off
    clean = _config(20.0)
    np.testing.assert_array_equal(RunInputs(gusty).chunk(0, 1000)[1], RunInputs(clean).chunk(0, 1000)[1])
    # and the gusts are not the noise's numbers again (a stream of their own, not the seed's)
    seed_normals = np.random.default_rng(gusty.sensor.seed).standard_normal(30)
    inputs = RunInputs(gusty)
    gust_numbers = np.concatenate([inputs.gust0 / np.array([0.02, 0.01, 0.005]), inputs.plant_chunk(0, 5)[0].ravel()])
    assert not np.any(np.isin(np.round(gust_numbers, 12), np.round(seed_normals, 12)))
    # another seed: other gusts
    other = simulate(dataclasses.replace(gusty, sensor=dataclasses.replace(gusty.sensor, seed=3)))
    assert not np.allclose(other.disturbance_torque_B, r.disturbance_torque_B)


@pytest.mark.parametrize("motor", [1, 2, 3, 4])
def test_a_motor_fault_scales_exactly_that_motors_thrust_and_yaw_torque(motor):
    config = _config(0.1, faults={"motor": motor, "motor_efficiency": 0.5, "motor_fault_time": 0.05})
    plant = cached_plant(config.plant, config.rates)
    forces = []

    def watch(chunk, k0, k1):
        forces.append(loop.data.actuator_force[:4].copy())

    loop = ClosedLoop(config, plant, _paper(config), on_chunk=watch, chunk_periods=1)
    r = loop.run()
    assert r.status is ExitStatus.COMPLETED
    k = 25  # the first period at t >= 0.05 s
    assert not r.fault_mask[k - 1] & FAULT_MOTOR and all(r.fault_mask[k:] & FAULT_MOTOR)
    gain = config.plant.thrust_coef * config.plant.voltage_const**2
    for j, f in enumerate(forces):
        v = r.voltage_V[j]
        scale = np.ones(4)
        if j >= k:
            scale[motor - 1] = 0.5
        np.testing.assert_allclose(f, scale * gain * v * v, rtol=1e-12)  # thrust; the yaw torque is d/b of it by the gear
    assert any(f"motor {motor} at 50 %" in text for _, text in r.events)


def _paper(config):
    from hover_twin.controllers import make_controller

    return make_controller(config)


@pytest.mark.parametrize("delay", [1, 4])
def test_a_delay_of_n_periods_shifts_the_controllers_input_by_n_rows(delay):
    config = _config(1.0, faults={"sensor_delay_periods": delay})
    r = simulate(config)
    _, noise = RunInputs(config).chunk(0, config.n_periods)
    sensor = GimbalSensor(config.sensor)
    fresh = np.array([sensor.measure(*q, noise[k]) for k, q in enumerate(r.quat_wxyz)])
    np.testing.assert_array_equal(r.quat_meas_wxyz[delay:], fresh[:-delay])
    np.testing.assert_array_equal(r.quat_meas_wxyz[:delay], np.tile(fresh[0], (delay, 1)))
    assert all(r.fault_mask & FAULT_DELAY)


def test_a_dropped_encoder_sample_repeats_the_previous_reading():
    config = _config(2.0, faults={"encoder_dropout_probability": 0.2})
    r = simulate(config)
    dropped = (r.fault_mask & FAULT_DROPOUT) != 0
    assert 0.15 < dropped.mean() < 0.25
    k = np.nonzero(dropped[1:])[0] + 1
    np.testing.assert_array_equal(r.quat_meas_wxyz[k], r.quat_meas_wxyz[k - 1])
    kept = np.nonzero(~dropped[1:])[0] + 1
    assert np.all(np.any(r.quat_meas_wxyz[kept] != r.quat_meas_wxyz[kept - 1], axis=1))


def test_ideal_leaves_disturbance_and_faults_as_configured():
    from hover_twin.cli import config_from_args, build_parser

    args = build_parser().parse_args(["run", "--ideal"])
    args.config = None
    config = _config(1.0, disturbance={"torque_body": [0.0, 0.0, 0.01]}, faults={"sensor_delay_periods": 2})
    ideal = config.ideal()
    assert ideal.disturbance == config.disturbance and ideal.faults == config.faults
    assert config_from_args(args).faults == FaultParams()


def test_bad_values_are_refused_with_their_key():
    with pytest.raises(ConfigError, match="faults.motor"):
        build_config({"faults": {"motor": 5}})
    with pytest.raises(ConfigError, match="faults.motor_efficiency"):
        build_config({"faults": {"motor": 1, "motor_efficiency": 1.5}})
    with pytest.raises(ConfigError, match="disturbance.torque_end"):
        build_config({"disturbance": {"torque_start": 2.0, "torque_end": 1.0}})
    with pytest.raises(ConfigError, match="disturbance.gust_std"):
        build_config({"disturbance": {"gust_std": [0.1, -0.1, 0.0]}})
    with pytest.raises(ParameterError, match="faults.encoder_dropout_probability"):
        FaultParams(encoder_dropout_probability=1.0)


def test_vary_rows_equal_single_runs():
    from hover_twin.metrics import compute
    from hover_twin.sweep import SweepRequest, SweepSettings, execute, parse_vary, plan

    base = _config(2.0)
    vary = (parse_vary("faults.sensor_delay_periods=0,3"), parse_vary("disturbance.torque_body=[[0,0,0],[0.02,0,0.01]]"))
    specs = plan(SweepRequest(base, SweepSettings(), angles=(5.0,), scenarios=("pitch",), controllers=("paper", "lqr"), vary=vary))
    assert len(specs) == 8
    rows = sorted(execute(specs, workers=1, vary=vary), key=lambda r: r["run"])
    for spec, row in zip(specs, rows):
        alone = compute(simulate(spec.config))
        for key, value in (("max_error_deg", alone.max_error_deg), ("rms_error_deg", alone.rms_error_deg), ("max_voltage_V", alone.max_voltage_V)):
            assert row[key] == value or (math.isnan(row[key]) and math.isnan(value)), key
        assert row["faults.sensor_delay_periods"] == spec.config.faults.sensor_delay_periods
        assert row["disturbance.torque_body[0]"] == spec.config.disturbance.torque_body[0]
        assert row["controller"] == spec.config.controller.name


def test_vary_refuses_bad_keys_and_values():
    from hover_twin.sweep import parse_vary

    for bad, match in (
        ("faults.nothing=1", "unknown key"),
        ("nothing.motor=1", "table.field"),
        ("faults.motor", "KEY=VALUES"),
        ("faults.motor=a", "faults.motor"),
        ("disturbance.torque_body=1,2", "TOML array"),
        ("disturbance.torque_body=[[1,2]]", "list of 3"),
    ):
        with pytest.raises(ConfigError, match=match):
            parse_vary(bad)
    assert parse_vary("plant.motor_time_constant=0:0.02:0.01").values == (0.0, 0.01, 0.02)


def test_a_dropout_drawn_at_the_first_sample_still_reads_the_encoders():
    """Before the first reading there is nothing to repeat: the first sample is always read (not
    the identity quaternion of the sensor's empty state), alone and in a batch."""
    from hover_twin.core.batch import run_batch

    seed = next(s for s in range(100) if RunInputs(_config(0.1, faults={"encoder_dropout_probability": 0.5}, sensor={"seed": s})).plant_chunk(0, 1)[1][0] < 0.5)
    config = _config(0.1, faults={"encoder_dropout_probability": 0.5}, sensor={"seed": seed}, scenario={"duration": 0.1, "initial_euler_deg": [10.0, -8.0, 5.0]})
    _, noise = RunInputs(config).chunk(0, 1)
    first = GimbalSensor(config.sensor).measure(*simulate(config).quat_wxyz[0], noise[0])
    for r in (simulate(config), run_batch([config, config], nthread=1)[1]):
        assert not r.fault_mask[0] & FAULT_DROPOUT
        np.testing.assert_array_equal(r.quat_meas_wxyz[0], first)
        assert abs(r.quat_meas_wxyz[0][0] - 1.0) > 1e-3  # not the identity

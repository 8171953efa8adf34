"""The closed loop: kernel equivalence, determinism, timing, exit statuses."""

import dataclasses
import math

import numpy as np
import pytest

from hover_twin.controllers.paper import PaperController
from hover_twin.params import ParameterError, RateParams, RunConfig, ScenarioParams, SensorParams
from hover_twin.result import ExitStatus
from hover_twin.core.simulation import simulate


def _with(config, **parts):
    return dataclasses.replace(config, **{k: dataclasses.replace(getattr(config, k), **v) for k, v in parts.items()})


SHORT = RunConfig(scenario=ScenarioParams(duration=3.0))


@pytest.mark.parametrize(
    "config",
    [
        SHORT,
        SHORT.ideal(),
        _with(SHORT, gains=dict(filter_init="bumpless")),
        _with(SHORT, plant=dict(motor_time_constant=0.03, rotor_reaction=True)),
        _with(SHORT, actuator=dict(max_voltage=8.0)),
        # an odd encoder and a yaw reference through +/-180 deg
        RunConfig(
            sensor=SensorParams(counts_per_rev=1001),
            scenario=ScenarioParams.preset("custom", track_axis="yaw", amplitude_deg=250.0, frequency=1.5, initial_euler_deg=(5.0, 5.0, 170.0), duration=4.0),
        ),
    ],
    ids=["default", "ideal", "bumpless", "lag+reaction", "saturating", "odd-encoder-yaw-wrap"],
)
def test_compiled_loop_equals_the_period_by_period_loop_of_a_python_controller(config):
    """The compiled loop and the Python loop (the path of any plain-Python controller) share every
    per-period function but the loop itself: the same rows, bit for bit."""

    class PythonStep(PaperController):
        def control(self, q, qd):  # a Python override: the run takes the Python path
            return super().control(q, qd)

    compiled = simulate(config)
    python = simulate(config, controller=PythonStep(config.gains, config.estimates, config.rates.control_dt))
    assert compiled.status is ExitStatus.COMPLETED
    np.testing.assert_array_equal(compiled.raw, python.raw)


def test_same_config_and_seed_give_identical_arrays_and_another_seed_other_noise():
    a, b = simulate(SHORT), simulate(SHORT)
    np.testing.assert_array_equal(a.raw, b.raw)
    np.testing.assert_array_equal(a.quat_des_wxyz, b.quat_des_wxyz)
    c = simulate(_with(SHORT, sensor=dict(seed=1)))
    assert not np.array_equal(a.quat_meas_wxyz, c.quat_meas_wxyz)
    assert not np.array_equal(a.voltage_V, c.voltage_V)


def test_one_row_per_control_period_and_command_held_over_the_period():
    r = simulate(_with(SHORT, rates=dict(physics_hz=2000.0, control_hz=250.0)))
    assert r.n == 3 * 250
    np.testing.assert_allclose(np.diff(r.time_s), 1 / 250)


def test_control_rate_must_divide_physics_rate():
    with pytest.raises(ParameterError, match="whole number"):
        RateParams(physics_hz=1000.0, control_hz=300.0)
    with pytest.raises(ParameterError):
        RateParams(physics_hz=500.0, control_hz=1000.0)


def test_measured_quaternion_is_noisy_and_quantised_but_close():
    r = simulate(SHORT)
    err = np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(r.quat_wxyz * r.quat_meas_wxyz, axis=1)), 0, 1)))
    assert 0.3 < np.median(err) < 5.0  # 10 % relative noise on each component: ~0.8 deg near identity
    ideal = simulate(_with(SHORT, sensor=dict(noise=0.0)))
    res_deg = 360 / 8192
    np.testing.assert_array_less(np.abs(ideal.euler_meas_deg - ideal.euler_deg), 0.5 * res_deg + 1e-9)


class CommandAfter(PaperController):
    """The paper's controller for ``fault_period`` periods, then ``u`` replaced by ``bad_u``:
    exercises the generic controller interface too."""

    fault_period = 700
    bad_u: tuple = (math.nan,)

    def reset(self):
        super().reset()
        self.count = 0

    def control(self, q, qd):
        self.count += 1
        out = super().control(q, qd)
        return out if self.count <= self.fault_period else self.bad_u + out[len(self.bad_u) :]


class NaNAfter(CommandAfter):
    """NaN in u1 after 700 periods."""


def test_non_finite_command_is_a_controller_fault_and_keeps_earlier_rows():
    config = SHORT
    ctl = NaNAfter(config.gains, config.estimates, config.rates.control_dt)
    r = simulate(config, controller=ctl, chunk_periods=256)
    assert r.status is ExitStatus.CONTROLLER_FAULT
    assert "non-finite" in r.message
    assert r.n == NaNAfter.fault_period
    assert np.isfinite(r.raw).all()
    # identical to the fault-free run up to the fault
    clean = simulate(config)
    np.testing.assert_array_equal(r.raw, clean.raw[: r.n])


class Negated(PaperController):
    """A flipped control sign."""

    def control(self, q, qd):
        out = super().control(q, qd)
        return (-out[0], -out[1], -out[2]) + out[3:]


def test_flipped_control_sign_diverges_and_is_reported():
    # on the default plant; in ideal mode the negated law instead turns the frame once around and
    # settles at e_s = -1, the same attitude (the quaternion double cover), so it does not diverge
    config = RunConfig(scenario=ScenarioParams(duration=60.0))
    r = simulate(config, controller=Negated(config.gains, config.estimates, config.rates.control_dt))
    assert r.status is ExitStatus.DIVERGED, r.status
    assert "omega" in r.message
    assert r.n < config.n_periods


def test_interrupt_keeps_completed_rows():
    calls = {"n": 0}

    def observer(result, k0, k1):
        calls["n"] += 1
        if k1 >= 1000:
            raise KeyboardInterrupt

    r = simulate(SHORT, on_chunk=observer, chunk_periods=250)
    assert r.status is ExitStatus.INTERRUPTED
    assert r.n == 1000
    np.testing.assert_array_equal(r.raw, simulate(SHORT).raw[:1000])


def test_chunk_observers_see_each_chunk_once_in_order():
    seen, chunks = [], []

    def observer(chunk, k0, k1):
        seen.append((k0, k1, chunk.n, chunk.first_period))
        chunks.append(chunk.raw.copy())

    full = simulate(SHORT, on_chunk=[observer], chunk_periods=400)
    assert seen[0] == (0, 400, 400, 0)
    assert seen[-1][1] == SHORT.n_periods
    assert all(k1 - k0 == n and f == k0 for k0, k1, n, f in seen)
    assert all(a[1] == b[0] for a, b in zip(seen, seen[1:]))
    np.testing.assert_array_equal(np.concatenate(chunks), full.raw)


def test_chunked_inputs_equal_one_draw_for_the_whole_run():
    from hover_twin.core.inputs import RunInputs

    q_des, noise = RunInputs(SHORT).chunk(0, SHORT.n_periods)  # one draw for the whole run
    inputs = RunInputs(SHORT)
    parts = [inputs.chunk(a, b) for a, b in [(0, 7), (7, 500), (500, 501), (501, SHORT.n_periods)]]
    np.testing.assert_array_equal(np.concatenate([p[0] for p in parts]), q_des)
    np.testing.assert_array_equal(np.concatenate([p[1] for p in parts]), noise)


def test_streamed_run_keeps_one_chunk_and_the_same_metrics():
    from hover_twin.metrics import compute

    config = _with(SHORT, scenario=dict(duration=12.0))
    kept = simulate(config)
    tail = []
    streamed = simulate(config, keep_history=False, chunk_periods=500, on_chunk=lambda c, k0, k1: tail.append(c.raw.copy()))
    assert streamed.raw.shape[0] <= 500 and streamed.first_period == config.n_periods - streamed.n
    np.testing.assert_array_equal(np.concatenate(tail), kept.raw)
    np.testing.assert_array_equal(streamed.raw, kept.raw[streamed.first_period :])
    np.testing.assert_array_equal(streamed.time_s, kept.time_s[streamed.first_period :])
    a, b = compute(streamed).as_dict(), compute(kept).as_dict()
    for key in a:
        assert np.asarray(a[key]) == pytest.approx(np.asarray(b[key]), rel=1e-12, nan_ok=True), key


def test_tilt_limit_holds_during_a_run_that_would_exceed_it():
    # a pitch step of 45 deg commanded: the tendon stops the frame near 37.5 deg
    config = RunConfig(scenario=ScenarioParams.preset("custom", track_axis="none", step_deg=(0.0, 45.0, 0.0), initial_euler_deg=(0.0, 0.0, 0.0), duration=10.0))
    r = simulate(config)
    tilt = np.degrees(np.arccos(np.clip(1 - 2 * (r.quat_wxyz[:, 1] ** 2 + r.quat_wxyz[:, 2] ** 2), -1, 1)))
    assert r.status is ExitStatus.COMPLETED
    assert 36.0 < tilt.max() < 38.5  # measured 37.9 (soft limit)
    free = simulate(dataclasses.replace(config, plant=dataclasses.replace(config.plant, tilt_limit_deg=math.inf)))
    tilt_free = np.degrees(np.arccos(np.clip(1 - 2 * (free.quat_wxyz[:, 1] ** 2 + free.quat_wxyz[:, 2] ** 2), -1, 1)))
    assert tilt_free.max() > 42.0


class Huge(CommandAfter):
    """Finite but absurd commands after 300 periods: MuJoCo would see ctrl beyond its range."""

    fault_period = 300
    bad_u = (1e300, -1e300, 1e300)


def test_command_beyond_mujocos_range_is_caught_before_mujoco_sees_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    config = dataclasses.replace(RunConfig().ideal(), scenario=ScenarioParams(duration=2.0))  # no V_max to clip
    r = simulate(config, controller=Huge(config.gains, config.estimates, config.rates.control_dt))
    # ctrl = V^2 beyond 1e10 would make MuJoCo switch every motor off: caught before it is written
    assert r.status is ExitStatus.CONTROLLER_FAULT, r.status
    assert "out-of-range" in r.message
    assert r.n == 300
    assert np.isfinite(r.raw).all()
    np.testing.assert_array_equal(r.raw[:300], simulate(config).raw[:300])
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_mujoco_warning_is_a_physics_fault_named_after_the_warning(tmp_path, monkeypatch):
    """A plant whose physics blows up (a bad model the loop cannot see): NaN state, MuJoCo resets."""
    monkeypatch.chdir(tmp_path)
    config = dataclasses.replace(RunConfig().ideal(), scenario=ScenarioParams(duration=2.0))
    from hover_twin.plant import cached_plant
    from hover_twin.core.simulation import ClosedLoop

    plant = cached_plant(config.plant, config.rates)
    loop = ClosedLoop(config, plant, PaperController(config.gains, config.estimates, config.rates.control_dt))
    loop.data.qvel[0] = math.nan  # as if the state had gone bad inside MuJoCo
    r = loop.run()
    assert r.status is ExitStatus.PHYSICS_FAULT
    assert "QVEL" in r.message or "QACC" in r.message
    assert r.n <= 1
    assert any("MuJoCo:" in text for _, text in r.events)
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_an_interrupt_during_an_observer_is_delivered_after_every_observer_had_the_chunk():
    import os
    import signal as sig

    got = []

    def first(chunk, k0, k1):
        got.append(("first", k0))
        if k1 == 1000:
            os.kill(os.getpid(), sig.SIGINT)  # arrives while the chunk is being handed on

    def second(chunk, k0, k1):
        got.append(("second", k0))

    r = simulate(SHORT, on_chunk=[first, second], chunk_periods=250)
    assert r.status is ExitStatus.INTERRUPTED and r.n == 1000
    assert got[-2:] == [("first", 750), ("second", 750)]


def test_streamed_long_run_has_bounded_memory_unit_quaternions_and_bounded_error():
    """The CI version of scripts/long_run.py (1 h: 21 s wall, 64 MB peak RSS, flat over the hour)."""
    from hover_twin.metrics import compute
    from hover_twin.plant import cached_plant
    from hover_twin.core.simulation import ClosedLoop

    config = _with(SHORT, scenario=dict(duration=120.0))
    norms, worst_late, table_rows = [], [], []

    def watch(chunk, k0, k1):
        norms.append(float(np.max(np.abs(np.linalg.norm(chunk.quat_wxyz, axis=1) - 1.0))))
        if chunk.time_s[0] >= 60.0:
            worst_late.append(float(chunk.error_angle_deg.max()))
        table_rows.append(loop.raw.shape[0])

    plant = cached_plant(config.plant, config.rates)
    loop = ClosedLoop(config, plant, PaperController(config.gains, config.estimates, config.rates.control_dt), on_chunk=watch, keep_history=False)
    r = loop.run()
    assert r.status is ExitStatus.COMPLETED and r.first_period + r.n == config.n_periods
    # memory: one second of rows whatever the duration, and nothing that grows with it
    assert set(table_rows) == {500} and loop.q_des.shape[0] == 500 and r.raw.shape[0] <= 500
    assert len(r.events) <= 2
    assert max(norms) < 1e-12
    assert max(worst_late) < 2.0  # measured 1.06 deg over an hour
    assert compute(r).duration_s == pytest.approx(120.0)
    # the check can fail: a run that keeps its rows holds all of them
    kept = ClosedLoop(config, plant, PaperController(config.gains, config.estimates, config.rates.control_dt), keep_history=True)
    assert kept.raw.shape[0] == config.n_periods


def test_a_crash_leaves_no_half_file_and_keeps_an_existing_one(tmp_path):
    from hover_twin.run_csv import CsvSink

    target = tmp_path / "out.csv"
    target.write_text("earlier result\n")

    def crash(chunk, k0, k1):
        if k1 >= 1000:
            raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError):
        with CsvSink(target) as sink:
            simulate(SHORT, on_chunk=[sink, crash], chunk_periods=500)
    assert target.read_text() == "earlier result\n"
    assert list(tmp_path.iterdir()) == [target]

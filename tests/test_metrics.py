"""The run figures (compiled MetricsAccumulator), the quaternion array forms they share with the
core, and the MuJoCo engine scope of compiled runs, each against an independent numpy reference."""

import ctypes
import dataclasses
import math
import threading

import mujoco
import numpy as np
import pytest

from hover_twin import quat
from hover_twin.core import mujoco_c
from hover_twin.metrics import MAX_ERROR_FROM_S, RMS_ERROR_FROM_S, SETTLE_BAND_DEG, MetricsAccumulator, compute
from hover_twin.params import RunConfig, ScenarioParams
from hover_twin.result import SimResult
from hover_twin.plant import cached_plant
from hover_twin.core.simulation import simulate
from hover_twin.sweep.rows import TAIL_FRACTION, RowMetrics


def unit_rows(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


# -- independent numpy references (no compiled code) ---------------------------------------------


def ref_error(q, d):
    """q_des^-1 (x) q written out with numpy's cross product."""
    e_s = np.sum(q * d, axis=-1, keepdims=True)
    e_v = d[..., :1] * q[..., 1:] - q[..., :1] * d[..., 1:] + np.cross(q[..., 1:], d[..., 1:])
    return np.concatenate([e_s, e_v], axis=-1)


def ref_euler(q):
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
            np.arcsin(np.clip(2 * (w * y - z * x), -1, 1)),
            np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)),
        ],
        axis=-1,
    )


def ref_metrics(result: SimResult) -> dict:
    """The figures from the result's arrays, with numpy only (the acos form of the angle)."""
    t = np.arange(result.n) * result.config.rates.control_dt
    e = ref_error(result.quat_wxyz, result.quat_des_wxyz)
    err = np.degrees(2 * np.arccos(np.clip(np.abs(e[:, 0]), 0, 1)))
    diff = ref_euler(result.quat_wxyz) - ref_euler(result.quat_des_wxyz)
    axis = np.degrees(np.abs((diff + np.pi) % (2 * np.pi) - np.pi))
    late, later = t >= MAX_ERROR_FROM_S - 1e-12, t >= RMS_ERROR_FROM_S - 1e-12
    outside = np.nonzero(err > SETTLE_BAND_DEG)[0]
    sat = (result.raw[:, 23].astype(int)[:, None] >> np.arange(4)) & 1 == 1
    return {
        "max_error_deg": err[late].max(),
        "rms_error_deg": math.sqrt(np.mean(err[later] ** 2)),
        "max_axis_error_deg": axis[late].max(axis=0),
        "rms_axis_error_deg": np.sqrt(np.mean(axis[later] ** 2, axis=0)),
        "settling_time_s": math.nan if outside.size and outside[-1] == result.n - 1 else (outside[-1] + 1 if outside.size else 0) * result.config.rates.control_dt,
        "min_voltage_V": result.voltage_V.min(),
        "max_voltage_V": result.voltage_V.max(),
        "saturated_fraction": sat.any(axis=1).mean(),
        "saturated_fraction_per_motor": sat.mean(axis=0),
        "tail_max_error_deg": err[int((1 - TAIL_FRACTION) * result.n) :].max(),
    }


# -- the quaternion array forms ------------------------------------------------------------------


def test_array_forms_equal_the_numpy_formulas():
    rng = np.random.default_rng(3)
    q, d = unit_rows(rng, 2000), unit_rows(rng, 2000)
    np.testing.assert_allclose(quat.error_array(q, d), ref_error(q, d), rtol=0, atol=1e-15)
    np.testing.assert_allclose(quat.to_euler_array(q), ref_euler(q), rtol=0, atol=1e-14)
    e = rng.uniform(-1.5, 1.5, size=(2000, 3))
    np.testing.assert_allclose(quat.to_euler_array(quat.from_euler_array(e)), e, rtol=0, atol=1e-9)
    diff = ref_euler(q) - ref_euler(d)
    np.testing.assert_allclose(quat.euler_error_array(q, d), (diff + np.pi) % (2 * np.pi) - np.pi, rtol=0, atol=1e-14)


def test_array_forms_keep_leading_shapes_views_and_broadcast():
    rng = np.random.default_rng(4)
    q = unit_rows(rng, 60)
    table = np.zeros((60, 30))
    table[:, 5:9] = q  # a strided view, as SimResult's columns are
    np.testing.assert_array_equal(quat.to_euler_array(table[:, 5:9]), quat.to_euler_array(q))
    assert quat.to_euler_array(q.reshape(3, 20, 4)).shape == (3, 20, 3)
    assert quat.to_euler_array(q[0]).shape == (3,)
    np.testing.assert_array_equal(quat.error_array(q, q[7]), quat.error_array(q, np.tile(q[7], (60, 1))))
    assert quat.angle_deg_array(quat.error_array(q, q)).shape == (60,)


def test_error_angle_is_2_acos_and_accurate_near_zero():
    rng = np.random.default_rng(5)
    q, d = unit_rows(rng, 500), unit_rows(rng, 500)
    e = ref_error(q, d)
    np.testing.assert_allclose(quat.angle_deg_array(e), np.degrees(2 * np.arccos(np.clip(np.abs(e[:, 0]), 0, 1))), atol=1e-6)
    tiny = 1e-9  # rad; acos of its cosine would give 0 or ~2e-8
    assert quat.angle(quat.from_euler(tiny, 0.0, 0.0)) == pytest.approx(tiny, rel=1e-9)


def test_wrap_angle_is_a_ufunc_into_minus_pi_pi():
    a = np.linspace(-20, 20, 4001)
    w = quat.wrap_angle(a)
    assert w.shape == a.shape and np.all(w >= -math.pi) and np.all(w < math.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    assert quat.wrap_angle(math.pi) == pytest.approx(-math.pi)


# -- the compiled accumulator against numpy --------------------------------------------------------


@pytest.fixture(scope="module")
def saturating_run():
    """A run that saturates, settles late and tracks: every figure is non-trivial."""
    config = RunConfig(scenario=ScenarioParams.preset("pitch", initial_euler_deg=(25.0, -20.0, 30.0)))
    config = dataclasses.replace(config, actuator=dataclasses.replace(config.actuator, max_voltage=14.0))
    return simulate(config)


def test_metrics_equal_an_independent_numpy_computation(default_run, saturating_run):
    assert saturating_run.saturated.any() and not default_run.saturated.any()
    for result in (default_run, saturating_run):
        m, ref = RowMetrics.of(result), ref_metrics(result)
        for name, expected in ref.items():
            np.testing.assert_allclose(getattr(m, name), expected, rtol=1e-9, atol=1e-6, err_msg=name)
        assert m.duration_s == pytest.approx(result.n * result.config.rates.control_dt)


def test_metrics_over_chunks_equal_the_whole_run(saturating_run):
    r = saturating_run
    acc = MetricsAccumulator(r.config)
    for a in range(0, r.n, 777):
        b = min(r.n, a + 777)
        acc.update(dataclasses.replace(r, raw=r.raw[a:b], quat_des_wxyz=r.quat_des_wxyz[a:b], first_period=a))
    assert acc.rows == r.n
    whole, chunked = compute(r), acc.result()
    for name in ("max_error_deg", "max_axis_error_deg", "settling_time_s", "min_voltage_V", "saturated_fraction"):
        np.testing.assert_array_equal(getattr(chunked, name), getattr(whole, name), err_msg=name)
    assert chunked.rms_error_deg == pytest.approx(whole.rms_error_deg, rel=1e-12)


def test_a_run_still_outside_the_band_has_no_settling_time_and_no_rows_give_nan(default_run):
    r = default_run
    k = int(6.0 / r.config.rates.control_dt)  # at 6 s the error is still above 2 deg
    assert r.error_angle_deg[k - 1] > SETTLE_BAND_DEG
    m = compute(dataclasses.replace(r, raw=r.raw[:k], quat_des_wxyz=r.quat_des_wxyz[:k]))
    assert math.isnan(m.settling_time_s) and math.isnan(m.rms_error_deg) and math.isfinite(m.max_error_deg)
    empty = MetricsAccumulator(r.config).result()
    assert math.isnan(empty.max_error_deg) and math.isnan(empty.min_voltage_V) and empty.duration_s == 0.0


# -- MuJoCo's engine slots while compiled code runs -----------------------------------------------


def slots():
    warn, timer = mujoco_c.engine_slots()
    return warn.value, timer.value


def test_stage_timers_are_off_while_a_run_steps_and_put_back_afterwards():
    before = slots()  # mujoco 4.1's bindings install mjcb_time: every mj_step reads the clock
    config = RunConfig(scenario=dataclasses.replace(ScenarioParams(), duration=0.2))
    plant = cached_plant(config.plant, config.rates)
    data = mujoco.MjData(plant.model)
    mujoco.mj_step(plant.model, data)
    timed = data.timer[mujoco.mjtTimer.mjTIMER_STEP].duration
    assert (timed > 0) == (before[1] is not None)
    with mujoco_c.quiet_engine():
        assert slots() == (mujoco_c._ignore_warning.address, None)
        mujoco.mj_step(plant.model, data)
        assert data.timer[mujoco.mjtTimer.mjTIMER_STEP].duration == timed  # counted, not timed
    assert slots() == before
    simulate(config)
    assert slots() == before


def test_nested_and_concurrent_scopes_restore_the_slots_once_all_have_ended():
    before = slots()
    entered, release = threading.Barrier(3), threading.Event()

    def hold():
        with mujoco_c.quiet_engine():
            entered.wait()
            release.wait(10)

    threads = [threading.Thread(target=hold) for _ in range(2)]
    for t in threads:
        t.start()
    entered.wait()
    with mujoco_c.quiet_engine():
        with mujoco_c.quiet_engine():
            pass
        release.set()
        for t in threads:
            t.join()
        assert slots()[1] is None  # this scope is still open
    assert slots() == before
    assert ctypes.c_void_p.in_dll(mujoco_c._lib, "mjcb_time").value == before[1]

"""Sensor and actuator shim: encoder quantisation, yaw wrap, noise, eq. (6)."""

import math

import numpy as np
import pytest

from hover_twin import quat
from hover_twin.core.actuator import virtual_input
from shims import voltages
from hover_twin.params import ActuatorParams, SensorParams
from hover_twin.core.sensor import encoder_resolution, noise_multipliers, quantize
from shims import GimbalSensor, VoltageMap

NO_NOISE = (1.0, 1.0, 1.0, 1.0)


def test_encoder_resolution_is_one_count_of_8192():
    assert encoder_resolution(8192) == 2 * math.pi / 8192
    assert math.degrees(encoder_resolution(8192)) == pytest.approx(0.0439453125, abs=1e-12)
    assert encoder_resolution(0) == 0.0


def test_quantised_angles_are_whole_counts_within_half_a_count():
    res = encoder_resolution(8192)
    rng = np.random.default_rng(1)
    sensor = GimbalSensor(SensorParams(noise=0.0))
    for _ in range(2000):
        euler = (rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), rng.uniform(-math.pi, math.pi))
        q = quat.from_euler(*euler)
        measured = sensor.angles(*q)
        true = quat.to_euler(*q)
        for m, t in zip(measured, true):
            counts = m / res
            assert counts == pytest.approx(round(counts), abs=1e-9)
            assert abs(m - t) <= 0.5 * res * (1 + 1e-9)


def test_quantize_picks_the_nearest_count():
    res = 0.1
    assert quantize(0.149, res) == pytest.approx(0.1)
    assert quantize(0.151, res) == pytest.approx(0.2)
    assert quantize(-0.149, res) == pytest.approx(-0.1)
    assert quantize(0.37, 0.0) == 0.37


def test_no_quantisation_and_no_noise_give_the_true_quaternion():
    sensor = GimbalSensor(SensorParams(counts_per_rev=0, noise=0.0))
    q = quat.from_euler(0.3, -0.2, 2.5)
    assert sensor.measure(*q, NO_NOISE) == pytest.approx(q, abs=1e-12)


def test_yaw_wrap_at_180_deg_does_not_jump_the_measured_quaternion():
    sensor = GimbalSensor(SensorParams(noise=0.0))
    prev = None
    # sweep yaw through +180 deg -> -180 deg: the gimbal angle wraps, the quaternion must not
    for yaw in np.radians(np.linspace(170.0, 190.0, 401)):
        q = quat.from_euler(0.1, 0.05, yaw)
        m = sensor.measure(*q, NO_NOISE)
        if prev is not None:
            assert np.linalg.norm(np.subtract(m, prev)) < 1e-2
        prev = m
        # same attitude as the truth (up to the quantisation)
        assert abs(np.dot(m, q)) == pytest.approx(1.0, abs=1e-6)


def test_first_measurement_has_nonnegative_scalar_part():
    sensor = GimbalSensor(SensorParams(noise=0.0))
    q = quat.from_euler(0.1, 0.1, 3.0)
    m = sensor.measure(*(-c for c in q), NO_NOISE)
    assert m[0] >= 0


def test_relative_noise_is_seeded_and_has_the_given_spread():
    a = noise_multipliers(np.random.default_rng(7), 20000, 0.10)
    b = noise_multipliers(np.random.default_rng(7), 20000, 0.10)
    c = noise_multipliers(np.random.default_rng(8), 20000, 0.10)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.shape == (20000, 4)
    assert np.std(a - 1.0) == pytest.approx(0.10, rel=0.02)
    assert np.mean(a) == pytest.approx(1.0, abs=0.003)
    np.testing.assert_array_equal(noise_multipliers(np.random.default_rng(7), 5, 0.0), np.ones((5, 4)))


def test_noisy_measurement_is_a_unit_quaternion_times_each_component_noise():
    sensor = GimbalSensor(SensorParams(counts_per_rev=0, noise=0.1))
    q = quat.from_euler(0.2, 0.1, 0.3)
    noise = (1.1, 0.9, 1.05, 0.95)
    m = sensor.measure(*q, noise)
    raw = np.multiply(q, noise)
    np.testing.assert_allclose(m, raw / np.linalg.norm(raw), rtol=1e-14)
    assert np.linalg.norm(m) == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("vb", [0.0, 2.0, 5.0])
def test_voltage_map_reproduces_u_exactly_when_nothing_saturates(vb):
    rng = np.random.default_rng(3)
    for _ in range(5000):
        u = rng.uniform(-300, 300, 3)
        v1, v2, v3, v4, mask = voltages(*u, vb, math.inf)
        assert mask == 0
        np.testing.assert_allclose(virtual_input(np.array([v1, v2, v3, v4])), u, atol=1e-9, rtol=1e-12)
        assert min(v1, v2, v3, v4) >= vb * (1 - 1e-12)
        # minimal: the smallest motor sits at the bias
        assert min(v1, v2, v3, v4) ** 2 == pytest.approx(vb**2, abs=1e-9)


def test_voltage_map_matches_eq_6_written_out():
    u1, u2, u3, vb = 50.0, -30.0, 12.0, 2.0
    u_hat = (u1 - u2 + u3) / 2
    v2_sq = max(-min(u1, 0), -min(u2, 0) - u_hat) + vb**2
    expect = [math.sqrt(v2_sq + u_hat), math.sqrt(v2_sq), math.sqrt(v2_sq + u_hat + u2), math.sqrt(v2_sq + u1)]
    assert voltages(u1, u2, u3, vb, 24.0)[:4] == pytest.approx(expect, rel=1e-15)


def test_voltage_limit_clips_and_flags_each_motor():
    vmap = VoltageMap(ActuatorParams(bias_voltage=2.0, max_voltage=24.0))
    v1, v2, v3, v4, mask = vmap(0.0, 0.0, 2000.0)  # large yaw demand: V1, V3 up
    assert v1 == 24.0 and v3 == 24.0 and v2 == pytest.approx(2.0) and v4 == pytest.approx(2.0)
    assert mask == 0b0101
    v1, v2, v3, v4, mask = vmap(2000.0, 0.0, 0.0)  # roll demand: V4 up (V1, V3 raised by u_hat)
    assert mask & 0b1000 and v4 == 24.0
    assert all(v >= 2.0 for v in (v1, v2, v3, v4))


def test_voltage_map_propagates_nan_so_the_loop_can_catch_it():
    out = voltages(float("nan"), 0.0, 0.0, 2.0, 24.0)
    assert any(math.isnan(v) for v in out[:4])

"""Property-based tests (hypothesis): quaternion helpers, voltage map, encoder, config loader."""

import math
import tomllib

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from hover_twin import quat
from hover_twin.core.actuator import virtual_input
from shims import voltages
from hover_twin.config import ConfigError, build_config
from hover_twin.params import RunConfig
from hover_twin.core.sensor import encoder_resolution, quantize

finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False)
angle = st.floats(min_value=-math.pi, max_value=math.pi, allow_nan=False)
unit_quat = st.tuples(finite, finite, finite, finite).filter(lambda q: 1e-3 < math.sqrt(sum(c * c for c in q)) < 1e6).map(
    lambda q: tuple(c / math.sqrt(sum(x * x for x in q)) for c in q)
)


@given(angle, st.floats(min_value=-1.5, max_value=1.5), angle)
def test_from_euler_is_a_unit_quaternion(roll, pitch, yaw):
    assert math.isclose(math.sqrt(sum(c * c for c in quat.from_euler(roll, pitch, yaw))), 1.0, abs_tol=1e-14)


@given(angle, st.floats(min_value=-1.55, max_value=1.55), angle)
def test_euler_round_trip_away_from_gimbal_lock(roll, pitch, yaw):
    r, p, y = quat.to_euler(*quat.from_euler(roll, pitch, yaw))
    assert math.isclose(p, pitch, abs_tol=1e-9)
    assert abs(quat.wrap_angle(r - roll)) < 1e-7 and abs(quat.wrap_angle(y - yaw)) < 1e-7


@given(unit_quat)
def test_q_and_minus_q_give_the_same_euler_angles_and_no_error(q):
    a = quat.to_euler(*q)
    b = quat.to_euler(*(-c for c in q))
    assert np.allclose(a, b, atol=1e-9)
    e = quat.error(q, tuple(-c for c in q))
    assert math.isclose(abs(e[0]), 1.0, abs_tol=1e-12) and max(abs(c) for c in e[1:]) < 1e-12


@given(unit_quat, unit_quat)
def test_error_quaternion_is_unit_and_zero_for_equal_attitudes(q, qd):
    e = quat.error(q, qd)
    assert math.isclose(sum(c * c for c in e), 1.0, abs_tol=1e-12)
    assert np.allclose(quat.error(q, q), (1, 0, 0, 0), atol=1e-12)
    # e = qd^-1 (x) q: qd (x) e = q
    qd_e = quat.multiply_array(np.array([qd]), np.array([e]))[0]
    assert np.allclose(qd_e, q, atol=1e-12)


@given(st.floats(min_value=170.0, max_value=190.0), st.floats(min_value=-0.3, max_value=0.3))
def test_yaw_wrap_keeps_the_attitude(yaw_deg, roll):
    q = quat.from_euler(roll, 0.1, math.radians(yaw_deg))
    r, p, y = quat.to_euler(*q)
    assert -math.pi <= y <= math.pi
    q2 = quat.from_euler(r, p, y)
    assert math.isclose(abs(sum(a * b for a, b in zip(q, q2))), 1.0, abs_tol=1e-12)


@given(finite, finite, finite, st.floats(min_value=0, max_value=10))
def test_voltage_map_reproduces_u_and_respects_the_bias(u1, u2, u3, vb):
    v = voltages(u1, u2, u3, vb, math.inf)
    assert v[4] == 0
    scale = 1 + max(abs(u1), abs(u2), abs(u3), vb * vb)
    assert min(v[:4]) ** 2 >= vb * vb - 1e-12 * scale  # V_i >= V_b up to the rounding of V^2
    assert np.allclose(virtual_input(np.array(v[:4])), (u1, u2, u3), atol=1e-9 * (1 + max(abs(u1), abs(u2), abs(u3), vb * vb)))


@given(finite, finite, finite, st.floats(min_value=2.5, max_value=30))
def test_voltage_limit_is_never_exceeded_and_flags_are_exact(u1, u2, u3, vmax):
    v = voltages(u1, u2, u3, 2.0, vmax)
    assert max(v[:4]) <= vmax
    unlimited = voltages(u1, u2, u3, 2.0, math.inf)
    for i in range(4):
        assert bool(v[4] >> i & 1) == (unlimited[i] > vmax)


@given(st.floats(min_value=-10, max_value=10, allow_nan=False), st.sampled_from([8192, 4096, 1000, 7]))
def test_quantiser_error_at_most_half_a_count_and_whole_counts(a, counts):
    res = encoder_resolution(counts)
    q = quantize(a, res)
    assert abs(q - a) <= 0.5 * res * (1 + 1e-9)
    assert math.isclose(q / res, round(q / res), abs_tol=1e-6)
    assert quantize(q, res) == q or math.isclose(quantize(q, res), q, abs_tol=1e-12)


toml_scalar = st.one_of(st.integers(-10, 10), st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5), st.booleans())
toml_value = st.one_of(toml_scalar, st.lists(toml_scalar, max_size=4))
keys = st.sampled_from(["inertia", "thrust_coef", "k", "alpha", "seed", "counts_per_rev", "noise", "name", "duration",
                        "max_voltage", "bias_voltage", "physics_hz", "control_hz", "initial_euler_deg", "filter_init", "bogus"])
tables = st.sampled_from(["plant", "estimates", "gains", "actuator", "sensor", "rates", "scenario", "nope"])


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(tables, st.dictionaries(keys, toml_value, max_size=3), max_size=3))
def test_config_loader_gives_a_config_or_one_clear_error(doc):
    try:
        config = build_config(doc)
    except ConfigError as exc:
        text = str(exc)
        assert text and "\n" not in text and "Traceback" not in text
        return
    assert isinstance(config, RunConfig)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=60))
def test_arbitrary_text_is_toml_or_a_clear_error(text):
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return
    assume(isinstance(doc, dict))
    try:
        build_config(doc)
    except ConfigError as exc:
        assert "\n" not in str(exc)

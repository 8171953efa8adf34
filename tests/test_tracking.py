"""Tracking-error bounds on the paper's scenarios, set from what the twin measures.

Each row: measured value (seed 0, 10 % noise, 8192-count encoders, V_max = 24 V) and a bound with
about 10 % headroom. Metrics: max attitude error angle for t >= 4 s, RMS for t >= 10 s.
Yaw dominates both: it converges much more slowly than roll and pitch (see docs/model.md).
"""

import dataclasses

import numpy as np
import pytest
from conftest import paper_run

from hover_twin.controllers.paper import PaperController
from hover_twin.metrics import compute
from hover_twin.params import RunConfig, ScenarioParams
from hover_twin.result import ExitStatus
from hover_twin.core.simulation import simulate

# scenario, initial deg: (max err t>=4 measured, bound), (rms t>=10 measured, bound)
BOUNDS = {
    ("pitch", 0): ((0.822, 0.95), (0.493, 0.55)),
    ("pitch", 5): ((2.821, 3.10), (0.891, 0.98)),
    ("pitch", 10): ((5.488, 6.00), (1.572, 1.73)),
    ("pitch", 15): ((8.134, 8.90), (2.286, 2.51)),
    ("pitch", 20): ((10.676, 11.70), (2.984, 3.28)),
    ("pitch", 25): ((13.026, 14.30), (3.636, 3.99)),
    ("roll", 0): ((0.443, 0.50), (0.136, 0.15)),
    ("roll", 5): ((2.550, 2.80), (0.738, 0.81)),
    ("roll", 10): ((5.125, 5.63), (1.470, 1.61)),
    ("roll", 15): ((7.675, 8.44), (2.202, 2.42)),
    ("roll", 20): ((10.132, 11.10), (2.913, 3.20)),
    ("roll", 25): ((12.414, 13.60), (3.580, 3.93)),
}


def within_bounds(result, key) -> bool:
    """The band the tests hold a run to: completed, under both bounds, not far better, saturation as measured.

    A 10x larger k tracks better (0.70 deg) but drives the motors into 24 V for 2.9 % of the
    periods: the band catches it by the lower limit and by the saturation, a 10x smaller k by
    the bounds (30 deg).
    """
    (max_measured, max_bound), (_, rms_bound) = BOUNDS[key]
    m = compute(result)
    saturation_ok = m.saturated_fraction == 0.0 if key[1] <= 15 else m.saturated_fraction < 0.005
    return (
        result.status is ExitStatus.COMPLETED
        and 0.7 * max_measured <= m.max_error_deg <= max_bound
        and m.rms_error_deg <= rms_bound
        and saturation_ok
    )


@pytest.mark.parametrize("key", sorted(BOUNDS), ids=lambda k: f"{k[0]}-{k[1]}deg")
def test_tracking_error_within_bounds(key):
    (max_measured, max_bound), (rms_measured, rms_bound) = BOUNDS[key]
    r = paper_run(*key)
    m = compute(r)
    assert r.status is ExitStatus.COMPLETED
    assert m.max_error_deg <= max_bound, f"max error {m.max_error_deg:.3f} deg (measured {max_measured})"
    assert m.rms_error_deg <= rms_bound, f"rms error {m.rms_error_deg:.3f} deg (measured {rms_measured})"
    # and not far better than measured: a change that makes it much better is news too
    assert m.max_error_deg >= 0.7 * max_measured
    assert within_bounds(r, key)


@pytest.mark.parametrize("initial", [0, 5, 10, 15])
@pytest.mark.parametrize("scenario", ["pitch", "roll"])
def test_no_saturation_up_to_15_deg(scenario, initial):
    m = compute(paper_run(scenario, initial))
    assert m.saturated_fraction == 0.0
    assert m.min_voltage_V >= 2.0 - 1e-9


@pytest.mark.parametrize("scenario", ["pitch", "roll"])
def test_20_and_25_deg_starts_touch_the_24_V_limit_briefly(scenario):
    # measured: 0.04 % (20 deg) and 0.15 % (25 deg) of the periods, all in the first second
    for initial in (20, 25):
        r = paper_run(scenario, initial)
        m = compute(r)
        assert 0.0 < m.saturated_fraction < 0.005
        assert r.time_s[r.saturated.any(axis=1)].max() < 1.0


def _scaled_gain(factor):
    c = RunConfig(scenario=ScenarioParams.preset("pitch", initial_euler_deg=(10.0,) * 3))
    return dataclasses.replace(c, gains=dataclasses.replace(c.gains, k=tuple(factor * k for k in c.gains.k)))


@pytest.mark.parametrize("factor", [0.1, 10.0])
def test_bounds_catch_a_10x_gain_error(factor):
    assert not within_bounds(simulate(_scaled_gain(factor)), ("pitch", 10))


def test_bounds_catch_a_flipped_control_sign():
    class Flipped(PaperController):
        def control(self, q, qd):
            out = super().control(q, qd)
            return (-out[0], -out[1], -out[2]) + out[3:]

    config = _scaled_gain(1.0)
    r = simulate(config, controller=Flipped(config.gains, config.estimates, config.rates.control_dt))
    assert not within_bounds(r, ("pitch", 10))


def test_a_different_noise_seed_stays_within_the_bounds():
    for key in [("pitch", 10), ("roll", 25)]:
        r = paper_run(*key, seed=5)
        assert within_bounds(r, key)


def test_tracking_is_a_sinusoid_of_10_deg_at_half_rad_per_s():
    r = paper_run("pitch", 0)
    late = r.time_s >= 10
    np.testing.assert_allclose(r.euler_des_deg[:, 1], 10 * np.sin(0.5 * r.time_s), atol=1e-9)
    assert np.max(np.abs(r.euler_deg[late, 1] - r.euler_des_deg[late, 1])) < 1.0

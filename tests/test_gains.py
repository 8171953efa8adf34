"""check-gains: the numbers of (43) and Assumption 2 for the paper's gains, and the B scale sweep."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hover_twin import quat
from hover_twin.config import build_config
from hover_twin.controllers.paper_gains import analyse, delta_norm, format_analysis, format_scale_sweep, region_deg
from hover_twin.sweep.scale import scale_sweep, scaled
from hover_twin.controllers.paper_params import input_gain_mismatch
from hover_twin.params import RunConfig


def test_paper_gains():
    a = analyse(RunConfig())
    assert a.lam == pytest.approx((0.16655, 0.16655, 0.10000), rel=2e-4)
    assert a.lam_inv_k == pytest.approx((4.2 / a.lam[0], 0.7 / a.lam[1], 0.7 / a.lam[2]))
    assert a.lambda_min_lam_inv_k == pytest.approx(0.7 / 0.16655, rel=2e-4)  # pitch: k = 0.7, Lambda = 0.1666
    assert a.lhs == pytest.approx(a.lambda_min_lam_inv_k * 2.7 / (4.2 + 3.0))
    assert a.lhs == pytest.approx(1.5761, abs=1e-4)
    assert a.epsilon_max == pytest.approx(4 * a.lhs) and a.epsilon_admitted == 1.0
    # epsilon -> 1: (1 - cos(t/2)) + sqrt(2) sin(t/2) = 1 at tan(t/2) = 1/sqrt(2); one axis: t/2 = 45 deg
    assert a.region_any_axis_deg == pytest.approx(2 * math.degrees(math.atan(1 / math.sqrt(2))), abs=1e-6)
    assert a.region_single_axis_deg == pytest.approx(90.0, abs=1e-6)
    assert a.epsilon_needed == pytest.approx(delta_norm(quat.from_euler(*(math.radians(25.0),) * 3)))
    assert 0 < a.epsilon_needed < 1 and a.holds
    text = format_analysis(a)
    assert "left side of (43)" in text and "1.5761" in text and "yes" in text


def test_condition_fails_for_weak_gains_on_an_overestimated_plant():
    # the controller overestimates B by much more: Lambda small, Lambda^-1 k large -- holds easily;
    # the other way round (B underestimated 20x) with small k breaks (43)
    config = build_config({"estimates": {"thrust_coef": 4.317e-5 / 120, "drag_coef": 3.054e-6 / 200}, "gains": {"k": [0.1, 0.1, 0.1]}})
    a = analyse(config)
    assert a.lam[0] > 10 and a.lhs < a.epsilon_needed / 4 and not a.holds
    assert "no" in format_analysis(a).splitlines()[-1]


@settings(max_examples=200, deadline=None)
@given(
    st.floats(0.0, math.pi, allow_nan=False),
    st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(lambda v: sum(x * x for x in v) > 1e-6),
)
def test_delta_norm_is_the_induced_infinity_norm(theta, axis):
    n = np.array(axis) / np.linalg.norm(axis)
    e = np.concatenate([[math.cos(theta / 2)], math.sin(theta / 2) * n])
    ex = np.array([[0, -e[3], e[2]], [e[3], 0, -e[1]], [-e[2], e[1], 0]])
    delta = ex + (e[0] - 1.0) * np.eye(3)
    assert delta_norm(e) == pytest.approx(np.abs(delta).sum(axis=1).max(), abs=1e-12)
    # the region bounds: below the any-axis angle the assumption holds for every axis
    eps = delta_norm(e)
    assert math.degrees(theta) <= region_deg(eps, 1.0) + 1e-6
    assert math.degrees(theta) >= region_deg(eps, math.sqrt(2.0)) - 1e-6


def test_scaled_plant_scales_lambda():
    c = scaled(RunConfig(), 2.5)
    assert input_gain_mismatch(c) == pytest.approx(tuple(2.5 * v for v in input_gain_mismatch(RunConfig())), rel=1e-12)


def test_scale_sweep_brackets_the_converging_range():
    # short runs of the 5 and 10 deg starts: far too weak and far too strong B must fail, 1 converge
    base = build_config({"scenario": {"duration": 12.0}})
    s = scale_sweep(base, angles=(5.0, 10.0), coarse=(1 / 64, 1.0, 256.0), refine=1, workers=0)
    ok = dict(zip(s.factors, s.converged))
    assert ok[1.0] and not ok[1 / 64] and not ok[256.0]
    assert s.bracket_low < s.smallest <= 1.0 <= s.largest < s.bracket_high
    assert len(s.factors) == 5 and s.runs == 5 * 4
    assert "converges for B scale factors" in format_scale_sweep(s, base)

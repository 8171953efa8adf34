"""Quanser's LQR (controller name "lqr") on the paper's four scenarios: bounds set from what the twin
measures, and proof that each bound can fail.

Measured (seed 0, 10 % noise, 8192-count encoders, V_max = 24 V, 20 s; max error angle for
t >= 4 s, RMS for t >= 10 s, "axis" = the tracked axis' Euler error, sat = fraction of periods with
a motor at 24 V):

| scenario         | controller     | max    | rms   | axis max | axis rms | sat   |
|------------------|----------------|--------|-------|----------|----------|-------|
| pitch            | paper          | 5.488  | 1.572 | 1.827    | 0.490    | 0     |
| pitch            | LQR V_bias 2   | 9.209  | 7.000 | 7.238    | 4.817    | 0.541 |
| pitch            | LQR V_bias 12  | 5.132  | 3.565 | 4.500    | 2.831    | 0.615 |
| roll             | paper          | 5.125  | 1.470 | 0.448    | 0.132    | 0     |
| roll             | LQR V_bias 2   | 10.105 | 7.028 | 7.287    | 4.892    | 0.523 |
| roll             | LQR V_bias 12  | 5.847  | 3.361 | 5.192    | 2.629    | 0.605 |
| pitch-experiment | paper          | 1.216  | 0.628 | 0.853    | 0.531    | 0     |
| pitch-experiment | LQR V_bias 2   | 9.905  | 5.297 | 4.334    | 2.039    | 0.754 |
| pitch-experiment | LQR V_bias 12  | 4.759  | 2.999 | 4.234    | 2.357    | 0.874 |
| roll-experiment  | paper          | 1.616  | 0.208 | 0.437    | 0.132    | 0     |
| roll-experiment  | LQR V_bias 2   | 10.782 | 6.596 | 3.965    | 2.174    | 0.762 |
| roll-experiment  | LQR V_bias 12  | 4.823  | 3.086 | 4.459    | 2.207    | 0.881 |

The LQR is Quanser's design as setup_lab_hover.m ships it: Q = diag(150, 100, 100, 0, 20, 20),
R = 0.01 I4, V_bias = 2 V (the default); the 12 V rows are the same gain with a non-default bias.
The paper's law tracks the sine on its axis 2.5-16x better. From the 10 deg starts the LQR holds
yaw better than the paper's law only with the 12 V bias (2.9-3.0 vs 5.1-5.3 deg); at 2 V it does
worse (7.0-7.2 deg). The LQR's figures are set by the noise: its 20 Hz rate filter differentiates
the 10 % quaternion noise and the rate gains (31-34 V s/rad) turn it into voltage chatter between
0 V and 24 V for half the periods or more; clipped at 0 V a 2 V bias leaves that chatter lopsided.
Without noise it tracks within 2.36 deg and touches 24 V in 0.03 % of the periods (2 V).
"""

import dataclasses

import numpy as np
import pytest
from conftest import paper_run

from hover_twin.controllers.lqr import P_K, LqrController
from hover_twin.metrics import compute
from hover_twin.params import ControllerParams, RunConfig, ScenarioParams
from hover_twin.result import ExitStatus
from hover_twin.core.simulation import simulate

SCENARIOS = ("pitch", "roll", "pitch-experiment", "roll-experiment")
AXIS = {"roll": 0, "pitch": 1}
MAX_LOWER = 0.7  # and not far better than measured: a change that makes it much better is news too
SAT_BAND = 0.05  # |saturated fraction - measured|; seeds 0, 5, 7 spread by <= 0.03
DEFAULT_BIAS = RunConfig().lqr.bias_voltage  # 2 V, Quanser's; the 12 V rows are a non-default comparison

# (scenario, V_bias): (measured, bound) of max error (t >= 4 s), RMS (t >= 10 s), the tracked
# axis' max and RMS, and the measured saturated fraction; bounds ~15 % above the measured figure
BOUNDS = {
    ("pitch", 2.0): dict(max=(9.209, 10.60), rms=(7.000, 8.05), axis_max=(7.238, 8.33), axis_rms=(4.817, 5.54), sat=0.5409),
    ("pitch", 12.0): dict(max=(5.132, 5.91), rms=(3.565, 4.10), axis_max=(4.500, 5.18), axis_rms=(2.831, 3.26), sat=0.6153),
    ("roll", 2.0): dict(max=(10.105, 11.63), rms=(7.028, 8.09), axis_max=(7.287, 8.39), axis_rms=(4.892, 5.63), sat=0.5234),
    ("roll", 12.0): dict(max=(5.847, 6.73), rms=(3.361, 3.87), axis_max=(5.192, 5.98), axis_rms=(2.629, 3.03), sat=0.6053),
    ("pitch-experiment", 2.0): dict(max=(9.905, 11.40), rms=(5.297, 6.10), axis_max=(4.334, 4.99), axis_rms=(2.039, 2.35), sat=0.7539),
    ("pitch-experiment", 12.0): dict(max=(4.759, 5.48), rms=(2.999, 3.45), axis_max=(4.234, 4.87), axis_rms=(2.357, 2.72), sat=0.8737),
    ("roll-experiment", 2.0): dict(max=(10.782, 12.40), rms=(6.596, 7.59), axis_max=(3.965, 4.56), axis_rms=(2.174, 2.51), sat=0.7624),
    ("roll-experiment", 12.0): dict(max=(4.823, 5.55), rms=(3.086, 3.55), axis_max=(4.459, 5.13), axis_rms=(2.207, 2.54), sat=0.8807),
}  # fmt: skip
KEYS = sorted(BOUNDS)


def _id(key):
    return f"{key[0]}-{key[1]:g}V"


def lqr_config(scenario: str, bias_voltage: float, **lqr) -> RunConfig:
    config = RunConfig(scenario=ScenarioParams.preset(scenario), controller=ControllerParams(name="lqr"))
    return dataclasses.replace(config, lqr=dataclasses.replace(config.lqr, bias_voltage=bias_voltage, **lqr))


def _figures(result):
    m = compute(result)
    axis = AXIS[result.config.scenario.track_axis]
    return m, m.max_axis_error_deg[axis], m.rms_axis_error_deg[axis]


def failed_checks(result, key) -> list[str]:
    """The checks of the band a run is held to that it fails (empty: within bounds)."""
    b = BOUNDS[key]
    m, axis_max, axis_rms = _figures(result)
    checks = {
        "completed": result.status is ExitStatus.COMPLETED,
        "max": MAX_LOWER * b["max"][0] <= m.max_error_deg <= b["max"][1],
        "rms": m.rms_error_deg <= b["rms"][1],
        "axis_max": axis_max <= b["axis_max"][1],
        "axis_rms": axis_rms <= b["axis_rms"][1],
        "saturation": abs(m.saturated_fraction - b["sat"]) <= SAT_BAND,
    }
    return [name for name, ok in checks.items() if not ok]


def within_bounds(result, key) -> bool:
    return not failed_checks(result, key)


_RUNS: dict = {}


def lqr_run(key):
    if key not in _RUNS:
        _RUNS[key] = simulate(lqr_config(*key))
    return _RUNS[key]


@pytest.mark.parametrize("key", KEYS, ids=_id)
def test_lqr_tracking_error_within_bounds(key):
    b = BOUNDS[key]
    r = lqr_run(key)
    m, axis_max, axis_rms = _figures(r)
    assert r.status is ExitStatus.COMPLETED, r.message
    assert m.max_error_deg <= b["max"][1], f"max error {m.max_error_deg:.3f} deg (measured {b['max'][0]})"
    assert m.max_error_deg >= MAX_LOWER * b["max"][0], f"max error {m.max_error_deg:.3f} deg (measured {b['max'][0]})"
    assert m.rms_error_deg <= b["rms"][1], f"rms error {m.rms_error_deg:.3f} deg (measured {b['rms'][0]})"
    assert axis_max <= b["axis_max"][1], f"tracked axis max {axis_max:.3f} deg (measured {b['axis_max'][0]})"
    assert axis_rms <= b["axis_rms"][1], f"tracked axis rms {axis_rms:.3f} deg (measured {b['axis_rms'][0]})"
    assert abs(m.saturated_fraction - b["sat"]) <= SAT_BAND, f"saturated {m.saturated_fraction:.4f} (measured {b['sat']})"
    assert m.min_voltage_V >= 0.0 and m.max_voltage_V <= 24.0
    assert within_bounds(r, key)


# --- each bound can fail ---------------------------------------------------------------------


@pytest.mark.parametrize("factor", [100.0, 0.01])
@pytest.mark.parametrize("key", KEYS, ids=_id)
def test_bounds_catch_scaled_weights(key, factor):
    # q_diag x 100: angle gains x 10, yaw-rate gain x 3.2, pitch and roll rate gains x 9.3; x 0.01:
    # x 0.1, x 0.32 and x 0.15 (the yaw-rate weight stays 0)
    q = RunConfig().lqr.q_diag
    r = simulate(lqr_config(*key, q_diag=tuple(factor * v for v in q)))
    assert not within_bounds(r, key)


def _with_gain(config, change) -> LqrController:
    """The config's LQR with K (twin rotors 1..4 x state) replaced by change(K)."""
    ctl = LqrController(config.lqr, config.rates.control_dt)
    params = ctl.params.copy()
    gain = params[P_K : P_K + 24].reshape(4, 6).copy()
    params[P_K : P_K + 24] = change(gain).ravel()
    ctl.params = params
    return ctl


@pytest.mark.parametrize("factor", [10.0, 0.1])
@pytest.mark.parametrize("key", KEYS, ids=_id)
def test_bounds_catch_a_10x_gain_error(key, factor):
    # x 10 saturates nearly every period; x 0.1 at 2 V leaves the motors too weak (34-44 deg); at 12 V
    # it tracks a little *better* under this noise (4.5-5.2 deg) and hardly saturates: caught by the
    # saturation band
    config = lqr_config(*key)
    r = simulate(config, controller=_with_gain(config, lambda k: factor * k))
    assert not within_bounds(r, key)


MAPPING_ERRORS = {
    "front-back-swapped": (2, 1, 0, 3),  # rotors 1 and 3: the pitch feedback reversed
    "left-right-swapped": (0, 3, 2, 1),  # rotors 2 and 4: the roll feedback reversed
    "spin-pairs-swapped": (1, 0, 3, 2),  # 1<->2, 3<->4: yaw reversed and the axes mixed: diverges
}


@pytest.mark.parametrize("mapping", sorted(MAPPING_ERRORS))
@pytest.mark.parametrize("key", KEYS, ids=_id)
def test_bounds_catch_a_rotor_mapping_error(key, mapping):
    config = lqr_config(*key)
    rows = list(MAPPING_ERRORS[mapping])
    r = simulate(config, controller=_with_gain(config, lambda k: k[rows]))
    assert not within_bounds(r, key)
    assert r.status is not ExitStatus.COMPLETED or compute(r).max_error_deg > 30.0  # measured 37-50 deg


def test_a_gain_copied_through_the_controller_interface_is_the_config_run():
    # the failure tests above run through simulate(config, controller=...): unchanged K gives the config's rows
    config = lqr_config("pitch", DEFAULT_BIAS)
    r = simulate(config, controller=_with_gain(config, lambda k: k))
    np.testing.assert_array_equal(r.raw, lqr_run(("pitch", DEFAULT_BIAS)).raw)
    assert config.lqr == RunConfig().lqr  # the default LQR, as Quanser ships it


# --- the comparison with the paper's law ------------------------------------------------------


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_paper_law_tracks_its_axis_better_than_the_lqr_under_noise(scenario):
    paper = paper_run(scenario, 10.0 if scenario in ("pitch", "roll") else 0.0)
    assert paper.config.scenario == ScenarioParams.preset(scenario)
    _, paper_axis, _ = _figures(paper)
    for bias in (2.0, 12.0):
        _, lqr_axis, _ = _figures(lqr_run((scenario, bias)))
        assert 1.5 * paper_axis < lqr_axis  # measured ratios 2.46 (pitch, 12 V) to 16.3 (roll, 2 V)
    assert compute(paper).saturated_fraction == 0.0


@pytest.mark.parametrize("scenario", ["pitch", "roll"])
def test_lqr_holds_yaw_from_the_10_deg_start_better_than_the_paper_only_at_12_v(scenario):
    paper_yaw = compute(paper_run(scenario, 10.0)).max_axis_error_deg[2]
    at_12 = compute(lqr_run((scenario, 12.0))).max_axis_error_deg[2]
    at_2 = compute(lqr_run((scenario, 2.0))).max_axis_error_deg[2]
    assert at_12 < 0.7 * paper_yaw  # measured 2.93 vs 5.33 (pitch), 3.03 vs 5.12 (roll)
    assert at_2 > 1.15 * paper_yaw  # measured 7.03 (pitch), 7.18 (roll)


@pytest.mark.parametrize("bias,quiet_max,quiet_sat", [(2.0, 2.359, 0.0003), (12.0, 2.342, 0.0017)])
def test_noise_is_what_drives_the_lqr_into_saturation(bias, quiet_max, quiet_sat):
    config = lqr_config("pitch", bias)
    quiet = simulate(dataclasses.replace(config, sensor=dataclasses.replace(config.sensor, noise=0.0)))
    m = compute(quiet)
    assert m.saturated_fraction < 0.01  # measured: quiet_sat
    assert 0.7 * quiet_max < m.max_error_deg < 1.15 * quiet_max  # the lag of a zero desired rate
    assert compute(lqr_run(("pitch", bias))).saturated_fraction > 0.45  # measured 0.54 (2 V), 0.62 (12 V)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_the_command_rate_limit_does_not_act_on_the_papers_references(scenario):
    """Their references move at 5 deg/s at most, far below Quanser's 60 deg/s: the run with the
    limit is the run without it, to the bit."""
    limited = lqr_run((scenario, DEFAULT_BIAS))
    free = simulate(lqr_config(scenario, DEFAULT_BIAS, command_rate_limit_deg_s=float("inf")))
    np.testing.assert_array_equal(limited.raw, free.raw)


def test_the_command_rate_limit_shapes_a_fast_reference():
    fast = ScenarioParams(name="custom", track_axis="pitch", amplitude_deg=20.0, frequency=10.0, duration=4.0)  # 200 deg/s peaks
    config = dataclasses.replace(lqr_config("pitch", DEFAULT_BIAS), scenario=fast)
    limited = simulate(config)
    free = simulate(dataclasses.replace(config, lqr=dataclasses.replace(config.lqr, command_rate_limit_deg_s=float("inf"))))
    dt = config.rates.control_dt
    ref = limited.signal("pitch_des_rad")
    assert np.abs(np.diff(ref)).max() <= np.radians(60.0) * dt * (1 + 1e-12)
    assert np.abs(np.diff(free.signal("pitch_des_rad"))).max() > 3 * np.radians(60.0) * dt
    assert np.abs(ref).max() < 0.8 * np.abs(free.signal("pitch_des_rad")).max()  # the slewing reference falls short of 20 deg

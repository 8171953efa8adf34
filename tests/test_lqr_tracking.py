"""Quanser's LQR (controller name "lqr") on the paper's four scenarios: bounds set from what the twin
measures, and proof that each bound can fail.

Measured (seed 0, 10 % noise, 8192-count encoders, V_max = 24 V, 20 s; max error angle for
t >= 4 s, RMS for t >= 10 s, "axis" = the tracked axis' Euler error, sat = fraction of periods with
a motor at 24 V):

| scenario         | controller     | max   | rms   | axis max | axis rms | sat   |
|------------------|----------------|-------|-------|----------|----------|-------|
| pitch            | paper          | 5.488 | 1.572 | 1.827    | 0.490    | 0     |
| pitch            | LQR V_bias 12  | 4.059 | 1.931 | 3.793    | 1.516    | 0.596 |
| pitch            | LQR V_bias 2   | 5.128 | 3.682 | 4.023    | 2.423    | 0.475 |
| roll             | paper          | 5.125 | 1.470 | 0.448    | 0.132    | 0     |
| roll             | LQR V_bias 12  | 4.480 | 1.937 | 4.202    | 1.533    | 0.589 |
| roll             | LQR V_bias 2   | 5.959 | 3.750 | 4.789    | 2.517    | 0.468 |
| pitch-experiment | paper          | 1.216 | 0.628 | 0.853    | 0.531    | 0     |
| pitch-experiment | LQR V_bias 12  | 3.639 | 1.747 | 3.607    | 1.308    | 0.889 |
| pitch-experiment | LQR V_bias 2   | 5.394 | 2.824 | 3.254    | 1.316    | 0.755 |
| roll-experiment  | paper          | 1.616 | 0.208 | 0.437    | 0.132    | 0     |
| roll-experiment  | LQR V_bias 12  | 3.696 | 1.827 | 3.523    | 1.335    | 0.893 |
| roll-experiment  | LQR V_bias 2   | 6.157 | 3.337 | 2.826    | 1.448    | 0.754 |

The paper's law tracks the sine on its axis 2-10x better; the LQR holds yaw better from the
10 deg starts (1.7 vs 5.3 deg: the paper's yaw converges slowly). The LQR's figures are set by the
noise: its 20 Hz rate filter differentiates the 10 % quaternion noise and the rate gain
(36-47 V s/rad) turns it into voltage chatter between 0 V and 24 V for half the periods or more.
Without noise it tracks within 1.36 deg and touches 24 V in 0.3 % of the periods.
"""

import dataclasses

import numpy as np
import pytest
from conftest import paper_run

from hover_twin.controllers.lqr import P_K, LqrController
from hover_twin.metrics import compute
from hover_twin.params import ControllerParams, RunConfig, ScenarioParams
from hover_twin.result import ExitStatus
from hover_twin.simulate import simulate

SCENARIOS = ("pitch", "roll", "pitch-experiment", "roll-experiment")
AXIS = {"roll": 0, "pitch": 1}
MAX_LOWER = 0.7  # and not far better than measured: a change that makes it much better is news too
SAT_BAND = 0.05  # |saturated fraction - measured|; seeds 0, 5, 7 spread by <= 0.03

# (scenario, V_bias): (measured, bound) of max error (t >= 4 s), RMS (t >= 10 s), the tracked
# axis' max and RMS, and the measured saturated fraction; bounds ~15 % above the measured figure
BOUNDS = {
    ("pitch", 12.0): dict(max=(4.059, 4.67), rms=(1.931, 2.23), axis_max=(3.793, 4.37), axis_rms=(1.516, 1.75), sat=0.5963),
    ("pitch", 2.0): dict(max=(5.128, 5.90), rms=(3.682, 4.24), axis_max=(4.023, 4.63), axis_rms=(2.423, 2.79), sat=0.4747),
    ("roll", 12.0): dict(max=(4.480, 5.16), rms=(1.937, 2.23), axis_max=(4.202, 4.84), axis_rms=(1.533, 1.77), sat=0.5888),
    ("roll", 2.0): dict(max=(5.959, 6.86), rms=(3.750, 4.32), axis_max=(4.789, 5.51), axis_rms=(2.517, 2.90), sat=0.4684),
    ("pitch-experiment", 12.0): dict(max=(3.639, 4.19), rms=(1.747, 2.01), axis_max=(3.607, 4.15), axis_rms=(1.308, 1.51), sat=0.8894),
    ("pitch-experiment", 2.0): dict(max=(5.394, 6.21), rms=(2.824, 3.25), axis_max=(3.254, 3.75), axis_rms=(1.316, 1.52), sat=0.7553),
    ("roll-experiment", 12.0): dict(max=(3.696, 4.26), rms=(1.827, 2.11), axis_max=(3.523, 4.06), axis_rms=(1.335, 1.54), sat=0.8927),
    ("roll-experiment", 2.0): dict(max=(6.157, 7.09), rms=(3.337, 3.84), axis_max=(2.826, 3.25), axis_rms=(1.448, 1.67), sat=0.7540),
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
    # q_diag x 100: angle gains x 10, rate gains x 5.5-8.9; x 0.01: x 0.1 and x 0.18-0.28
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
    # x 10 saturates nearly every period; x 0.1 tracks *better* under this noise (2.6 deg) and
    # hardly saturates: caught by the lower limit and the saturation band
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
    assert r.status is not ExitStatus.COMPLETED or compute(r).max_error_deg > 30.0  # measured 37-48 deg


def test_a_gain_copied_through_the_controller_interface_is_the_config_run():
    # the failure tests above run through simulate(config, controller=...): unchanged K gives the config's rows
    config = lqr_config("pitch", 12.0)
    r = simulate(config, controller=_with_gain(config, lambda k: k))
    np.testing.assert_array_equal(r.raw, lqr_run(("pitch", 12.0)).raw)


# --- the comparison with the paper's law ------------------------------------------------------


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_paper_law_tracks_its_axis_better_than_the_lqr_under_noise(scenario):
    paper = paper_run(scenario, 10.0 if scenario in ("pitch", "roll") else 0.0)
    assert paper.config.scenario == ScenarioParams.preset(scenario)
    _, paper_axis, _ = _figures(paper)
    for bias in (12.0, 2.0):
        _, lqr_axis, _ = _figures(lqr_run((scenario, bias)))
        assert 1.5 * paper_axis < lqr_axis  # measured ratios 2.08 (pitch, 12 V) to 10.7 (roll, 2 V)
    assert compute(paper).saturated_fraction == 0.0


@pytest.mark.parametrize("scenario", ["pitch", "roll"])
def test_lqr_holds_yaw_better_from_the_10_deg_start(scenario):
    paper_yaw = compute(paper_run(scenario, 10.0)).max_axis_error_deg[2]
    lqr_yaw = compute(lqr_run((scenario, 12.0))).max_axis_error_deg[2]
    assert lqr_yaw < 0.5 * paper_yaw  # measured 1.66 vs 5.33 (pitch), 1.71 vs 5.12 (roll)


def test_noise_is_what_drives_the_lqr_into_saturation():
    config = lqr_config("pitch", 12.0)
    quiet = simulate(dataclasses.replace(config, sensor=dataclasses.replace(config.sensor, noise=0.0)))
    m = compute(quiet)
    assert m.saturated_fraction < 0.01  # measured 0.0031
    assert m.max_error_deg < 1.5  # measured 1.355
    assert compute(lqr_run(("pitch", 12.0))).saturated_fraction > 0.5


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_the_command_rate_limit_does_not_act_on_the_papers_references(scenario):
    """Their references move at 5 deg/s at most, far below Quanser's 60 deg/s: the run with the
    limit is the run without it, to the bit."""
    limited = lqr_run((scenario, 12.0))
    free = simulate(lqr_config(scenario, 12.0, command_rate_limit_deg_s=float("inf")))
    np.testing.assert_array_equal(limited.raw, free.raw)


def test_the_command_rate_limit_shapes_a_fast_reference():
    fast = ScenarioParams(name="custom", track_axis="pitch", amplitude_deg=20.0, frequency=10.0, duration=4.0)  # 200 deg/s peaks
    config = dataclasses.replace(lqr_config("pitch", 12.0), scenario=fast)
    limited = simulate(config)
    free = simulate(dataclasses.replace(config, lqr=dataclasses.replace(config.lqr, command_rate_limit_deg_s=float("inf"))))
    dt = config.rates.control_dt
    ref = limited.signal("pitch_des_rad")
    assert np.abs(np.diff(ref)).max() <= np.radians(60.0) * dt * (1 + 1e-12)
    assert np.abs(np.diff(free.signal("pitch_des_rad"))).max() > 3 * np.radians(60.0) * dt
    assert np.abs(ref).max() < 0.8 * np.abs(free.signal("pitch_des_rad")).max()  # the slewing reference falls short of 20 deg

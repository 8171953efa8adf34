"""TOML configuration: defaults, overrides, round trip, and one row per kind of bad input."""

import math
import pytest

from hover_twin.config import ConfigError, build_config, load_config, read_toml, to_toml
from hover_twin.controllers.paper_params import input_gain_mismatch
from hover_twin.params import RunConfig, ScenarioParams

ISSUE_EXAMPLE = """
[plant]
inertia = [0.0552, 0.0552, 0.110]
thrust_coef = 3.935e-6
drag_coef = 1.193e-7
voltage_const = 54.945
arm_length = 0.197
rotor_inertia = 3.0e-5
motor_time_constant = 0.0
tilt_limit_deg = 37.5
[estimates]
thrust_coef = 4.317e-5
drag_coef = 3.054e-6
voltage_const = 34.341
arm_length = 0.276
[gains]
alpha = [2.7, 3.0, 3.0]
k = [4.2, 0.7, 0.7]
filter_init = "zero"
[actuator]
bias_voltage = 2.0
max_voltage = 24.0
[sensor]
counts_per_rev = 8192
noise = 0.10
seed = 0
[rates]
physics_hz = 1000
control_hz = 500
[scenario]
name = "pitch"
initial_euler_deg = [10.0, 10.0, 10.0]
duration = 20.0
amplitude_deg = 10.0
frequency = 0.5
"""


def test_the_documented_example_equals_the_defaults(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(ISSUE_EXAMPLE)
    assert load_config(path) == RunConfig()
    assert load_config(None) == RunConfig()


def test_derived_input_gains_match_conventions():
    c = RunConfig()
    assert c.plant.input_gain == pytest.approx((2.3403e-3, 2.3403e-3, 3.6016e-4), rel=1e-4)
    assert c.estimates.input_gain == pytest.approx((1.40513e-2, 1.40513e-2, 3.60160e-3), rel=1e-5)
    assert input_gain_mismatch(c) == pytest.approx((0.16655, 0.16655, 0.10000), rel=1e-4)


def test_overrides_win_over_the_file(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('[scenario]\nname = "roll"\nduration = 5.0\n[sensor]\nseed = 3\n')
    c = load_config(path, {"scenario": {"duration": 2.0}, "sensor": {"seed": 9}})
    assert c.scenario.name == "roll" and c.scenario.track_axis == "roll"
    assert c.scenario.duration == 2.0 and c.sensor.seed == 9


def test_experiment_presets_start_from_rest_with_a_step_on_the_other_axis():
    c = build_config({"scenario": {"name": "pitch-experiment"}})
    assert c.scenario.initial_euler_deg == (0.0, 0.0, 0.0)
    assert c.scenario.track_axis == "pitch" and c.scenario.step_deg == (10.0, 0.0, 0.0)
    c = build_config({"scenario": {"name": "roll-experiment", "initial_euler_deg": [1, 2, 3]}})
    assert c.scenario.step_deg == (0.0, 10.0, 0.0) and c.scenario.initial_euler_deg == (1.0, 2.0, 3.0)


def test_custom_scenario_takes_axis_and_steps():
    c = build_config({"scenario": {"name": "custom", "track_axis": "yaw", "step_deg": [0, 5, 0]}})
    assert c.scenario == ScenarioParams(name="custom", track_axis="yaw", step_deg=(0.0, 5.0, 0.0))


def test_inf_is_accepted_for_the_voltage_and_tilt_limits():
    c = build_config(read_toml_text("[actuator]\nmax_voltage = inf\n[plant]\ntilt_limit_deg = inf\n"))
    assert c.actuator.max_voltage == math.inf and not c.plant.tilt_limited


def read_toml_text(text):
    import tomllib

    return tomllib.loads(text)


def test_to_toml_round_trips():
    for c in (RunConfig(), RunConfig().ideal(), build_config({"scenario": {"name": "custom", "track_axis": "none"}})):
        assert build_config(read_toml_text(to_toml(c))) == c


BAD = [
    # (toml text, words the one-line message must contain)
    ("[plant\ninertia = 1", "not valid TOML"),
    ("[plants]\n", "unknown table [plants]"),
    ("[plant]\nmass = 3.0\n", "unknown key plant.mass"),
    ("[plant]\ninertia = 0.05\n", "plant.inertia: expected a list of 3 numbers"),
    ("[plant]\ninertia = [0.05, 0.05]\n", "plant.inertia: expected a list of 3 numbers, got a list of 2"),
    ("[plant]\ninertia = [0.05, 0.05, \"x\"]\n", "plant.inertia[2]: expected a number"),
    ("[plant]\ninertia = [0.05, 0.05, 0.5]\n", "plant.inertia: not physical"),
    ("[plant]\ninertia = [0.05, -0.05, 0.05]\n", "plant.inertia[1]: expected a finite number > 0"),
    ("[plant]\nthrust_coef = 0.0\n", "plant.thrust_coef: expected a finite number > 0"),
    ("[plant]\ndrag_coef = -1e-7\n", "plant.drag_coef"),
    ("[plant]\nvoltage_const = nan\n", "plant.voltage_const: expected a finite number > 0"),
    ("[plant]\narm_length = inf\n", "plant.arm_length"),
    ("[plant]\nrotor_inertia = -1.0\n", "plant.rotor_inertia: expected a finite number >= 0"),
    ("[plant]\ntilt_limit_deg = 95\n", "plant.tilt_limit_deg"),
    ("[plant]\nrotor_reaction = 1\n", "plant.rotor_reaction: expected true or false"),
    ("[plant]\ninertia = [0.004, 0.004, 0.006]\n", "too small for four rotors"),
    ("[estimates]\nthrust_coef = \"big\"\n", "estimates.thrust_coef: expected a number, got a string"),
    ("[gains]\nk = [4.2, 0.0, 0.7]\n", "gains.k[1]: expected a finite number > 0"),
    ("[gains]\nalpha = [2.7, 3.0]\n", "gains.alpha: expected a list of 3 numbers"),
    ("[gains]\nfilter_init = \"warm\"\n", "gains.filter_init"),
    ("[actuator]\nmax_voltage = 2.0\n", "actuator.max_voltage: must exceed bias_voltage"),
    ("[actuator]\nbias_voltage = -1.0\n", "actuator.bias_voltage"),
    ("[sensor]\ncounts_per_rev = 8192.5\n", "sensor.counts_per_rev: expected an integer"),
    ("[sensor]\ncounts_per_rev = -1\n", "sensor.counts_per_rev"),
    ("[sensor]\nnoise = -0.1\n", "sensor.noise"),
    ("[sensor]\nseed = true\n", "sensor.seed: expected an integer, got a boolean"),
    ("[rates]\ncontrol_hz = 300\n", "rates.control_hz: physics_hz / control_hz must be a whole number"),
    ("[rates]\nphysics_hz = 0\n", "rates.physics_hz"),
    ("[scenario]\nduration = 0\n", "scenario.duration"),
    ("[scenario]\nduration = -5\n", "scenario.duration"),
    ("[scenario]\nname = \"loop\"\n", "scenario.name: expected one of"),
    ("[scenario]\nname = \"custom\"\ntrack_axis = \"z\"\n", "scenario.track_axis"),
    ("[scenario]\ntrack_axis = \"roll\"\n", "scenario.track_axis: only for scenario.name = \"custom\""),
    ("[scenario]\ninitial_euler_deg = [30.0, 30.0, 0.0]\n", "beyond plant.tilt_limit_deg"),
    ("[scenario]\ninitial_euler_deg = [0.0, 89.5, 0.0]\n", "gimbal lock"),
    ("plant = 3\n", "plant: expected a table"),
    ("[scenario]\nduration = 0.003\n", "not a whole number of control periods"),
    ("[scenario]\nduration = 1e300\n", "scenario.duration: 1e+300 s is longer than the longest run, 1e+06 s"),
    ("[scenario]\nduration = 1000002.0\n", "scenario.duration: 1e+06 s is longer than the longest run"),
    ("[plant]\nthrust_linear_V = 1e300\n", "plant.thrust_linear_V: expected at most 1000 V"),
    ("[plant]\nthrust_linear_V = 1000.5\n", "plant.thrust_linear_V: expected at most 1000 V"),
    ("[plant]\nthrust_deadzone_V = 30.0\n", "plant.thrust_deadzone_V: 30 V is not below actuator.max_voltage = 24 V"),
    ("[plant]\nthrust_deadzone_V = 24.0\n", "plant.thrust_deadzone_V: 24 V is not below actuator.max_voltage = 24 V"),
    ("[plant]\nthrust_deadzone_V = 10.0\n[actuator]\nmax_voltage = 9.0\n", "plant.thrust_deadzone_V: 10 V is not below"),
]


def test_the_bounds_of_the_new_checks_are_inclusive_where_they_say_at_most():
    config = build_config({"plant": {"thrust_linear_V": 1000.0, "thrust_deadzone_V": 23.9}, "scenario": {"duration": 1e6}})
    assert config.plant.thrust_linear_V == 1000.0 and config.n_periods == 500_000_000
    assert build_config({"plant": {"thrust_deadzone_V": 30.0}, "actuator": {"max_voltage": math.inf}}).plant.thrust_deadzone_V == 30.0


def test_a_scenario_name_cannot_disagree_with_its_axis():
    from hover_twin.params import ParameterError

    with pytest.raises(ParameterError, match="tracks roll"):
        ScenarioParams(name="roll")  # the default track_axis is pitch
    assert ScenarioParams.preset("roll").track_axis == "roll"


@pytest.mark.parametrize("text,words", BAD, ids=[w for _, w in BAD])
def test_bad_config_gives_one_clear_line(tmp_path, text, words):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert words in message
    assert "\n" not in message.strip()


def test_missing_and_unreadable_config_files(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        load_config(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="is a directory"):
        load_config(tmp_path)
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ConfigError, match="not UTF-8"):
        read_toml(binary)


def test_sweep_table_is_left_to_the_sweep_command():
    assert build_config({"sweep": {"anything": 1}}) == RunConfig()


def test_no_tilt_limit_allows_any_start():
    c = build_config({"scenario": {"initial_euler_deg": [30.0, 30.0, 0.0]}, "plant": {"tilt_limit_deg": math.inf}})
    assert c.scenario.initial_euler_deg == (30.0, 30.0, 0.0)


def test_ideal_flag_applies_before_the_tilt_check(capsys):
    from hover_twin.cli import main

    assert main(["run", "--ideal", "--initial-euler", "40", "40", "0", "--duration", "1"]) == 0
    assert main(["run", "--initial-euler", "40", "40", "0", "--duration", "1"]) == 2
    assert "beyond plant.tilt_limit_deg" in capsys.readouterr().err


def test_ideal_equals_the_overrides_of_the_flag():
    from hover_twin.params import IDEAL_OVERRIDES

    assert build_config({k: dict(v) for k, v in IDEAL_OVERRIDES.items()}) == RunConfig().ideal()

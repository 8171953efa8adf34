"""A rig's log fitted and judged: the closed-loop fit of identify on a QUARC folder the twin wrote
with plant values the test hides, and compare on it. Every log here is the twin's own."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from hover_twin.cli import main
from hover_twin.config import build_config
from hover_twin.identify import LogError, identify_plant
from hover_twin.logs import FlightLog, read_log, write_quarc
from hover_twin.core.simulation import simulate

SCENARIO = {"name": "square", "duration": 6.0, "square_period_s": [4.0, 3.0, 6.0], "square_phase_s": [2.0, 1.5, 3.0]}
HIDDEN_RIG = dict(joint_friction=(0.05, 0.02, 0.012), motor_time_constant=0.035, thrust_coef=3.0e-6)


def base_config(**scenario):
    return build_config({"scenario": {**SCENARIO, **scenario}, "controller": {"name": "lqr"}, "sensor": {"noise": 0.0}})


def rig_log(folder: Path, truth: dict, **scenario) -> tuple[Path, object]:
    """A QUARC folder of the twin with the hidden plant ``truth`` running the LQR on square waves."""
    base = base_config(**scenario)
    config = dataclasses.replace(base, plant=dataclasses.replace(base.plant, **truth))
    r = simulate(config)
    write_quarc(folder, FlightLog(folder, r.time_s, r.voltage_V, r.euler_meas_deg, r.euler_des_deg, "quarc"))
    return folder, config


def covered(ident, truth_plant, max_relative: float):
    r = ident.result
    truth = r.parameterization.values(truth_plant)
    lo, hi = r.interval
    for name, t, e, a, b in zip(r.names, truth, r.estimate, lo, hi):
        assert a <= t <= b, f"{name}: truth {t:.6g} outside the 95 % interval [{a:.6g}, {b:.6g}]"
        assert abs(e - t) <= max_relative * abs(t), f"{name}: estimate {e:.6g}, truth {t:.6g}"


@pytest.fixture(scope="module")
def hidden_rig(tmp_path_factory):
    return rig_log(tmp_path_factory.mktemp("rig") / "quarc", HIDDEN_RIG)


def test_closed_loop_fit_of_a_quarc_folder_recovers_friction_lag_and_gain(hidden_rig):
    folder, truth = hidden_rig
    ident = identify_plant(folder, base_config())  # a QUARC folder: closed loop, the rig's keys
    assert ident.result.method == "closed-loop"
    assert ident.result.names == ("thrust_coef", "motor_time_constant", "joint_friction[0]", "joint_friction[1]", "joint_friction[2]")
    covered(ident, truth.plant, 0.05)
    assert ident.result.rms_deg < 0.03  # the encoders' rounding alone is 0.0127 deg RMS
    assert ident.result.rms_base_deg > 10 * ident.result.rms_deg


def test_closed_loop_fit_recovers_an_imbalance_and_the_thrust_curve(tmp_path):
    truth = dict(com_offset=(0.0008, -0.0012, 0.0), thrust_linear_V=3.0, thrust_coef=3.4e-6)
    folder, config = rig_log(tmp_path / "quarc", truth)
    ident = identify_plant(folder, base_config(), ("thrust_coef", "com_offset", "thrust_linear_V"))
    r = ident.result
    lo, hi = r.interval
    values = r.parameterization.values(config.plant)
    for i in (0, 1, 2, 4):  # b, the offset in x and y, c
        assert lo[i] <= values[i] <= hi[i], (r.names[i], r.estimate[i], r.half_width[i], values[i])
    np.testing.assert_allclose(r.estimate[[0, 1, 2, 4]], values[[0, 1, 2, 4]], rtol=0.02)
    assert abs(r.estimate[3]) < 1e-4  # z: truth 0, found within 0.1 mm (its interval is 30 um: it can miss)


def test_a_key_the_log_does_not_move_is_refused_by_name(tmp_path):
    """Only roll moves: pitch's and yaw's friction hold frames that nothing pushes."""
    folder, _ = rig_log(tmp_path / "quarc", HIDDEN_RIG, square_amplitude_deg=[4.0, 0.0, 0.0], duration=3.0)
    with pytest.raises(LogError, match=r"no excitation of .*joint_friction\[1\]"):
        identify_plant(folder, base_config(duration=3.0), ("thrust_coef", "joint_friction"))


def test_compare_of_a_twins_own_log_with_its_own_config_is_exact(hidden_rig):
    from hover_twin.compare import compare_log

    folder, truth = hidden_rig
    c = compare_log(read_log(folder), truth, controller="lqr", from_s=2.5)
    assert c.twin.status.value == "completed"
    assert c.rms_deg().max() < 1e-6 and c.rms_deg(True).max() < 1e-6
    assert c.controller_rms_V().max() < 1e-9
    # open loop from the log's smoothed state: bounded by the horizon, growing with it
    rms = [p.rms_deg.max() for p in c.predictions]
    assert rms[0] < 0.05 and rms[0] < rms[-1]


def test_compare_finds_the_default_twin_off_and_the_wrong_controller_out(hidden_rig):
    from hover_twin.compare import compare_log

    folder, truth = hidden_rig
    c = compare_log(read_log(folder), base_config(), controller="lqr")
    assert c.rms_deg().max() > 0.3  # the default twin has no friction
    wrong = dataclasses.replace(truth, lqr=dataclasses.replace(truth.lqr, q_diag=(500.0, 350.0, 350.0, 20.0, 20.0, 20.0)))
    assert compare_log(read_log(folder), wrong, controller="lqr", horizons_s=()).controller_rms_V().max() > 0.3


def test_identify_then_compare_from_the_command_line(hidden_rig, tmp_path, capsys):
    folder, truth = hidden_rig
    base = tmp_path / "base.toml"
    base.write_text('[scenario]\nname = "square"\n[controller]\nname = "lqr"\n')
    fitted, report, rrd = tmp_path / "fitted.toml", tmp_path / "report.md", tmp_path / "both.rrd"
    keys = "thrust_coef,motor_time_constant,joint_friction"  # named: a QUARC folder is otherwise fitted with --fit auto
    assert main(["identify", str(folder), "--config", str(base), "--until", "4", "--fit", keys, "--out", str(fitted)]) == 0
    text = fitted.read_text()
    assert "joint_friction = [" in text and "[lqr]" in text and "noise = 0.0" in text
    assert main(["compare", str(folder), "--config", str(fitted), "--from", "4", "--out", str(report), "--rrd", str(rrd)]) == 0
    out = capsys.readouterr().out
    assert "closed loop, from 4 s" in out
    md = report.read_text()
    assert "held out (4-6 s)" in md and "Open loop" in md and "![rig against twin](report.png)" in md
    assert (tmp_path / "report.png").stat().st_size > 10_000 and rrd.stat().st_size > 10_000
    rms = [float(v) for v in md.split("| held out (4-6 s) | ")[1].split(" | ")[:3]]
    assert max(rms) < 0.1  # fitted on 4 s, the next 2 s predicted


@pytest.mark.parametrize(
    "argv, words",
    [
        (["compare", "NOPE"], "no such file"),
        (["compare", "LOG", "--from", "99"], "past the log's end"),
        (["identify", "LOG", "--fit", "voltage_const"], "voltage_const"),
    ],
)
def test_compare_and_identify_refuse_bad_input_in_one_line(hidden_rig, tmp_path, capsys, argv, words):
    folder, _ = hidden_rig
    argv = [str(folder) if a == "LOG" else str(tmp_path / a) if a == "NOPE" else a for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("hover-twin: error: ") and words in err, err


def test_a_controller_that_did_not_run_is_named_in_a_warning(hidden_rig, tmp_path, capsys):
    folder, _ = hidden_rig
    other = tmp_path / "other.toml"
    other.write_text("[lqr]\nq_diag = [500.0, 350.0, 350.0, 20.0, 20.0, 20.0]\n")
    assert main(["compare", str(folder), "--config", str(other), "--horizons", "0.1"]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is not the controller that ran" in err, err
    assert main(["compare", str(folder), "--horizons", "0.1"]) == 0  # the controller the log was made with
    assert "warning" not in capsys.readouterr().err


def test_open_loop_fit_of_a_twins_log_recovers_an_imbalance_and_the_thrust_curve():
    """Without friction the open-loop replay (the twin's CSV's default method) fits the new keys too."""
    truth = dict(com_offset=(0.0008, -0.0012, 0.0), thrust_linear_V=3.0, thrust_coef=3.4e-6)
    base = base_config(duration=8.0)
    config = dataclasses.replace(base, plant=dataclasses.replace(base.plant, **truth))
    r = simulate(config)
    log = FlightLog(Path("twin.csv"), r.time_s, r.voltage_V, r.euler_meas_deg, r.euler_des_deg, "csv")
    ident = identify_plant(log, base, ("thrust_coef", "com_offset", "thrust_linear_V"))
    res = ident.result
    assert res.method == "open-loop"
    lo, hi = res.interval
    values = res.parameterization.values(config.plant)
    assert all(a <= t <= b for t, a, b in zip(values, lo, hi)), (res.estimate, res.half_width, values)
    np.testing.assert_allclose(res.estimate[[0, 1, 2, 4]], values[[0, 1, 2, 4]], rtol=2e-3)

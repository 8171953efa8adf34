"""Model selection by prediction (identify --fit auto): blocked cross-validation on logs of twins with
plant values the test hides. Every log here is the twin's own, written as a QUARC folder."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from hover_twin.cli import main
from hover_twin.config import build_config
from hover_twin.identify import AUTO, identify_plant
from hover_twin.identify.parameters import Parameterization
from hover_twin.identify.selection import Candidate, Fold, parts, select
from hover_twin.logs import FlightLog, read_log, write_quarc
from hover_twin.params import PlantParams
from hover_twin.core.simulation import simulate

# three parts: all axes step at 0 s, pitch reverses at 1.2 s, roll at 2.4 s (square waves, as Quanser's lab runs them)
SCENARIO = {"name": "square", "duration": 3.6, "square_period_s": [6.0, 4.0, 18.0], "square_phase_s": [2.4, 1.2, 9.0]}
RIG = dict(joint_friction=(0.03, 0.025, 0.012), motor_time_constant=0.03, thrust_coef=3.0e-6)


def base_config(**scenario):
    return build_config({"scenario": {**SCENARIO, **scenario}, "controller": {"name": "lqr"}, "sensor": {"noise": 0.0}})


def twin_log(folder, truth: dict, **scenario):
    base = base_config(**scenario)
    config = dataclasses.replace(base, plant=dataclasses.replace(base.plant, **truth))
    r = simulate(config)
    write_quarc(folder, FlightLog(folder, r.time_s, r.voltage_V, r.euler_meas_deg, r.euler_des_deg, "quarc"))
    return read_log(folder), config


def test_parts_are_cut_where_the_references_switch(tmp_path):
    log, _ = twin_log(tmp_path / "q", RIG, duration=4.0)
    cuts = parts(log)
    assert [round(a, 3) for a, _ in cuts] == [0.0, 1.2, 2.4]
    assert cuts[-1][1] == pytest.approx(4.0)
    # a switch within min_part_s of the one before (or of the end) joins it
    assert [round(a, 3) for a, _ in parts(log, min_part_s=1.3)] == [0.0, 2.4]
    assert [round(a, 3) for a, _ in parts(log, min_part_s=1.7)] == [0.0]


def test_cv_score_weights_the_parts_by_length():
    folds = (Fold((0.0, 3.0), np.array([1.0, 1.0, 1.0]), np.zeros(3)), Fold((3.0, 4.0), np.array([3.0, 3.0, 3.0]), np.zeros(3)))
    c = Candidate(("thrust_coef",), "ball", (), (), None, folds, 0.0)
    np.testing.assert_allclose(c.cv_rms_axis_deg, np.sqrt((3 * 1 + 1 * 9) / 4))


@pytest.fixture(scope="module")
def damped_rig(tmp_path_factory):
    """A twin with viscous damping on roll and pitch besides the rig's keys."""
    return twin_log(tmp_path_factory.mktemp("damped") / "q", {**RIG, "joint_damping": (0.04, 0.05, 0.0)})


def test_a_component_the_log_does_not_move_is_not_fitted_and_named(tmp_path):
    """Only roll moves: pitch's friction holds a frame nothing pushes, so the base set's joint_friction[1] is left open."""
    log, _ = twin_log(tmp_path / "q", RIG, square_amplitude_deg=[4.0, 0.0, 0.0])
    sel = select(log, base_config(square_amplitude_deg=[4.0, 0.0, 0.0]), extras=(), joints=())
    base = sel.best
    assert "joint_friction[1]" in base.fixed and "interval" in base.why_fixed[base.fixed.index("joint_friction[1]")]
    assert "joint_friction[1]" not in base.full.names and base.full.plant.joint_friction[1] == 0.0
    assert "joint_friction[0]" in base.full.names and "thrust_coef" in base.full.names
    assert len(base.folds) == len(sel.parts) == 2 and base.scored


def test_auto_refuses_a_log_without_parts_to_hold_out(tmp_path):
    from hover_twin.logs import LogError

    log, _ = twin_log(tmp_path / "q", RIG, duration=2.5, square_phase_s=[9.0, 9.0, 9.0])  # one step at 0 s, then nothing
    with pytest.raises(LogError, match="no part to hold out"):
        identify_plant(log, base_config(duration=2.5), AUTO)


def test_fixed_components_stay_at_the_base_value():
    base = PlantParams(joint_damping=(0.0, 0.0, 0.01))
    p = Parameterization(base, ("thrust_coef", "joint_damping"), frozenset({"joint_damping[2]"}))
    assert p.names == ("thrust_coef", "joint_damping[0]", "joint_damping[1]")
    plant = p.plant(np.array([2.0, 1.0, 3.0]))
    assert plant.joint_damping == (0.02, 0.06, 0.01)
    assert plant.thrust_coef == 2.0 * base.thrust_coef
    np.testing.assert_array_equal(p.values(plant), [2.0 * base.thrust_coef, 0.02, 0.06])


def test_identify_json_and_compare_json_carry_every_figure(damped_rig, tmp_path, capsys):
    log, _ = damped_rig
    cfg = tmp_path / "base.toml"
    cfg.write_text('[scenario]\nname = "square"\n[controller]\nname = "lqr"\n')
    out, js = tmp_path / "fitted.toml", tmp_path / "identify.json"
    argv = ["identify", str(log.path), "--config", str(cfg), "--fit", "thrust_coef,motor_time_constant,joint_friction", "--out", str(out), "--json", str(js)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    ident = json.loads(js.read_text())
    assert [k["name"] for k in ident["keys"]][:2] == ["thrust_coef", "motor_time_constant"]
    first = ident["keys"][0]
    assert f"{first['estimate']:.6g}" in text and ident["method"] == "closed-loop"
    assert ident["residual_rms_deg"]["roll"] > 0 and "selection" not in ident
    # the rig ran the LQR: the report says nothing of the paper's law (its Lambda, its condition (43))
    assert "lambda" not in ident and "gain_condition_43" not in ident and "Lambda" not in text and "(43)" not in text
    cj = tmp_path / "compare.json"
    assert main(["compare", str(log.path), "--config", str(out), "--from", "3", "--horizons", "0.1", "--json", str(cj)]) == 0
    text = capsys.readouterr().out
    comp = json.loads(cj.read_text())
    held = next(part for part in comp["closed_loop"] if part["name"] == "held out")
    assert held["from_s"] == 3.0
    shown = " / ".join(f"{held['rms_deg'][a]:.3f}" for a in ("roll", "pitch", "yaw"))
    assert any(line.startswith("closed loop, from 3 s") and line.endswith(f"RMS roll / pitch / yaw {shown} deg") for line in text.splitlines())
    assert comp["open_loop"][0]["horizon_s"] == 0.1 and len(comp["controller_check_rms_V"]) == 4
    assert comp["twin_status"] == "completed"


def test_auto_selection_picks_the_hidden_twins_keys_and_nothing_more(damped_rig, tmp_path, capsys, monkeypatch):
    """A twin with viscous damping on roll and pitch: --fit auto (a QUARC folder's default) adds joint_damping
    to the base keys, brings the truth back within its intervals, and adds nothing more."""
    from hover_twin.identify import selection

    monkeypatch.setattr(selection, "EXTRAS", ("joint_damping", "thrust_linear_V"))
    monkeypatch.setattr(selection, "JOINTS", ("ball", "gimbal"))
    log, truth = damped_rig
    cfg = tmp_path / "base.toml"
    cfg.write_text('[scenario]\nname = "square"\n[controller]\nname = "lqr"\n')
    js, out = tmp_path / "identify.json", tmp_path / "fitted.toml"
    assert main(["identify", str(log.path), "--config", str(cfg), "--json", str(js), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "model selection by prediction" in text and "base + joint_damping *" in text
    report = json.loads(js.read_text())
    sel = report["selection"]
    labels = [c["label"] for c in sel["candidates"]]
    assert sel["selected"] == "base + joint_damping" and len(sel["parts_s"]) == 3
    assert all(len(c["held_out"]) == 3 for c in sel["candidates"])
    score = {c["label"]: c["held_out_rms_deg"] for c in sel["candidates"]}
    assert score["base + joint_damping"] < 0.7 * score["base"]
    # the thrust curve the twin does not have predicted no better than the base: it is not tried again
    # the gimbal, at these small angles the ball joint's twin, predicts no better: the ball joint stays
    assert labels == ["base", "base (gimbal)", "base + joint_damping", "base + thrust_linear_V"], labels
    assert not score["base + thrust_linear_V"] < score["base"]
    names = [k["name"] for k in report["keys"]]
    truth_values = dict(zip(names, Parameterization(truth.plant, ("thrust_coef", "motor_time_constant", "joint_friction", "joint_damping")).values(truth.plant)))
    for k in report["keys"]:
        lo, hi = k["interval_95"]
        assert lo <= truth_values[k["name"]] <= hi, (k, truth_values[k["name"]])
    assert "joint_damping = [" in out.read_text()


def test_the_progress_bar_draws_on_a_terminal_only():
    import io

    from hover_twin.cli.identify import progress_bar

    assert progress_bar(io.StringIO()) is None  # a log file or a pipe gets no bar

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    term = Terminal()
    show = progress_bar(term)
    show(1, 4, "base")
    show(4, 4, "done")
    text = term.getvalue()
    assert text.startswith("\r[" + "#" * 7 + "." * 23 + "] 1/4 fits") and "base" in text
    assert "] 4/4 fits" in text and text.endswith("\n")


def test_a_quarc_folder_without_parts_to_hold_out_is_fitted_with_the_rig_keys_and_says_so(tmp_path, capsys):
    """identify's default for a QUARC folder is --fit auto; a log whose references switch fewer than twice
    (nothing to hold out) is fitted with the rig's keys and one note, while an explicit --fit auto refuses."""
    log, _ = twin_log(tmp_path / "q", RIG, duration=2.5, square_phase_s=[9.0, 9.0, 9.0])
    cfg = tmp_path / "base.toml"
    cfg.write_text('[scenario]\nname = "square"\n[controller]\nname = "lqr"\n')
    assert main(["identify", str(log.path), "--config", str(cfg)]) == 0
    captured = capsys.readouterr()
    assert "note: the log's references switch fewer than twice" in captured.err and captured.err.count("\n") == 1
    assert "thrust_coef" in captured.out and "model selection" not in captured.out
    assert main(["identify", str(log.path), "--config", str(cfg), "--fit", "auto"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no part to hold out" in err

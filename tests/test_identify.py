"""hover-twin identify: round trips on the twin's own logs, refusals, the written [plant] table.

Every round trip generates a 20 s log with the twin, hides the truth (the true-angle, rate and
error columns are overwritten with NaN, so a fit that read them would fail the NaN check), fits
it from a base config that has the default plant, and compares with the plant that made the log.
"""

from __future__ import annotations

import csv
import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from hover_twin import quat
from hover_twin.cli import main
from hover_twin.core import open_loop
from hover_twin.identify import LOG_COLUMNS, identify_plant
from hover_twin.identify.rollout import Windows, expected_reading
from hover_twin.run_csv import CSV_COLUMNS, write_csv
from hover_twin.params import PlantParams, RunConfig, ScenarioParams, SensorParams
from hover_twin.result import COL_QUAT, COL_VOLTAGE
from hover_twin.core.simulation import simulate

B0, D0 = PlantParams().thrust_coef, PlantParams().drag_coef
HIDDEN = [c for c in CSV_COLUMNS if c not in LOG_COLUMNS]  # the truth and everything derived from it

# Measured for the CLI test below (paper's noise, seed 0, b and d of the log +24.5 % and -20.4 %):
# `hover-twin run --config FITTED.toml` against the log's measured angles max 0.136 deg, RMS <= 0.032 deg
# per axis; with thrust_coef 3 % off in the written table max 0.41 deg, RMS 0.091 deg (fails); with the
# default plant max 6.8 deg, RMS 2.5 deg.
RERUN_MAX_DEG, RERUN_RMS_DEG = 0.3, 0.07


def base_config(noise: float, seed: int = 0, scenario: str = "pitch", duration: float = 20.0) -> RunConfig:
    return RunConfig(sensor=SensorParams(noise=noise, seed=seed), scenario=ScenarioParams.preset(scenario, duration=duration))


def twin_log(path: Path, base: RunConfig, **plant) -> RunConfig:
    """Write the log of a run of ``base`` with the plant changed by ``plant``, truth hidden; return the true config."""
    truth = dataclasses.replace(base, plant=dataclasses.replace(base.plant, **plant))
    write_csv(simulate(truth), path)
    hide_truth(path)
    return truth


def hide_truth(path: Path) -> None:
    with path.open() as f:
        rows = list(csv.reader(f))
    header = rows[0]
    hidden = [header.index(c) for c in HIDDEN]
    for row in rows[1:]:
        for i in hidden:
            row[i] = "nan"
    with path.open("w", newline="") as f:
        csv.writer(f).writerows(rows)


def check_round_trip(ident, truth: RunConfig, tolerance: float) -> None:
    r = ident.result
    true = r.parameterization.values(truth.plant)
    err = r.estimate / true - 1
    lo, hi = r.interval
    report = ", ".join(f"{n} {100 * e:+.3f} % (+/-{100 * h / t:.3f} %)" for n, e, h, t in zip(r.names, err, r.half_width, true))
    assert np.all(np.abs(err) < tolerance), report
    assert np.all((lo <= true) & (true <= hi)), f"the 95 % interval misses the truth: {report}"
    assert np.all(r.half_width / true < tolerance), f"an interval wider than the tolerance is no estimate: {report}"


# ---------------------------------------------------------------------------------------------- round trips


@pytest.mark.parametrize(
    "fb, fd, scenario",
    [(1.3, 0.7, "pitch"), (0.72, 1.27, "roll")],
)
def test_round_trip_without_noise_within_2_percent(tmp_path, fb, fd, scenario):
    base = base_config(noise=0.0, scenario=scenario)
    truth = twin_log(tmp_path / "log.csv", base, thrust_coef=B0 * fb, drag_coef=D0 * fd)
    ident = identify_plant(tmp_path / "log.csv", base)
    check_round_trip(ident, truth, 0.02)
    assert ident.result.evaluations < 300  # the fit's cost in replays (a count, not a time: the machine is shared)
    assert ident.result.rms_deg < 0.02  # encoder steps alone: 0.0439 deg / sqrt(12) = 0.0127 deg


@pytest.mark.parametrize(
    "fb, fd, seed, scenario",
    [(0.78, 1.22, 3, "roll"), (1.25, 0.8, 6, "pitch")],
)
def test_round_trip_with_the_papers_noise_within_5_percent(tmp_path, fb, fd, seed, scenario):
    base = base_config(noise=0.1, seed=seed, scenario=scenario)
    truth = twin_log(tmp_path / "log.csv", base, thrust_coef=B0 * fb, drag_coef=D0 * fd)
    ident = identify_plant(tmp_path / "log.csv", base)
    check_round_trip(ident, truth, 0.05)
    assert ident.result.evaluations < 300  # the fit's cost in replays (a count, not a time: the machine is shared)


def test_motor_time_constant_is_an_optional_key(tmp_path):
    base = base_config(noise=0.0, duration=10.0)
    truth = twin_log(tmp_path / "log.csv", base, thrust_coef=B0 * 1.15, motor_time_constant=0.03)
    ident = identify_plant(tmp_path / "log.csv", base, ("thrust_coef", "drag_coef", "motor_time_constant"))
    check_round_trip(ident, truth, 0.02)


def test_the_written_plant_table_reproduces_the_log_when_run(tmp_path, capsys):
    """The CLI end to end, the paper's noise and seed 0 (the defaults of hover-twin run)."""
    truth_toml = tmp_path / "truth.toml"
    truth_toml.write_text(f"[plant]\nthrust_coef = {B0 * 1.245!r}\ndrag_coef = {D0 * 0.796!r}\n")
    log, fitted, rrd = tmp_path / "log.csv", tmp_path / "fitted.toml", tmp_path / "fit.rrd"
    assert main(["run", "--config", str(truth_toml), "--csv", str(log)]) == 0
    hide_truth(log)
    capsys.readouterr()
    assert main(["identify", str(log), "--out", str(fitted), "--rrd", str(rrd)]) == 0
    out = capsys.readouterr().out
    assert "thrust_coef" in out and "95 % interval" in out and "fit residual" in out
    assert "Lambda = B B_hat^-1" in out and "(43) holds for that epsilon" in out
    doc = tomllib.loads(fitted.read_text())
    assert list(doc) == ["plant", "fit"]  # the fit a band draws from (hover_twin.fit_table)
    assert set(doc["plant"]) == {f.name for f in dataclasses.fields(PlantParams)}
    assert abs(doc["plant"]["thrust_coef"] / (B0 * 1.245) - 1) < 0.05 and abs(doc["plant"]["drag_coef"] / (D0 * 0.796) - 1) < 0.05

    measured = read_angles(log)
    for config, close in ((fitted, True), (None, False)):
        again = tmp_path / f"again_{close}.csv"
        assert main(["run", *(["--config", str(config)] if config else []), "--csv", str(again)]) == 0
        d = read_angles(again) - measured
        d[:, 2] = (d[:, 2] + 180.0) % 360.0 - 180.0
        worst, rms = np.abs(d).max(), np.sqrt(np.mean(d**2, axis=0)).max()
        if close:
            assert worst < RERUN_MAX_DEG and rms < RERUN_RMS_DEG, (worst, rms)
        else:  # the default plant does not: the bound can fail
            assert worst > 3 * RERUN_MAX_DEG and rms > 3 * RERUN_RMS_DEG, (worst, rms)

    entities = {}
    for chunk in RrdReader(rrd).stream().to_chunks():
        entities.setdefault(chunk.entity_path.lstrip("/"), []).append(chunk.to_record_batch())
    assert {"identify/roll", "identify/pitch", "identify/yaw", "identify/residual", "identify/report"} <= set(entities)
    values = [b.column("Scalars:scalars") for b in entities["identify/pitch"] if "Scalars:scalars" in b.schema.names]
    pitch = np.array(pa.concat_arrays([v.combine_chunks() if hasattr(v, "combine_chunks") else v for v in values]).to_pylist())
    assert pitch.shape[1] == 2 and np.abs(pitch[:, 1] - pitch[:, 0]).mean() < 1.0  # measured and re-simulated overlay
    assert not list(tmp_path.glob("*.part"))


def read_angles(path: Path) -> np.ndarray:
    with path.open() as f:
        rows = list(csv.reader(f))
    idx = [rows[0].index(c) for c in ("roll_meas_deg", "pitch_meas_deg", "yaw_meas_deg")]
    return np.array([[float(r[i]) for i in idx] for r in rows[1:]])


# ---------------------------------------------------------------------------------------------- refusals


@pytest.fixture(scope="module")
def good_log(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("identify") / "good.csv"
    write_csv(simulate(base_config(noise=0.0, duration=6.0)), path)
    return path


def rewrite(src: Path, dst: Path, edit) -> Path:
    with src.open() as f:
        rows = list(csv.reader(f))
    rows = edit(rows)
    with dst.open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    return dst


def _drop_column(rows, name="V3"):
    i = rows[0].index(name)
    return [r[:i] + r[i + 1 :] for r in rows]


def _set(rows, row, column, value):
    rows[row][rows[0].index(column)] = value
    return rows


def _at_rest(path: Path) -> Path:
    still = ScenarioParams(name="custom", track_axis="none", initial_euler_deg=(0.0, 0.0, 0.0), duration=6.0)
    write_csv(simulate(dataclasses.replace(base_config(noise=0.1), scenario=still)), path)
    return path


BAD_LOGS = {
    "missing column": (lambda src, dst: rewrite(src, dst, _drop_column), "missing column V3"),
    "time not increasing": (
        lambda src, dst: rewrite(src, dst, lambda r: _set(r, 101, "time_s", r[100][0])),
        "time_s does not increase",
    ),
    "NaN": (lambda src, dst: rewrite(src, dst, lambda r: _set(r, 500, "pitch_meas_deg", "nan")), "pitch_meas_deg is not finite"),
    "not a number": (lambda src, dst: rewrite(src, dst, lambda r: _set(r, 7, "V2", "abc")), "V2 is not a number"),
    "too short": (lambda src, dst: rewrite(src, dst, lambda r: r[:1001]), "too short"),
    "at rest": (lambda src, dst: _at_rest(dst), "no excitation"),
    "empty": (lambda src, dst: (dst.write_text(""), dst)[1], "empty file"),
}


@pytest.mark.parametrize("kind", list(BAD_LOGS))
def test_a_bad_log_exits_2_with_one_line_and_writes_nothing(tmp_path, good_log, capsys, kind):
    make, words = BAD_LOGS[kind]
    bad = make(good_log, tmp_path / "bad.csv")
    out, rrd = tmp_path / "fitted.toml", tmp_path / "fit.rrd"
    assert main(["identify", str(bad), "--out", str(out), "--rrd", str(rrd)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("hover-twin: error: ") and words in err, err
    assert not out.exists() and not rrd.exists() and not list(tmp_path.glob(".*.part"))


@pytest.mark.parametrize(
    "keys, words",
    [
        ("inertia,thrust_coef", "only J^-1 B = diag(b l Kv^2 / J_x, b l Kv^2 / J_y, d Kv^2 / J_z) is identifiable"),
        ("drag_coef,inertia", "inertia and drag_coef cannot both be fitted"),
        ("voltage_const", "b l Kv^2 and d Kv^2"),
        ("tilt_limit_deg", "unknown or unfittable key"),
        ("thrust_coef,thrust_coef", "listed twice"),
    ],
)
def test_unidentifiable_key_sets_are_refused_in_one_line(tmp_path, good_log, capsys, keys, words):
    out = tmp_path / "fitted.toml"
    assert main(["identify", str(good_log), "--fit", keys, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err
    assert not out.exists()


# ---------------------------------------------------------------------------------------------- pieces


def test_replay_from_the_logged_state_gives_the_closed_loops_rows():
    """core.replay runs loop's per-period functions: from a run's state it gives that run's attitude."""
    config = base_config(noise=0.1, duration=3.0)
    res = simulate(config)
    from hover_twin.logs import FlightLog

    log = FlightLog(Path("run"), res.time_s, res.voltage_V, res.euler_meas_deg)
    w = Windows(log, config, 250, lead_in=100)
    local = np.column_stack([quat.to_euler_array(res.quat_wxyz[w.starts]), res.omega_B[w.starts]])
    rows, done = w.simulate(config.plant, local)
    assert (done == w.length).all() and rows.shape[2] == open_loop.ROW_WIDTH
    replayed = rows[:, :, COL_QUAT].reshape(-1, 4)
    q = res.quat_wxyz[w.lead_in : w.end]
    err = quat.angle_deg_array(quat.error_array(replayed, q))
    assert err.max() < 1e-5  # deg; only the rotors' start speeds are reconstructed, not logged
    np.testing.assert_array_equal(rows[:, :, COL_VOLTAGE].reshape(-1, 4), res.voltage_V[w.lead_in : w.end])


def test_expected_reading_matches_a_monte_carlo_mean_of_the_sensor():
    rng = np.random.default_rng(1)
    e = np.radians([5.0, -12.0, 20.0])
    q = quat.from_euler_array(e[None])[0]
    m = q * (1 + 0.1 * rng.standard_normal((200_000, 4)))
    m /= np.linalg.norm(m, axis=1, keepdims=True)
    mc = quat.to_euler_array(m).mean(axis=0) - e
    model = expected_reading(q[None], 0.1)[0] - e
    np.testing.assert_allclose(model, mc, rtol=0.1, atol=2e-4)  # rad; the bias itself is ~2e-3 rad on pitch
    assert abs(model[1]) > 1e-3
    np.testing.assert_array_equal(expected_reading(q[None], 0.0)[0], quat.to_euler_array(q[None])[0])


def test_the_report_says_what_the_base_configs_controller_says_of_the_fitted_plant():
    """identify's lines of a controller come from its module (controllers.fit_report): the paper's Lambda,
    with a fitted b's relative interval on roll and pitch and d's on yaw, and condition (43); nothing of
    the paper's when the base config names the LQR (the controller a rig's closed-loop fit assumes)."""
    from hover_twin import controllers
    from hover_twin.controllers.paper_params import input_gain_mismatch
    from hover_twin.params import ControllerParams

    base = RunConfig()
    fitted = dataclasses.replace(base, plant=dataclasses.replace(base.plant, thrust_coef=base.plant.thrust_coef * 1.2))
    lines, fields = controllers.fit_report(base, fitted, {"thrust_coef": 0.1, "drag_coef": 0.05})
    lam = np.array(input_gain_mismatch(fitted))
    assert lines[0].startswith("Lambda = B B_hat^-1  0.19986 [0.1799, 0.2198]") and "(43) holds for that epsilon" in lines[-1]
    np.testing.assert_allclose(fields["lambda"]["low_95"], lam * [0.9, 0.9, 0.95], rtol=1e-15)
    np.testing.assert_allclose(fields["lambda"]["high_95"], lam * [1.1, 1.1, 1.05], rtol=1e-15)
    assert fields["lambda"]["base"] == list(input_gain_mismatch(base)) and list(fields["gain_condition_43"]["lam"]) == list(lam)
    lqr = ControllerParams("lqr")
    assert controllers.fit_report(dataclasses.replace(base, controller=lqr), dataclasses.replace(fitted, controller=lqr), {"thrust_coef": 0.1}) == ([], {})

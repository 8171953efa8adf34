"""How far to trust the twin: the [fit] table, prediction bands, and the checks of the intervals and
held-out parts they stand on. Every log here is the twin's own."""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from hover_twin.band import BandError, band, band_of, draw_plants, run_members
from hover_twin.cli import main
from hover_twin.config import ConfigError, build_config, load_config
from hover_twin.fit_table import FitTable, FitTableError, check_fit, fit_toml, read_fit
from hover_twin.logs import FlightLog, write_quarc
from hover_twin.core.simulation import simulate

SQUARE = {"name": "square", "duration": 3.0, "square_period_s": [2.0, 1.5, 3.0], "square_phase_s": [1.0, 0.75, 1.5]}
TRUTH = dict(joint_friction=(0.03, 0.02, 0.012), motor_time_constant=0.03, thrust_coef=3.0e-6)


def config(**scenario):
    base = build_config({"scenario": {**SQUARE, **scenario}, "controller": {"name": "lqr"}, "sensor": {"noise": 0.0}})
    return dataclasses.replace(base, plant=dataclasses.replace(base.plant, **TRUTH))


def fit_table(names=("thrust_coef", "joint_friction[0]", "joint_friction[2]"), std=(1.5e-7, 0.004, 0.002), corr=0.3, residual=(0.0, 0.0, 0.0), **extra) -> FitTable:
    from hover_twin.band import component

    est = tuple(component(config().plant, n) for n in names)
    s = np.asarray(std, dtype=float)[: len(names)]
    cov = np.outer(s, s) * (np.eye(len(names)) * (1 - corr) + corr)
    return FitTable(names=tuple(names), estimate=est, covariance=tuple(map(tuple, cov)), dof=8, residual_rms_deg=residual, **extra)


# --- the [fit] table ---------------------------------------------------------------------------


def test_the_fit_table_round_trips_through_the_config_reader(tmp_path):
    fit = fit_table(residual=(0.2, 0.3, 0.04), undetermined=("joint_damping[2]",), priors={"joint_damping[2]": (0.0, 0.01)})
    text = "[plant]\nthrust_coef = 3e-06\n\n" + fit_toml(fit)
    assert check_fit(tomllib.loads(text)["fit"]) == fit
    path = tmp_path / "fitted.toml"
    path.write_text(text)
    assert read_fit(path) == fit
    assert load_config(path).plant.thrust_coef == 3e-6  # every command's reader takes the file; run ignores the table
    assert read_fit(None) is None


@pytest.mark.parametrize(
    "change, words",
    [
        (lambda t: t["covariance"][0].__setitem__(1, 1.0), "not symmetric"),
        (lambda t: t.update(dof=0), "fit.dof"),
        (lambda t: t["names"].__setitem__(1, "nope"), "not a numeric plant key"),
        (lambda t: t.update(undetermined=["joint_friction[3]"]), "joint_friction[0] .. joint_friction[2]"),
        (lambda t: t.update(undetermined=["thrust_coef"]), "also fitted"),
        (lambda t: t.pop("estimate"), "fit.estimate: missing"),
        (lambda t: t.update(extra=1), "unknown key fit.extra"),
    ],
)
def test_a_broken_fit_table_is_refused_by_every_config_reader(tmp_path, change, words):
    table = tomllib.loads(fit_toml(fit_table()))
    change(table["fit"])
    with pytest.raises(FitTableError, match=None) as exc:
        check_fit(table["fit"])
    assert words in str(exc.value)
    with pytest.raises(ConfigError, match=None):
        build_config(table)


# --- the band ----------------------------------------------------------------------------------


def test_the_band_collapses_to_the_nominal_twin_with_zero_covariance_and_no_undetermined_key():
    c = config()
    fit = fit_table(std=(0.0, 0.0, 0.0))
    nominal, b = band(c, fit, 8)
    alone = simulate(c)
    np.testing.assert_array_equal(nominal.raw, alone.raw)  # the nominal in the members' batch is the single run
    for member in run_members(c, fit, 8):
        np.testing.assert_array_equal(member.raw, alone.raw)
    np.testing.assert_array_equal(b.lo_deg, alone.euler_deg)
    np.testing.assert_array_equal(b.hi_deg, alone.euler_deg)
    assert b.inside(alone.euler_deg).tolist() == [1.0, 1.0, 1.0] and b.median_width().max() == 0.0
    # with the fit's residual the band is the nominal +/- 1.96 sigma (a normal about one twin)
    _, wide = band(c, fit_table(std=(0.0, 0.0, 0.0), residual=(0.1, 0.2, 0.05)), 8)
    np.testing.assert_allclose(wide.hi_deg - alone.euler_deg, np.broadcast_to([0.196, 0.392, 0.098], wide.hi_deg.shape), rtol=1e-3)


def test_the_band_covers_a_hidden_truth_at_about_its_nominal_rate():
    """Truths drawn from what the fit knows (other seeds), the band of 96 twins: over 32 truths, each
    truth's trajectory lies inside the 95 % band for 90-99 % of the samples on average, per axis."""
    c = config(duration=2.0)
    fit = fit_table()
    _, b = band(c, fit, 96, seed=1)
    truths = run_members(c, fit, 32, seed=2)
    inside = np.mean([b.inside(t.euler_deg) for t in truths], axis=0)
    assert (inside >= 0.90).all() and (inside <= 0.99).all(), inside
    assert b.median_width().max() > 0.02  # a band, not a line
    # a band drawn with a tenth of the covariance misses them: the check can fail
    _, narrow = band(c, fit_table(std=(1.5e-8, 0.0004, 0.0002)), 96, seed=1)
    assert np.mean([narrow.inside(t.euler_deg) for t in truths], axis=0).min() < 0.8


def test_undetermined_keys_are_drawn_from_their_prior_ranges():
    from hover_twin.identify.parameters import PRIORS, prior_range

    fit = fit_table(undetermined=("joint_damping[2]", "com_offset[0]"), priors={"com_offset[0]": (0.0, 0.001)})
    plants = draw_plants(config().plant, fit, 32, seed=3)
    damping = np.array([p.joint_damping[2] for p in plants])
    lo, hi = prior_range("joint_damping[2]")
    assert (damping >= lo).all() and (damping <= hi).all() and np.ptp(damping) > 0.5 * (hi - lo)
    offsets = np.array([p.com_offset[0] for p in plants])
    assert offsets.min() >= 0.0 and offsets.max() <= 0.001  # [fit.priors] overrides the stated range
    for key, (ranges, source) in PRIORS.items():  # every fittable key has a range and a source
        assert source and all(a <= b for a, b in ranges), key
    from hover_twin.identify.parameters import FITTABLE

    assert set(FITTABLE) <= set(PRIORS)


@pytest.mark.parametrize(
    "fit, words",
    [
        (fit_table(undetermined=("tilt_limit_deg",)), "tilt_limit_deg has no prior range"),
        (dataclasses.replace(fit_table(), estimate=(4.0e-6, 0.03, 0.012)), "not this plant's fit"),
    ],
)
def test_a_band_refuses_what_it_cannot_draw(fit, words):
    with pytest.raises(BandError, match=None) as exc:
        draw_plants(config().plant, fit, 8)
    assert words in str(exc.value)
    with pytest.raises(BandError, match="at least 8"):
        draw_plants(config().plant, fit_table(), 7)


# --- from the command line ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """A QUARC folder of a hidden twin, fitted by identify on its first 4 s (thrust_coef only: quick)."""
    tmp = tmp_path_factory.mktemp("trust")
    c = config(duration=6.0)
    r = simulate(c)
    folder = tmp / "quarc"
    write_quarc(folder, FlightLog(folder, r.time_s, r.voltage_V, r.euler_meas_deg, r.euler_des_deg, "quarc"))
    base = tmp / "base.toml"
    base.write_text(
        '[controller]\nname = "lqr"\n[plant]\n'
        f"motor_time_constant = {TRUTH['motor_time_constant']}\njoint_friction = {list(TRUTH['joint_friction'])}\n"
    )
    out = tmp / "fitted.toml"
    assert main(["identify", str(folder), "--config", str(base), "--fit", "thrust_coef", "--until", "4", "--out", str(out)]) == 0
    return folder, out, tmp


def test_identify_writes_the_fit_and_compare_draws_its_band(fitted, capsys):
    folder, out, tmp = fitted
    capsys.readouterr()
    fit = read_fit(out)
    assert fit.names == ("thrust_coef",) and fit.undetermined == () and fit.dof == 3  # 4 s: four blocks of 1 s
    assert fit.estimate[0] == load_config(out).plant.thrust_coef
    report, js = tmp / "band.md", tmp / "band.json"
    assert main(["compare", str(folder), "--config", str(out), "--from", "4", "--band", "16", "--horizons", "0.5", "--out", str(report), "--json", str(js)]) == 0
    printed = capsys.readouterr().out
    assert "band, from 4 s" in printed and "16 twins" in printed
    doc = json.loads(js.read_text())
    parts = doc["band"]["parts"]
    assert [p["from_s"] for p in parts] == [0.0, 4.0] and doc["band"]["members"] == 16
    for p in parts:
        assert min(p["inside"].values()) >= 0.9, p  # the hidden twin inside its fitted twin's band
        assert max(p["median_width_deg"].values()) < 2.0
    assert doc["closed_loop"][1]["name"] == "held out" and "Prediction band: 16 twins" in report.read_text()


def test_run_band_writes_the_band_beside_the_nominal_columns(fitted, tmp_path, capsys):
    _, out, _ = fitted
    plain, banded = tmp_path / "plain.csv", tmp_path / "band.csv"
    args = ["run", "--config", str(out), "--scenario", "square", "--duration", "1"]
    assert main([*args, "--csv", str(plain)]) == 0
    assert main([*args, "--band", "8", "--csv", str(banded)]) == 0
    head = banded.read_text().splitlines()[0].split(",")
    assert head[-6:] == ["roll_p2_5_deg", "roll_p97_5_deg", "pitch_p2_5_deg", "pitch_p97_5_deg", "yaw_p2_5_deg", "yaw_p97_5_deg"]
    a = np.loadtxt(plain, delimiter=",", skiprows=1)
    b = np.loadtxt(banded, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(b[:, : a.shape[1]], a)  # the nominal columns: the plain run's
    roll, lo, hi = b[:, 1], b[:, -6], b[:, -5]
    assert (lo <= roll + 1e-9).all() and (roll <= hi + 1e-9).all() and (hi - lo).max() > 0


@pytest.mark.parametrize(
    "argv, words",
    [
        (["compare", "LOG", "--band"], "has no [fit] table"),
        (["compare", "LOG", "--config", "FIT", "--band", "4"], "at least 8 twins"),
        (["compare", "LOG", "--config", "NOPRIOR", "--band", "8"], "no prior range"),
        (["run", "--config", "FIT", "--band", "8"], "--band: writes a CSV"),
        (["run", "--config", "BASE", "--band", "8", "--csv", "OUT"], "has no [fit] table"),
    ],
)
def test_band_refusals_in_one_line(fitted, tmp_path, capsys, argv, words):
    folder, out, tmp = fitted
    noprior = tmp_path / "noprior.toml"
    noprior.write_text(out.read_text().replace("undetermined = []", 'undetermined = ["tilt_limit_deg"]'))
    subs = {"LOG": str(folder), "FIT": str(out), "NOPRIOR": str(noprior), "BASE": str(tmp / "base.toml"), "OUT": str(tmp_path / "x.csv")}
    capsys.readouterr()
    assert main([subs.get(a, a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("hover-twin: error: ") and words in err, err
    assert not (tmp_path / "x.csv").exists()


# --- the intervals the band stands on ----------------------------------------------------------


def test_the_closed_loop_intervals_scale_with_the_residual_and_use_the_t_quantile(fitted):
    """cluster_intervals against a plain computation (s^2 (J^T J)^-1, s^2 = |r|^2 / (m - n)), and the fit's
    half width against t(0.975, blocks - 1) written out: a fit of 2 s has two blocks, t(0.975, 1) = 12.706."""
    from hover_twin.identify.closed_loop import cluster_intervals

    rng = np.random.default_rng(0)
    jac = rng.standard_normal((600, 2))
    r = rng.standard_normal(600) * 0.3
    classic, cluster, _, blocks = cluster_intervals(jac, r, 100)
    s2 = float(r @ r) / (600 - 2)
    np.testing.assert_allclose(classic, np.sqrt(s2 * np.diag(np.linalg.inv(jac.T @ jac))), rtol=1e-10)
    classic3, cluster3, _, _ = cluster_intervals(jac, 3 * r, 100)
    np.testing.assert_allclose(classic3, 3 * classic, rtol=1e-10)
    np.testing.assert_allclose(cluster3, 3 * cluster, rtol=1e-10)
    assert blocks == 2
    from hover_twin.identify import identify_plant

    folder, out, _ = fitted
    ident = identify_plant(folder, load_config(out), ("thrust_coef",), fit_s=2.0)
    res = ident.result
    assert res.dof == 1
    np.testing.assert_allclose(res.half_width / res.std_error, 12.706204736174698, rtol=1e-9)


def test_compares_held_out_part_is_the_rows_from_from_on(fitted):
    """The closed loop's held-out RMS and the open-loop windows' held-out count and RMS, against a
    computation of the rows at and after --from written out here."""
    from hover_twin.compare import compare_log
    from hover_twin.compare.comparison import axis_difference
    from hover_twin.identify.rollout import Windows
    from hover_twin.logs import read_log

    folder, _, _ = fitted
    log = read_log(folder)
    other = config(duration=6.0)  # the default friction: not the hidden twin, so the difference is not 0
    other = dataclasses.replace(other, plant=dataclasses.replace(other.plant, joint_friction=(0.0, 0.0, 0.0)))
    c = compare_log(log, other, controller="lqr", from_s=1.0, horizons_s=(0.5,))
    n = c.difference_deg.shape[0]
    t = log.time_s[:n] - log.time_s[0]
    d = axis_difference(c.twin.euler_meas_deg[:n], log.angles_deg[:n])
    after = t >= 1.0 - 1e-9
    np.testing.assert_allclose(c.rms_deg(True), np.sqrt(np.mean(d[after] ** 2, axis=0)), rtol=1e-12)
    assert not np.allclose(c.rms_deg(True), np.sqrt(np.mean(d[~after] ** 2, axis=0)), rtol=1e-3)
    p = c.predictions[0]
    w = Windows(log, c.config, 250, lead_in=100)
    err = w.residual_deg(c.config.plant, w.initial_guess())
    held = w.starts >= 500
    assert p.held_out_windows == int(held.sum()) == 9 and p.windows == 11
    np.testing.assert_allclose(p.held_out_rms_deg, np.sqrt(np.mean(err[held].reshape(-1, 3) ** 2, axis=0)), rtol=1e-12)


# --- the experiment that would make it surer ---------------------------------------------------


def test_a_suggested_experiment_is_safe_and_determines_what_the_first_log_did_not(tmp_path):
    """A hidden twin (b and d off the defaults) whose first log moves roll only: d is not determined. The
    suggestion stays within the lab's limits, predicts d's interval, and the round trip (its run on the
    hidden twin, both logs fitted together) gives intervals within a factor 2 of the predicted ones,
    covering the truth."""
    from hover_twin.compare.comparison import replay_config
    from hover_twin.identify import identify_plant
    from hover_twin.identify.design import LIMITS_DEG, MAX_DURATION_S, MAX_SATURATED_S, Candidate, suggest, write_reference
    scenario = {**SQUARE, "square_amplitude_deg": [2.0, 0.0, 0.0], "square_period_s": [4.0, 3.0, 6.0], "square_phase_s": [2.0, 1.5, 3.0]}
    base = build_config({"scenario": scenario, "controller": {"name": "lqr"}, "sensor": {"noise": 0.0}})
    hidden = dataclasses.replace(base, plant=dataclasses.replace(base.plant, thrust_coef=3.0e-6, drag_coef=1.6e-7))
    r = simulate(hidden)
    first = tmp_path / "first"
    write_quarc(first, FlightLog(first, r.time_s, r.voltage_V, r.euler_meas_deg, r.euler_des_deg, "quarc"))
    ident = identify_plant(first, base, ("thrust_coef", "drag_coef"), undetermined="drop")
    assert ident.result.names == ("thrust_coef",) and ident.undetermined == ("drag_coef",)
    pool = (
        Candidate("roll", (6.0, 0.0, 0.0), (3.0,) * 3, (0.75,) * 3, 6.0),
        Candidate("pitch and yaw", (0.0, 6.0, 10.0), (3.0, 3.0, 4.0), (0.75, 0.75, 1.0), 6.0),
    )
    pred = suggest(ident, pool)
    assert pred.candidate.name == "pitch and yaw"  # roll again would not determine d
    assert (np.abs(pred.desired_deg).max(axis=0) <= LIMITS_DEG).all() and pred.time_s[-1] <= MAX_DURATION_S
    assert pred.max_saturated_s <= MAX_SATURATED_S
    d = pred.names.index("drag_coef")
    assert math.isinf(pred.today_half_width[d]) and pred.predicted_half_width[d] < 0.5 * pred.magnitude[d]
    ref = tmp_path / "suggested.csv"
    write_reference(pred, ref)
    assert ref.read_text().splitlines()[0] == "time_s,roll_des_deg,pitch_des_deg,yaw_des_deg"
    stub = FlightLog(ref, pred.time_s, np.zeros((pred.time_s.size, 4)), np.zeros((pred.time_s.size, 3)), pred.desired_deg, "csv")
    run = simulate(replay_config(hidden, stub))  # the hidden twin runs the suggested reference from rest
    second = tmp_path / "second"
    write_quarc(second, FlightLog(second, run.time_s, run.voltage_V, run.euler_meas_deg, run.euler_des_deg, "quarc"))
    both = identify_plant(first, base, ("thrust_coef", "drag_coef"), also=(second,)).result
    truth = both.parameterization.values(hidden.plant)
    lo, hi = both.interval
    for i, name in enumerate(both.names):
        predicted = pred.predicted_half_width[pred.names.index(name)]
        assert lo[i] <= truth[i] <= hi[i], (name, both.estimate[i], both.half_width[i], truth[i])
        assert 0.5 <= both.half_width[i] / predicted <= 2.0, (name, both.half_width[i], predicted)


def test_the_candidates_stay_within_the_labs_limits_and_a_saturating_run_is_measured():
    from hover_twin.identify.design import LIMITS_DEG, MAX_DURATION_S, Candidate, _saturated_stretch_s, candidates

    t = np.arange(0, 20, 0.002)
    for c in candidates():
        c.check()
        d = c.desired_deg(t)
        assert (np.abs(d).max(axis=0) <= LIMITS_DEG).all() and c.duration_s <= MAX_DURATION_S, c.name
    assert any(c.step for c in candidates()) and any(not c.step for c in candidates())
    with pytest.raises(ValueError, match="yaw amplitude 20 deg beyond"):
        Candidate("too far", (0.0, 0.0, 20.0), (4.0,) * 3, (1.0,) * 3, 10.0).check()
    with pytest.raises(ValueError, match="at most 30 s"):
        Candidate("too long", (1.0, 0.0, 0.0), (4.0,) * 3, (1.0,) * 3, 31.0).check()
    v = np.full((100, 4), 5.0)
    v[10:61, 2] = 24.0  # 51 periods at V_max: 0.102 s
    assert _saturated_stretch_s(v, 24.0, 0.002) == pytest.approx(0.102)
    v[35, 2] = 23.0
    assert _saturated_stretch_s(v, 24.0, 0.002) == pytest.approx(0.05)

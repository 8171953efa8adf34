"""The sweep: plan and sampling, rows equal to single runs, output, resume, interrupts, bounds."""

import dataclasses
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hover_twin.config import ConfigError, build_config
from hover_twin.metrics import compute
from hover_twin.files import OutputError
from hover_twin.params import RunConfig
from hover_twin.core.simulation import simulate
from hover_twin import sweep as sw
from hover_twin.sweep import (
    SweepRequest,
    SweepSettings,
    execute,
    parse_angles,
    part_path,
    plan,
    plan_hash,
    read_rows,
    run_sweep,
    summarize,
    sweep_settings,
)

ROOT = Path(__file__).resolve().parent.parent


def same_rows(a: list[dict], b: list[dict]) -> bool:
    """Equal row for row, value for value, NaN equal to NaN."""

    def same(x, y):
        return x == y or (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y))

    return len(a) == len(b) and all(ra.keys() == rb.keys() and all(same(ra[k], rb[k]) for k in ra) for ra, rb in zip(a, b))


def short(duration=2.0) -> RunConfig:
    return build_config({"scenario": {"duration": duration}})


# ---------------------------------------------------------------------------------------------- plan


def test_angles_and_initial_conditions():
    assert parse_angles("5:25:5") == (5.0, 10.0, 15.0, 20.0, 25.0)
    assert parse_angles("0,7.5") == (0.0, 7.5)
    for bad in ("5:25", "5:25:0", "25:5:5", "a:b:c", "nan,1"):
        with pytest.raises(ConfigError, match="^angles: "):
            parse_angles(bad)
    assert len(plan(SweepRequest(short(), SweepSettings(), ics="diagonal"))) == 10
    specs = plan(SweepRequest(short(), SweepSettings(), ics="grid", scenarios=("pitch",)))
    assert len(specs) == 125
    assert {s.initial_deg for s in specs} == {(r, p, y) for r in sw.PAPER_ANGLES for p in sw.PAPER_ANGLES for y in sw.PAPER_ANGLES}
    assert [s.index for s in specs] == list(range(125))


def test_sweep_table_is_validated():
    assert sweep_settings({}) == SweepSettings()
    s = sweep_settings({"sweep": {"samples": 4, "thrust_coef": 0.2, "inertia": 0, "noise_seeds": False}})
    assert (s.samples, s.thrust_coef, s.inertia, s.noise_seeds) == (4, 0.2, 0.0, False)
    assert sweep_settings({"sweep": {"samples": 2}}, {"samples": 9}).samples == 9
    for table, key in (
        ({"samples": 0}, "sweep.samples"),
        ({"samples": 1.5}, "sweep.samples"),
        ({"seed": -1}, "sweep.seed"),
        ({"drag_coef": 1.0}, "sweep.drag_coef"),
        ({"drag_coef": -0.1}, "sweep.drag_coef"),
        ({"drag_coef": "x"}, "sweep.drag_coef"),
        ({"noise_seeds": 1}, "sweep.noise_seeds"),
        ({"bogus": 1}, "sweep.bogus"),
    ):
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            sweep_settings({"sweep": table})
    with pytest.raises(ConfigError, match="sweep"):
        sweep_settings({"sweep": 3})
    build_config({"sweep": {"samples": 3}})  # the run command accepts and ignores the table


def test_sampling_is_seeded_reproducible_and_independent_per_key():
    base = short()
    settings = SweepSettings(samples=3, seed=11, thrust_coef=0.2, voltage_const=0.1, rotor_inertia=0.5)
    a = plan(SweepRequest(base, settings, ics="diagonal", angles=(5, 10)))
    b = plan(SweepRequest(base, settings, ics="diagonal", angles=(5, 10)))
    assert [s.config for s in a] == [s.config for s in b]
    plants = [s.config.plant for s in a]
    assert len({p for p in plants}) == 6  # 2 ICs x 3 samples, shared by the two scenarios
    assert a[0].config.plant == a[1].config.plant and a[0].scenario != a[1].scenario
    nominal = base.plant
    for p in plants:
        assert abs(p.thrust_coef / nominal.thrust_coef - 1) <= 0.2
        assert abs(p.voltage_const / nominal.voltage_const - 1) <= 0.1
        assert p.drag_coef == nominal.drag_coef and p.arm_length == nominal.arm_length
    seeds = {s.config.sensor.seed for s in a}
    assert len(seeds) == 6
    # another spread does not change the draws of the others
    c = plan(SweepRequest(base, dataclasses.replace(settings, drag_coef=0.3), ics="diagonal", angles=(5, 10)))
    assert [s.config.plant.thrust_coef for s in c] == [s.config.plant.thrust_coef for s in a]
    assert [s.config.sensor.seed for s in c] == [s.config.sensor.seed for s in a]
    # another root seed changes them
    d = plan(SweepRequest(base, dataclasses.replace(settings, seed=12), ics="diagonal", angles=(5, 10)))
    assert [s.config.plant for s in d] != [s.config.plant for s in a]
    # without noise_seeds every sample keeps the config's seed
    e = plan(SweepRequest(base, dataclasses.replace(settings, noise_seeds=False), ics="diagonal", angles=(5,)))
    assert {s.config.sensor.seed for s in e} == {base.sensor.seed}


def test_one_sample_is_the_config_itself():
    base = short()
    for s in plan(SweepRequest(base, SweepSettings(), ics="diagonal")):
        assert s.config.plant == base.plant and s.config.sensor == base.sensor


def test_sampled_lambda_follows_the_plant():
    """The paper's own columns, Lambda = B B_hat^-1, in its rows; NaN in the LQR's (which has no B_hat)."""
    from hover_twin.controllers.paper_params import input_gain_mismatch

    request = SweepRequest(short(), SweepSettings(samples=2, thrust_coef=0.3, drag_coef=0.3), angles=(5,), scenarios=("pitch",), controllers=("paper", "lqr"))
    specs = plan(request)
    rows = execute(specs, workers=1)
    assert {s.config.controller.name for s in specs} == {"paper", "lqr"}
    for s, r in zip(specs, sorted(rows, key=lambda r: r["run"])):
        lam = (r["lambda_1"], r["lambda_2"], r["lambda_3"])
        if s.config.controller.name == "paper":
            assert lam == pytest.approx(input_gain_mismatch(s.config), rel=1e-15)
        else:
            assert all(math.isnan(v) for v in lam), lam
        assert r["b"] == s.config.plant.thrust_coef


# ---------------------------------------------------------------------------------------------- rows


def test_rows_equal_the_single_runs_metrics():
    base = short(6.0)
    specs = plan(SweepRequest(base, SweepSettings(), ics="diagonal", angles=(5, 25)))
    rows = sorted(execute(specs, workers=1), key=lambda r: r["run"])
    for spec, row in zip(specs, rows):
        m = compute(simulate(spec.config))
        assert row["max_error_deg"] == m.max_error_deg
        assert row["max_yaw_error_deg"] == m.max_axis_error_deg[2]
        assert row["max_voltage_V"] == m.max_voltage_V
        assert row["saturated_fraction"] == m.saturated_fraction
        assert row["status"] == "completed" and not row["diverged"]


def test_rows_do_not_depend_on_workers_or_batch_size():
    specs = plan(SweepRequest(short(1.5), SweepSettings(samples=2, thrust_coef=0.2, inertia=0.1), ics="diagonal", angles=(5, 15, 25)))
    one = sorted(execute(specs, workers=1), key=lambda r: r["run"])
    two = sorted(execute(specs, workers=2, max_batch=5), key=lambda r: r["run"])
    assert same_rows(one, two)


def test_a_faulted_run_is_a_row_and_the_sweep_goes_on(tmp_path):
    base = short(1.0)
    bad = dataclasses.replace(base, estimates=dataclasses.replace(base.estimates, thrust_coef=1e-320))
    specs = [sw.RunSpec(0, "pitch", (5.0,) * 3, 0, 0, base), sw.RunSpec(1, "pitch", (5.0,) * 3, 0, 0, bad)]
    rows = sorted(execute(specs, workers=1), key=lambda r: r["run"])
    assert rows[0]["status"] == "completed"
    assert rows[1]["status"] == "controller fault" and rows[1]["diverged"] and "non-finite" in rows[1]["message"]
    assert "controller fault" in summarize(rows)


# ---------------------------------------------------------------------------------------------- output


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_output_roundtrip_and_resume(tmp_path, suffix, monkeypatch):
    base, settings = short(1.0), SweepSettings()
    out = tmp_path / f"sweep{suffix}"
    full = run_sweep(base, settings, angles=(5, 10, 15), out=out, workers=1)
    assert out.exists() and not part_path(out).exists()
    rows = read_rows(out)
    assert same_rows(rows, full.rows) and len(rows) == 6
    # an interrupted sweep: the first three rows in PATH.part
    out2 = tmp_path / f"again{suffix}"
    sw.write_rows(rows[:3], part_path(out2), suffix[1:])
    ran = []
    real = sw.runner.simulate_unit

    def counting(specs, *args, **kwargs):
        ran.extend(s.index for s in specs)
        return real(specs, *args, **kwargs)

    monkeypatch.setattr(sw.runner, "simulate_unit", counting)
    resumed = run_sweep(base, settings, angles=(5, 10, 15), out=out2, resume=True, workers=1)
    assert sorted(ran) == [3, 4, 5] and resumed.resumed == 3
    assert same_rows(read_rows(out2), rows)
    assert not part_path(out2).exists()
    # resuming a finished output runs nothing
    ran.clear()
    run_sweep(base, settings, angles=(5, 10, 15), out=out2, resume=True, workers=1)
    assert ran == [] and same_rows(read_rows(out2), rows)


def test_resume_refuses_another_plan_and_a_stale_part(tmp_path):
    base = short(1.0)
    out = tmp_path / "s.parquet"
    run_sweep(base, SweepSettings(), angles=(5,), out=out, workers=1)
    with pytest.raises(OutputError, match="different sweep"):
        run_sweep(base, SweepSettings(), angles=(5, 10), out=out, resume=True, workers=1)
    sw.write_rows([], part_path(out), "parquet")
    with pytest.raises(OutputError, match="^out: .* holds an interrupted sweep"):
        run_sweep(base, SweepSettings(), angles=(5,), out=out, workers=1)
    with pytest.raises(OutputError, match=r"\.parquet or \.csv"):
        run_sweep(base, SweepSettings(), angles=(5,), out=tmp_path / "s.txt", workers=1)
    (tmp_path / "junk.csv").write_text("a,b\n1,2\n")
    with pytest.raises(OutputError, match="not a sweep output"):
        read_rows(tmp_path / "junk.csv")
    one, seed_1 = SweepRequest(base, SweepSettings(), "diagonal", (5,), ("pitch",)), SweepRequest(base, SweepSettings(seed=1), "diagonal", (5,), ("pitch",))
    assert plan_hash(one) != plan_hash(seed_1)


def test_the_plan_hash_of_an_unchanged_plan_is_pinned():
    """--resume ties a table to its plan by this hash: the same plan must keep its value across versions."""
    from hover_twin.sweep import parse_vary

    assert plan(SweepRequest(RunConfig(), SweepSettings()))[0].plan_hash == "0d96c5b31c80dac9"
    assert plan_hash(SweepRequest(RunConfig(), SweepSettings(), "diagonal", parse_angles("5:25:5"), ("pitch", "roll"))) == "0d96c5b31c80dac9"
    vary = (parse_vary("faults.sensor_delay_periods=0,2"),)
    settings = SweepSettings(samples=2, thrust_coef=0.1)
    specs = plan(SweepRequest(short(), settings, ics="grid", angles=(5.0, 10.0), scenarios=("roll",), controllers=("paper", "lqr"), vary=vary))
    assert {s.plan_hash for s in specs} == {"03b19f7dfc2a0f1b"}
    assert plan_hash(SweepRequest(short(), settings, "grid", (5.0, 10.0), ("roll",), ("paper", "lqr"), vary)) == "03b19f7dfc2a0f1b"


def test_the_plan_hash_takes_the_tables_of_the_plans_own_controllers_only():
    """A plan's hash covers every shared table and its own controllers' tables: another controller's
    table (or one added to the registry) leaves it as it was; its own controller's table changes it."""
    from hover_twin.controllers.lqr_params import LqrParams
    from hover_twin.controllers.paper_params import Gains

    base = RunConfig()
    paper = plan_hash(SweepRequest(base, SweepSettings(), controllers=("paper",)))
    assert plan_hash(SweepRequest(dataclasses.replace(base, lqr=LqrParams(bias_voltage=3.0)), SweepSettings(), controllers=("paper",))) == paper
    assert plan_hash(SweepRequest(dataclasses.replace(base, gains=Gains(alpha=(3.0, 3.0, 3.0))), SweepSettings())) != paper
    lqr = plan_hash(SweepRequest(base, SweepSettings(), controllers=("lqr",)))
    assert plan_hash(SweepRequest(dataclasses.replace(base, lqr=LqrParams(bias_voltage=3.0)), SweepSettings(), controllers=("lqr",))) != lqr
    assert plan_hash(SweepRequest(dataclasses.replace(base, gains=Gains(alpha=(3.0, 3.0, 3.0))), SweepSettings(), controllers=("lqr",))) == lqr
    # a new table beside the shared ones changes no hash of a plan that does not read it
    from hover_twin.config import to_toml

    assert "[lqr]" not in to_toml(base, ("plant", "gains")) and to_toml(base, ("gains", "plant")).startswith("[plant]")


def test_run_sweep_without_settings_takes_the_defaults():
    outcome = run_sweep(short(0.2), angles=(5.0,), scenarios=("pitch",), workers=1)
    assert len(outcome.rows) == 1 and SweepRequest(short(0.2)).settings == SweepSettings()


def test_run_sweep_plan_and_plan_hash_take_one_request(tmp_path, monkeypatch):
    """plan and plan_hash take a SweepRequest; run_sweep takes one, or its fields as before (the
    same plan, hash and rows); hover-twin sweep hands run_sweep one request."""
    import inspect

    assert list(inspect.signature(plan).parameters) == ["request"] == list(inspect.signature(plan_hash).parameters)
    base = short(0.5)
    request = SweepRequest(base, SweepSettings(), angles=(5, 10), scenarios=["pitch"], controllers=["paper", "lqr"])
    assert request.scenarios == ("pitch",) and request.controllers == ("paper", "lqr") and request.angles == (5, 10)
    assert SweepRequest(base, SweepSettings(), controllers=()).controller_names == (base.controller.name,)
    by_request = run_sweep(request, out=tmp_path / "a.csv", workers=1)
    by_keywords = run_sweep(base, SweepSettings(), angles=(5, 10), scenarios=("pitch",), controllers=("paper", "lqr"), out=tmp_path / "b.csv", workers=1)
    assert same_rows(by_request.rows, by_keywords.rows) and by_request.planned == 4
    assert {r["plan_hash"] for r in by_request.rows} == {plan_hash(request)}
    with pytest.raises(TypeError, match="angles"):
        run_sweep(request, angles=(5,))
    with pytest.raises(TypeError, match="settings"):
        run_sweep(request, SweepSettings())
    seen = []
    monkeypatch.setattr(sw, "run_sweep", lambda request, **kw: seen.append(request) or by_request)
    from hover_twin.cli import main

    assert main(["sweep", "--duration", "0.5", "--angles", "5,10", "--scenario", "pitch", "--controller", "paper", "lqr"]) == 0
    assert len(seen) == 1 and plan_hash(seen[0]) == plan_hash(request)


def test_interrupt_keeps_the_finished_batches(tmp_path, monkeypatch):
    base = short(1.0)
    out = tmp_path / "s.csv"
    calls = []
    real = sw.runner.simulate_unit

    def interrupted_second(specs, *args, **kwargs):
        calls.append(len(specs))
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(specs, *args, **kwargs)

    monkeypatch.setattr(sw.runner, "simulate_unit", interrupted_second)
    outcome = run_sweep(base, SweepSettings(), angles=(5, 10, 15, 20), out=out, workers=1, max_batch=4)
    assert outcome.interrupted and len(outcome.rows) == 4
    assert not out.exists() and len(read_rows(part_path(out))) == 4
    monkeypatch.setattr(sw.runner, "simulate_unit", real)
    done = run_sweep(base, SweepSettings(), angles=(5, 10, 15, 20), out=out, resume=True, workers=1, max_batch=4)
    assert len(done.rows) == 8 and done.resumed == 4 and out.exists()


def _sweep_cmd(out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "hover_twin", "sweep", "--ics", "grid", "--scenario", "pitch", "--duration", "2",
            "--batch-size", "25", "--workers", "1", "--out", str(out), *extra]  # fmt: skip


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_flushes_finished_rows_and_exits_130(tmp_path, sig):
    out = tmp_path / "grid.parquet"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(_sweep_cmd(out), cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    part = part_path(out)
    deadline = time.monotonic() + 120
    while not part.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "--resume" in stderr
    kept = read_rows(part)
    assert 25 <= len(kept) < 125 and not out.exists()
    # --resume finishes the rest without redoing the kept runs
    proc = subprocess.run(_sweep_cmd(out, "--resume"), cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert f"({len(kept)} from the earlier output)" in proc.stdout
    rows = read_rows(out)
    assert [r["run"] for r in rows] == list(range(125))
    by_run = {r["run"]: r for r in rows}
    assert same_rows([by_run[r["run"]] for r in kept], kept)


def test_cli_errors_are_one_line(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for args, text in (
        (["sweep", "--angles", "1:2"], "--angles"),
        (["sweep", "--out", str(tmp_path / "x.txt")], ".parquet or .csv"),
        (["sweep", "--resume"], "--out"),
        (["sweep", "--samples", "0"], "--samples"),
    ):
        proc = subprocess.run([sys.executable, "-m", "hover_twin", *args], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2, (args, proc.stderr)
        assert proc.stderr.startswith("hover-twin: error:") and text in proc.stderr and proc.stderr.count("\n") == 1


# ---------------------------------------------------------------------------------------------- bounds
#
# The paper's family through the sweep: diagonal initial conditions 5..25 deg, pitch and roll,
# 10 % noise, seed 0, 20 s. Measured (scenario, deg): max error angle t >= 4 s, RMS t >= 10 s,
# max error over the last quarter (t >= 15 s). Bounds: about 5 % above measured, and not better than
# 80 % of it (a change that improves tracking that much is news too).

FAMILY = {
    ("pitch", 5): (2.821, 0.891, 1.168),
    ("pitch", 10): (5.488, 1.572, 1.990),
    ("pitch", 15): (8.134, 2.286, 2.867),
    ("pitch", 20): (10.676, 2.984, 3.722),
    ("pitch", 25): (13.026, 3.636, 4.510),
    ("roll", 5): (2.550, 0.738, 0.931),
    ("roll", 10): (5.125, 1.470, 1.813),
    ("roll", 15): (7.675, 2.202, 2.699),
    ("roll", 20): (10.132, 2.913, 3.555),
    ("roll", 25): (12.414, 3.580, 4.346),
}
HEADROOM, FLOOR = 1.05, 0.8


@pytest.fixture(scope="module")
def family_rows():
    rows = execute(plan(SweepRequest(RunConfig(), SweepSettings(), ics="diagonal")), workers=0)
    return {(r["scenario"], int(r["roll0_deg"])): r for r in rows}


def family_violations(r: dict, key) -> list[str]:
    """What takes a row of the paper's family out of its band (empty: within)."""
    out = []
    if r["status"] != "completed" or not r["converged"]:
        out.append(f"status {r['status']}, converged {r['converged']}")
    for name, measured in zip(("max_error_deg", "rms_error_deg", "tail_max_error_deg"), FAMILY[key]):
        if not FLOOR * measured <= r[name] <= HEADROOM * measured:
            out.append(f"{name} = {r[name]:.3f} (measured {measured})")
    # saturation: none up to 15 deg; the 20 and 25 deg starts touch 24 V for 0.04 % and 0.15 %
    if key[1] <= 15 and not (r["saturated_fraction"] == 0.0 and r["max_voltage_V"] < 24.0):
        out.append(f"saturated {r['saturated_fraction']:.4f}, max {r['max_voltage_V']:.2f} V")
    if key[1] > 15 and not 0.0 < r["saturated_fraction"] < 0.003:
        out.append(f"saturated {r['saturated_fraction']:.4f}")
    return out


@pytest.mark.parametrize("key", sorted(FAMILY), ids=lambda k: f"{k[0]}-{k[1]}deg")
def test_family_tracking_bounds(family_rows, key):
    assert family_violations(family_rows[key], key) == []


@pytest.mark.parametrize(
    "change",
    [
        {"gains": {"k": [4.2 * 0.8, 0.7 * 0.8, 0.7 * 0.8]}},  # 20 % less gain
        {"gains": {"alpha": [2.7 * 1.3, 3.9, 3.9]}},
        {"plant": {"drag_coef": 1.193e-7 * 1.2}},  # a yaw input gain 20 % stronger than measured
    ],
    ids=["k-0.8", "alpha-1.3", "drag-1.2"],
)
def test_family_bounds_catch_a_changed_loop(change):
    # the band can fail: each of these changes takes at least half of the family out of it
    # (switching the 10 % noise off does not: it leaves every run inside)
    rows = execute(plan(SweepRequest(build_config(change), SweepSettings(), ics="diagonal")), workers=0)
    outside = [r for r in rows if family_violations(r, (r["scenario"], int(r["roll0_deg"])))]
    assert len(outside) >= 5, [(r["scenario"], r["roll0_deg"]) for r in rows if r not in outside]


# The full paper grid (125 initial conditions x 2 scenarios x 20 s): worst case over the grid.
GRID_WORST = {"max_error_deg": 13.338, "rms_error_deg": 3.765, "tail_max_error_deg": 4.710}


@pytest.mark.slow
def test_full_grid_worst_case():
    rows = execute(plan(SweepRequest(RunConfig(), SweepSettings(), ics="grid")), workers=0)
    assert len(rows) == 250 and all(r["status"] == "completed" for r in rows)
    for name, measured in GRID_WORST.items():
        worst = max(r[name] for r in rows)
        assert FLOOR * measured <= worst <= HEADROOM * measured, f"{name}: worst {worst:.3f} (measured {measured})"
    assert all(r["converged"] for r in rows)


def test_reproduce_paper_script_writes_report_and_figures(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "reproduce_paper.py"), "--out", str(tmp_path), "--no-grid", "--no-gains"],
        env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    report = (tmp_path / "paper_reproduction.md").read_text()
    for fig in (1, 2, 3, 4, 6, 7, 8, 9):
        (png,) = tmp_path.glob(f"fig{fig}_*.png")
        assert f"]({png.name})" in report and png.stat().st_size < 200_000
    assert len(list((tmp_path / "recordings").glob("*.rrd"))) == 4
    assert "within 4 s" in report and "**disagrees**" in report  # yaw is slower than the paper says


def test_a_sweep_too_long_for_memory_is_bad_input(capsys):
    from hover_twin.cli import main

    assert main(["sweep", "--duration", "1000000", "--angles", "5", "--scenario", "pitch", "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "GB in the batched runner" in err


def test_batches_shrink_to_fit_the_memory_budget():
    import dataclasses

    from hover_twin.params import RunConfig
    from hover_twin.sweep import BATCH_MEMORY_BYTES, runs_per_batch

    c = RunConfig()
    assert runs_per_batch(c) >= 128  # the default 20 s runs: whole default batches
    long = dataclasses.replace(c, scenario=dataclasses.replace(c.scenario, duration=2000.0))
    fit = runs_per_batch(long)
    assert 1 <= fit < 128 and fit * long.n_periods * 48 * 8 <= BATCH_MEMORY_BYTES


def test_resume_onto_a_finished_table_of_another_plan_is_one_line_and_exit_2(tmp_path, capsys):
    from hover_twin.cli import main

    out = tmp_path / "t.csv"
    common = ["sweep", "--scenario", "pitch", "--duration", "0.5", "--workers", "1", "--out", str(out)]
    assert main([*common, "--angles", "5"]) == 0
    capsys.readouterr()
    assert main([*common, "--angles", "5,10", "--resume"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("hover-twin: error: --resume:") and "different sweep" in err, err
    assert len(read_rows(out)) == 1  # the finished table is untouched


@pytest.mark.parametrize("form", ["spaced", "repeated"])
def test_controller_and_scenario_take_several_values_in_either_form(form):
    from hover_twin.cli import build_parser

    if form == "spaced":
        argv = ["sweep", "--controller", "paper", "lqr", "--scenario", "pitch", "roll"]
    else:
        argv = ["sweep", "--controller", "paper", "--controller", "lqr", "--scenario", "pitch", "--scenario", "roll"]
    args = build_parser().parse_args(argv)
    assert args.controller == ["paper", "lqr"] and args.scenario == ["pitch", "roll"]
    mixed = build_parser().parse_args(["sweep", "--controller", "paper", "lqr", "--controller", "paper"])
    assert mixed.controller == ["paper", "lqr", "paper"]


def test_the_robustness_report_marks_the_figures_of_broken_runs_machine_dependent():
    """Past a breaking point a run is chaotic: rounding that differs between CPUs shows in its
    digits, so the report marks those figures (and says where bit identity holds)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("robustness_study", ROOT / "scripts" / "robustness_study.py")
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)
    cell = {"rms": 9.0, "max": 12.0, "sat": 0.5, "broken": True}
    fine = {"rms": 0.5, "max": 1.0, "sat": 0.0, "broken": False}
    lines = study.axis_table("sensor.noise", "", (0.1,), {("paper", 0.1): fine, ("lqr", 0.1): cell, ("policy", 0.1): fine})
    assert lines[-1].endswith("| 0.50 / 1.00 deg / 0.0 % | 9.00 / 12.00 deg / 50.0 % (broken†) | 0.50 / 1.00 deg / 0.0 % |")
    report = (ROOT / "scripts" / "report" / "robustness.md").read_text()
    assert "machine-dependent" in report and "one machine and build" in report
    rows = [line for line in report.splitlines() if line.startswith("|")]
    assert any("(broken†)" in r for r in rows) and any("fails†" in r for r in rows)
    assert not any("(broken)" in r or "fails (" in r for r in rows)


def test_start_stop_step_is_parsed_once_for_angles_and_vary():
    """--angles and --vary read START:STOP:STEP the same way, to the same rounding."""
    for text in ("5:25:5", "0:1:0.1", "0:1:0.123456789012345", "0.05:0.5:0.05"):
        angles = parse_angles(text)
        assert tuple(sw.parse_vary(f"sensor.noise={text}").values) == angles
    assert parse_angles("0:1:0.123456789012345")[1] == 0.123456789012  # 12 digits, as --vary always had
    assert parse_angles("-3:3:0.7")[0] == -3.0 and parse_angles("0:1:0.1")[3] == 0.3

"""The ``policy`` controller: a learned MLP in the compiled core (hover_twin.controllers.policy), its
file (hover_twin.controllers.mlp), the shipped policy, and the training script where the ``learn``
extra is installed. Every policy file here but the shipped one is written by the test."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hover_twin.cli import main
from hover_twin.config import ConfigError, build_config
from hover_twin.controllers import make_controller
from hover_twin.controllers.base import OUTPUT_VIRTUAL, OUTPUT_VOLTAGE
from hover_twin.controllers.mlp import N_FEATURES, read_policy, write_policy
from hover_twin.controllers.policy import PolicyController
from hover_twin.core.batch import run_batch
from hover_twin.metrics import compute
from hover_twin.controllers.policy_params import PolicyParams
from hover_twin.params import ControllerParams, ParameterError, RunConfig, ScenarioParams
from hover_twin.core.simulation import simulate
from hover_twin.sweep import SweepSettings, run_sweep
from hover_twin.sweep.vary import Axis

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ROOT / "scripts" / "policy" / "paper-scenarios.npz"


def random_policy(path: Path, *, seed: int = 0, hidden=(16, 12), activation="tanh", action="virtual", **changes) -> Path:
    """A policy file of random weights (gains small enough that the frame stays near level in a short run)."""
    rng = np.random.default_rng(seed)
    n_out = 3 if action == "virtual" else 4
    sizes = [N_FEATURES, *hidden, n_out]
    arrays = dict(
        weights=[rng.normal(0.0, 0.6, (sizes[i + 1], sizes[i])) for i in range(len(sizes) - 1)],
        biases=[rng.normal(0.0, 0.1, sizes[i + 1]) for i in range(len(sizes) - 1)],
        activation=activation, obs_offset=rng.normal(0.0, 0.01, N_FEATURES), obs_scale=[0.1, 0.1, 0.1, 0.5, 0.5, 0.5], action=action,
        action_offset=[0.0] * 3 if action == "virtual" else [4.0] * 4, action_scale=[60.0, 60.0, 120.0] if action == "virtual" else [1.0] * 4,
        rate_cutoff_hz=10.0, rate_damping=0.7,
    )  # fmt: skip
    arrays.update(changes)
    write_policy(path, **arrays)
    return path


def policy_config(weights: Path, **scenario) -> RunConfig:
    return RunConfig(controller=ControllerParams("policy"), policy=PolicyParams(str(weights)),
                     scenario=ScenarioParams.preset(scenario.pop("name", "pitch"), **{"duration": 1.0, **scenario}))  # fmt: skip


# ---------------------------------------------------------------------------------------------
# the compiled MLP


@pytest.mark.parametrize(
    "hidden, activation, action, hold",
    [((16, 12), "tanh", "virtual", 1), ((32,), "relu", "voltage", 1), ((8, 24, 5), "relu", "virtual", 3), ((), "tanh", "voltage", 10)],
)
def test_the_compiled_mlp_is_the_numpy_forward_pass_of_the_same_weights(tmp_path, hidden, activation, action, hold):
    """Every hold-th period (from the first) the command is the NumPy forward pass of that period's
    features; in between it is held."""
    path = random_policy(tmp_path / "p.npz", seed=len(hidden), hidden=hidden, activation=activation, action=action, hold_periods=hold)
    policy = read_policy(path)
    ctl = PolicyController(policy, 0.002)
    assert ctl.output == (OUTPUT_VIRTUAL if action == "virtual" else OUTPUT_VOLTAGE)
    rng = np.random.default_rng(1)
    ctl.reset()
    clipped = 0
    for k in range(300):
        q = rng.normal(size=4) * [1.0, 0.2, 0.2, 0.2] + [3.0, 0, 0, 0]
        q /= np.linalg.norm(q)
        qd = rng.normal(size=4) * [1.0, 0.1, 0.1, 0.1] + [3.0, 0, 0, 0]
        qd /= np.linalg.norm(qd)
        out = np.array(ctl.control(q, qd))
        width = 3 if action == "virtual" else 4
        cmd, feats, a = out[:width], out[width : width + 6], out[width + 6 :]
        if k % hold == 0:
            expected = policy.forward(feats)
        np.testing.assert_allclose(cmd, expected, rtol=0, atol=1e-12 * max(1.0, np.abs(expected).max()))
        clipped += int(np.any(np.abs(a[: len(cmd)]) == 1.0))
        if width == 3:
            assert a[3] == 0.0
    assert clipped < 300  # some outputs inside the clip, so the layers themselves are compared


def test_the_features_are_the_error_vector_of_the_paper_law_and_its_filtered_rate(tmp_path):
    from hover_twin.controllers.discretize import rate_filter, zoh

    policy = read_policy(random_policy(tmp_path / "p.npz"))
    ctl = PolicyController(policy, 0.002)
    paper = make_controller(RunConfig())
    ctl.reset()
    paper.reset()
    ad, bd = zoh(*rate_filter(10.0, 0.7), 0.002)
    state = None
    for k in range(50):
        angle = 0.1 * math.sin(0.2 * k)
        q = np.array([math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0])
        qd = np.array([1.0, 0.0, 0.0, 0.0])
        feats = np.array(ctl.control(q, qd)[3:9])
        ev = np.array(paper.control(q, qd)[3:6])  # the paper law's e_v of the same samples
        np.testing.assert_array_equal(feats[:3], ev)
        if state is None:
            state = np.array([[e, 0.0] for e in ev])
        np.testing.assert_array_equal(feats[3:], state[:, 1])
        state = np.array([[ad[0, 0] * f1 + ad[0, 1] * f2 + bd[0] * e, ad[1, 0] * f1 + ad[1, 1] * f2 + bd[1] * e] for (f1, f2), e in zip(state, ev)])


# ---------------------------------------------------------------------------------------------
# one policy, the same rows everywhere


def test_a_policy_run_alone_in_a_batch_and_in_a_sweep_gives_the_same_rows(tmp_path):
    path = random_policy(tmp_path / "p.npz")
    config = policy_config(path)
    alone = simulate(config)
    assert alone.status.value == "completed" and alone.controller_signals[3:6] == ("ev1", "ev2", "ev3")
    other = dataclasses.replace(config, scenario=dataclasses.replace(config.scenario, initial_euler_deg=(5.0, -5.0, 0.0)))
    batch = run_batch([config, other], nthread=2)
    np.testing.assert_array_equal(batch[0].raw, alone.raw)
    np.testing.assert_array_equal(batch[1].raw, simulate(other).raw)
    # a sweep with the weights file as an axis: each row is its file's single run
    second = random_policy(tmp_path / "q.npz", seed=5)
    longer = policy_config(path, duration=5.0)
    outcome = run_sweep(longer, SweepSettings(), angles=(10.0,), scenarios=("pitch",), controllers=("policy",), out=tmp_path / "s.csv",
                        workers=1, vary=[Axis("policy.weights", (str(path), str(second)))])  # fmt: skip
    assert len(outcome.rows) == 2
    for row, weights in zip(sorted(outcome.rows, key=lambda r: r["run"]), (path, second)):
        single = compute(simulate(policy_config(weights, duration=5.0)))
        assert row["controller"] == "policy" and row["max_error_deg"] == single.max_error_deg, weights
    assert outcome.rows[0]["max_error_deg"] != outcome.rows[1]["max_error_deg"]


@pytest.mark.parametrize("action", ["virtual", "voltage"])
def test_a_policy_through_the_env_reproduces_its_run(tmp_path, action):
    from test_env import assert_same_as_run, drive

    from hover_twin.env import HoverEnv

    path = random_policy(tmp_path / "p.npz", action=action)
    config = policy_config(path)
    result = simulate(config)
    ctl = make_controller(config)
    ctl.reset()
    width = 3 if action == "virtual" else 4
    infos, obs, *_ = drive(HoverEnv(config, action=action), lambda o: np.array(ctl.control(o[0:4], o[4:8])[:width]), seed=0)
    assert_same_as_run(infos, obs, result)


def test_a_policy_served_and_driven_reproduces_its_run(tmp_path):
    from test_realtime import Served

    from hover_twin.realtime.client import Client, Driver
    from hover_twin.result import N_STATE_COLS

    path = random_policy(tmp_path / "p.npz")
    config = build_config({"sensor": {"noise": 0.0}, "scenario": {"duration": 1.0}, "controller": {"name": "policy"},
                           "policy": {"weights": str(path)}, "faults": {"sensor_delay_periods": 2}})  # fmt: skip
    served = Served(config)
    with Client(("127.0.0.1", served.port)) as client:
        result = Driver(config).run(client)
    served.join()
    run = simulate(config)
    assert served.result[0].value == "completed" and served.server.stats.held == 0 and result.answered == run.n == 500
    raw = served.feed.raw
    np.testing.assert_array_equal(raw[:, :N_STATE_COLS], run.raw[:, :N_STATE_COLS])
    # a virtual-input controller's u is its own; the server's is eq. (5) of the voltages it got
    np.testing.assert_allclose(raw[:, N_STATE_COLS:], run.raw[:, N_STATE_COLS : N_STATE_COLS + 3], rtol=1e-9, atol=1e-9)


def test_run_and_compare_take_the_policy_from_the_command_line(tmp_path, capsys):
    from hover_twin.logs import FlightLog, write_quarc

    path = random_policy(tmp_path / "p.npz")
    toml = tmp_path / "policy.toml"
    toml.write_text(f'[controller]\nname = "policy"\n\n[policy]\nweights = "{path}"\n')
    assert main(["run", "--config", str(toml), "--duration", "0.5"]) == 0
    assert "policy (learned MLP 6x16x12x3 tanh" in capsys.readouterr().out
    config = build_config({"scenario": {"name": "square", "duration": 3.0, "square_phase_s": [1.0, 1.5, 2.0]}, "sensor": {"noise": 0.0},
                           "controller": {"name": "policy"}, "policy": {"weights": str(path)}})  # fmt: skip
    r = simulate(config)
    folder = tmp_path / "quarc"
    write_quarc(folder, FlightLog(folder, r.time_s, r.voltage_V, r.euler_meas_deg, r.euler_des_deg, "quarc"))
    assert main(["compare", str(folder), "--config", str(toml), "--horizons", "0.1", "--out", str(tmp_path / "report")]) == 0


# ---------------------------------------------------------------------------------------------
# refusals


def _npz(path: Path, **arrays) -> Path:
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return path


@pytest.mark.parametrize(
    "change, words",
    [
        ("missing", "no such file"),
        ("sizes", "layer sizes [5, 16, 12, 3]: the input must be 6 wide"),
        ("output", "layer sizes [6, 16, 12, 4]: the input must be 6 wide, the output 3 (virtual)"),
        ("shape", "'W1' has shape (12, 15), the layer sizes want (12, 16)"),
        ("activation", "activation 'gelu' is not one the compiled core knows (tanh, relu)"),
        ("nan", "'W0' holds a value that is not finite"),
        ("scale", "'obs_scale' must be > 0 everywhere"),
        ("text", "not a policy .npz"),
        ("format", "format 'other', expected 'hover_twin.policy/1'"),
    ],
)
def test_a_missing_or_malformed_policy_file_is_one_line_and_exit_2(tmp_path, capsys, change, words):
    good = read_policy(random_policy(tmp_path / "good.npz"))
    arrays = dict(np.load(tmp_path / "good.npz"))
    bad = tmp_path / "bad.npz"
    if change == "sizes":
        arrays["sizes"] = np.array([5, 16, 12, 3])
    elif change == "output":
        arrays["sizes"] = np.array([6, 16, 12, 4])
    elif change == "shape":
        arrays["W1"] = np.zeros((12, 15))
    elif change == "activation":
        arrays["activation"] = np.array("gelu")
    elif change == "nan":
        arrays["W0"] = good.weights[0].copy()
        arrays["W0"][2, 3] = np.nan
    elif change == "scale":
        arrays["obs_scale"] = np.array([0.1, 0.1, 0.0, 0.5, 0.5, 0.5])
    elif change == "format":
        arrays["format"] = np.array("other")
    if change == "text":
        bad.write_text("not an archive\n")
    elif change != "missing":
        _npz(bad, **arrays)
    with pytest.raises(ParameterError, match="policy.weights: " + str(bad).replace(".", r"\.") + ": "):
        PolicyParams(str(bad))
    toml = tmp_path / "policy.toml"
    toml.write_text(f'[controller]\nname = "policy"\n\n[policy]\nweights = "{bad}"\n')
    out = tmp_path / "out.csv"
    assert main(["run", "--config", str(toml), "--duration", "0.2", "--csv", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("hover-twin: error: policy.weights: ") and words in err, err
    assert not out.exists()


def test_the_policy_controller_without_weights_is_refused_in_one_line(capsys):
    assert main(["run", "--controller", "policy", "--duration", "0.2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and 'policy.weights: the policy controller needs [policy] weights = "FILE.npz"' in err, err
    with pytest.raises(ConfigError, match="policy.weights: expected a string"):
        build_config({"policy": {"weights": 3}})


def test_a_rewritten_policy_file_is_read_again(tmp_path):
    path = random_policy(tmp_path / "p.npz", seed=1)
    first = read_policy(path)
    random_policy(tmp_path / "p.npz", seed=2, hidden=(9,))
    assert read_policy(path).sizes == (6, 9, 3) != first.sizes


# ---------------------------------------------------------------------------------------------
# the shipped policy


def test_the_shipped_policy_loads_without_torch():
    code = (
        "import sys\nsys.modules['torch'] = None\nsys.modules['stable_baselines3'] = None\n"
        "from hover_twin.controllers.mlp import read_policy\n"
        f"p = read_policy({str(SHIPPED)!r})\nprint(p.sizes, p.action, p.activation)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert SHIPPED.stat().st_size < 100_000
    info = json.loads(read_policy(SHIPPED).info)
    assert info["wall_s"] <= 20 * 60 and info["trained_steps"] > 0


LEVEL_BY_S = 4.0  # the shipped policy's target: from 10 deg on every axis to within 2 deg by 4 s, 10 % noise


@pytest.mark.parametrize("seed", [0, 1])
def test_the_shipped_policy_levels_the_frame_from_10_deg_on_every_axis_by_4_s(seed):
    config = build_config({"controller": {"name": "policy"}, "policy": {"weights": str(SHIPPED)}, "sensor": {"seed": seed},
                           "scenario": {"name": "custom", "track_axis": "none", "initial_euler_deg": [10.0, 10.0, 10.0], "duration": 8.0}})  # fmt: skip
    assert config.sensor.noise == 0.10
    m = compute(simulate(config))
    assert m.settling_time_s <= LEVEL_BY_S, m


# ---------------------------------------------------------------------------------------------
# the training script (only where the learn extra is installed)


def test_the_training_script_writes_a_policy_the_controller_runs_and_is_reproducible(tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("stable_baselines3")
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import train_policy
    finally:
        sys.path.remove(str(ROOT / "scripts"))
    outs = []
    for run in ("a", "b"):
        out = tmp_path / run / "p.npz"
        argv = ["--out", str(out), "--logdir", str(tmp_path / run / "logs"), "--timesteps", "200", "--n-steps", "20",
                "--batch-size", "50", "--envs-per-family", "1", "--episode-s", "0.2", "--rate-seconds", "0", "--no-progress",
                "--warm-start-steps", "20", "--curve", str(tmp_path / run / "curve.png")]  # fmt: skip
        assert train_policy.main(argv) == 0
        outs.append(read_policy(out))
    a, b = outs
    assert a.sizes == (6, 16, 3) and a.hold_periods == 10 and all(not b.any() for b in a.biases)  # the defaults: odd, held
    for wa, wb in zip(a.weights + a.biases, b.weights + b.biases):  # the same seed, the same policy
        np.testing.assert_array_equal(wa, wb)
    assert json.loads(a.info)["decisions"] >= 200
    assert (tmp_path / "a" / "logs" / "progress.csv").exists() and (tmp_path / "a" / "curve.png").exists()
    assert simulate(policy_config(tmp_path / "a" / "p.npz", duration=0.2)).status.value == "completed"

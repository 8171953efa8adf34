"""The Gymnasium environment: API, bit identity with runs, faults, reward, seeds, the vector env, recording."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import hover_twin.env  # noqa: F401  (registers HoverTwin-v0)
import hover_twin.stepping.lanes
from hover_twin.config import ConfigError, build_config
from hover_twin.controllers import make_controller
from hover_twin.core.actuator import eq6
from hover_twin.env import EnvOptions, EnvParams, HoverEnv, HoverVectorEnv
from hover_twin.stepping.lanes import desired_quat_rate
from hover_twin.params import ControllerParams, RunConfig, ScenarioParams
from hover_twin.recording import VOLTAGE_REF
from hover_twin.reference import desired_quat
from hover_twin.result import ExitStatus
from hover_twin.core.simulation import simulate

RERUN_CLI = Path(sys.executable).parent / "rerun"  # the wrapper rerun-sdk installs beside python
SHORT = RunConfig(scenario=ScenarioParams(duration=0.05))  # 25 periods
# every input stream and every injected fault at once: delayed, dropped-out, noisy encoders, gusts, a weak motor
FAULTY = build_config(
    {
        "scenario": {"name": "roll", "duration": 3.0, "initial_euler_deg": [5.0, -8.0, 20.0]},
        "sensor": {"seed": 7},
        "faults": {
            "sensor_delay_periods": 3,
            "encoder_dropout_probability": 0.05,
            "motor": 2,
            "motor_efficiency": 0.8,
            "motor_fault_time": 1.0,
        },
        "disturbance": {"gust_std": [0.01, 0.02, 0.005], "torque_body": [0.02, 0.0, 0.0], "torque_start": 0.5},
    }
)


def drive(env: HoverEnv, policy, seed: int):
    """One episode of ``policy(obs) -> action``; the per-step infos (reset's first) and the last step's flags."""
    obs, info = env.reset(seed=seed)
    infos, observations, rewards = [info], [obs], []
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        infos.append(info), observations.append(obs), rewards.append(reward)
        if terminated or truncated:
            return infos, np.array(observations), np.array(rewards), terminated, truncated


def paper_virtual(config):
    ctl = make_controller(config)
    ctl.reset()
    return lambda obs: np.array(ctl.control(obs[0:4], obs[4:8])[:3])


def paper_voltages(config):
    ctl, v = make_controller(config), np.empty(4)
    ctl.reset()

    def policy(obs):
        u = ctl.control(obs[0:4], obs[4:8])
        eq6(u[0], u[1], u[2], config.actuator.bias_voltage, v)
        return v.copy()

    return policy


def assert_same_as_run(infos, observations, result):
    """The env's true attitude at each period's start, the measurement it observed there and the voltages
    it applied equal the run's rows bit for bit."""
    n = result.n
    quat = np.array([i["quat_wxyz"] for i in infos])
    volts = np.array([i["voltage_V"] for i in infos[1:]])
    assert len(volts) == n
    np.testing.assert_array_equal(quat[:n], result.quat_wxyz)
    np.testing.assert_array_equal(observations[:n, 0:4], result.quat_meas_wxyz)
    np.testing.assert_array_equal(observations[:n, 4:8], result.quat_des_wxyz)
    np.testing.assert_array_equal(observations[:n, 8:12], desired_quat_rate(result.config.scenario, result.time_s))
    np.testing.assert_array_equal(volts, result.voltage_V)
    np.testing.assert_array_equal(np.array([i["saturation_mask"] for i in infos[1:]]), result.raw[:, 23].astype(int))


# ---------------------------------------------------------------------------------------------
# bit identity with runs


def test_paper_controller_through_the_env_reproduces_the_default_run_bit_for_bit():
    config = RunConfig()
    result = simulate(config)
    infos, obs, rewards, terminated, truncated = drive(HoverEnv(config, action="virtual"), paper_virtual(config), seed=0)
    assert truncated and not terminated and infos[-1]["status"] is ExitStatus.COMPLETED is result.status
    assert_same_as_run(infos, obs, result)
    space = HoverEnv(config).observation_space
    assert all(o in space for o in obs)
    # the errors the info reports are the run's (another formula, accurate near 0)
    np.testing.assert_allclose([i["error_angle_deg"] for i in infos[:-1]], result.error_angle_deg, atol=1e-6)


@pytest.mark.parametrize("table", [True, False], ids=["reference-table", "reference-by-chunk"])
def test_voltages_by_eq6_with_every_fault_and_stream_and_another_seed_reproduce_the_run(table, monkeypatch):
    if not table:  # as an episode too long for one table of the reference computes it
        monkeypatch.setattr(hover_twin.stepping.lanes, "REFERENCE_TABLE_MAX_PERIODS", 0)
    result = simulate(FAULTY)
    assert result.status is ExitStatus.COMPLETED and result.raw[:, 27].astype(int).any()  # faults were active
    env = HoverEnv(dataclasses.replace(FAULTY, sensor=dataclasses.replace(FAULTY.sensor, seed=0)), action="voltage")
    infos, obs, _, _, truncated = drive(env, paper_voltages(FAULTY), seed=7)  # reset(seed=7) is --seed 7
    assert truncated
    assert_same_as_run(infos, obs, result)
    # and with another seed the measurements differ: the seed reaches the streams
    other, obs_other, *_ = drive(env, paper_voltages(FAULTY), seed=8)
    assert not np.array_equal(obs_other[:, 0:4], obs[:, 0:4])


def test_lqr_voltages_through_the_env_reproduce_the_lqr_run():
    config = RunConfig(controller=ControllerParams("lqr"), scenario=ScenarioParams(duration=2.0))
    result = simulate(config)
    ctl = make_controller(config)
    ctl.reset()
    infos, obs, *_ = drive(HoverEnv(config), lambda o: np.array(ctl.control(o[0:4], o[4:8])[:4]), seed=0)
    assert_same_as_run(infos, obs, result)


@pytest.mark.parametrize("k, status", [(200.0, ExitStatus.DIVERGED), (1000.0, ExitStatus.PHYSICS_FAULT)])
def test_divergence_and_physics_faults_terminate_with_the_runs_status_and_message(k, status):
    config = build_config({"gains": {"k": [k] * 3}, "scenario": {"duration": 3.0}, "actuator": {"max_voltage": math.inf}})
    result = simulate(config)
    assert result.status is status
    env = HoverEnv(config, action="virtual")
    infos, obs, rewards, terminated, truncated = drive(env, paper_virtual(config), seed=0)
    assert terminated and not truncated
    assert len(infos) - 1 == result.n  # the step that ran the run's last row ends the episode
    assert (infos[-1]["status"], infos[-1]["message"]) == (result.status, result.message)
    assert_same_as_run(infos, obs, result)
    # ending early costs termination_cost per period left
    assert rewards[-1] <= -EnvParams().termination_cost * (config.n_periods - result.n)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(3))


def test_a_refused_command_ends_the_episode_as_a_controller_fault_without_running_the_period():
    env = HoverEnv(SHORT)
    _, before = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(np.array([1.0, np.nan, 1.0, 1.0]))
    assert terminated and not truncated
    assert info["status"] is ExitStatus.CONTROLLER_FAULT and info["message"].startswith(
        "non-finite or out-of-range command V = (1.0, nan"
    )
    assert info["time_s"] == 0.0 and np.array_equal(info["quat_wxyz"], before["quat_wxyz"])
    assert reward == pytest.approx(-(math.radians(before["error_angle_deg"]) ** 2) - 10.0 * SHORT.n_periods)


# ---------------------------------------------------------------------------------------------
# the Gymnasium API


@pytest.mark.parametrize("action", ["voltage", "virtual"])
def test_check_env_passes(action):
    env = gymnasium.make("HoverTwin-v0", config=SHORT, action=action)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_spaces_actions_limits_and_saturation_flags():
    env = HoverEnv(SHORT)
    assert env.action_space == gymnasium.spaces.Box(0.0, 24.0, (4,), np.float32)
    assert env.observation_space.shape == (12,) and env.observation_space.dtype == np.float64
    virtual = HoverEnv(SHORT, action="virtual").action_space
    np.testing.assert_array_equal(virtual.high, [576.0, 576.0, 1152.0])
    env.reset(seed=0)
    _, _, _, _, info = env.step([30.0, -5.0, 24.0, 3.0])  # a list works too
    np.testing.assert_array_equal(info["voltage_V"], [24.0, 0.0, 24.0, 3.0])  # the shim: 0 below, V_max above
    assert info["saturation_mask"] == 0b0001
    _, _, _, _, info = env.step(np.array([1, 2, 3, 4]))  # integers are volts too
    np.testing.assert_array_equal(info["voltage_V"], [1.0, 2.0, 3.0, 4.0])
    for wrong in (np.zeros(3), np.zeros((1, 4)), 2.0):
        with pytest.raises(ValueError, match="expected 4 numbers"):
            env.step(wrong)
    with pytest.raises(ValueError, match="action"):
        HoverEnv(SHORT, action="torque")


def test_truncated_exactly_at_the_duration_then_step_needs_a_reset():
    env = gymnasium.make("HoverTwin-v0", config=SHORT)
    env.reset(seed=1)
    flags = [env.step(np.full(4, 2.0, dtype=np.float32))[2:4] for _ in range(SHORT.n_periods)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])
    with pytest.raises(RuntimeError, match="reset"):
        env.unwrapped.step(np.full(4, 2.0))


def test_episodes_longer_than_an_input_chunk_and_reset_seeds():
    config = RunConfig(scenario=ScenarioParams(duration=2.4))  # 1200 periods: the inputs are refilled twice
    env = HoverEnv(config)
    first, info = env.reset()  # no seed: the config's
    assert info["seed"] == config.sensor.seed
    again, _ = env.reset(seed=config.sensor.seed)
    np.testing.assert_array_equal(first, again)
    policy = paper_voltages(config)
    infos, obs, *_ = drive(env, policy, seed=0)
    assert_same_as_run(infos, obs, simulate(config))
    # unseeded resets after a seeded one draw reproducible seeds from it
    env.reset(seed=5)
    seeds = [env.reset()[1]["seed"] for _ in range(2)]
    env.reset(seed=5)
    assert [env.reset()[1]["seed"] for _ in range(2)] == seeds and seeds[0] != seeds[1]


def test_reward_is_the_documented_one_with_configured_weights(tmp_path):
    path = tmp_path / "env.toml"
    path.write_text("[scenario]\nduration = 0.05\n[env]\nerror_weight = 2.0\neffort_weight = 0.001\n")
    env = gymnasium.make("HoverTwin-v0", config=str(path), scenario="roll")
    assert env.unwrapped.config.scenario.name == "roll" and env.unwrapped.env_params == EnvParams(2.0, 0.001, 10.0)
    env.reset(seed=0)
    for v in (2.0, 5.0, 7.5):
        _, reward, _, _, info = env.step(np.full(4, v, dtype=np.float32))
        expected = -(2.0 * math.radians(info["error_angle_deg"]) ** 2 + 0.001 * float(np.sum(info["voltage_V"] ** 2)))
        assert reward == pytest.approx(expected, rel=1e-12)
    with pytest.raises(ConfigError, match="env.effort_weight"):
        HoverEnv(SHORT, env={"effort_weight": -1.0})
    with pytest.raises(ConfigError, match="unknown key env.weight"):
        path.write_text("[env]\nweight = 1.0\n")
        HoverEnv(str(path))


def test_configuration_overrides_as_the_command_line_and_checked_like_a_file():
    assert HoverEnv(RunConfig(), scenario="roll-experiment").config.scenario == ScenarioParams.preset("roll-experiment")
    env = HoverEnv(initial_euler_deg=np.array([1, 2, 3]), overrides={"faults": {"sensor_delay_periods": 2}})
    assert env.config.scenario.initial_euler_deg == (1.0, 2.0, 3.0) and env.config.faults.sensor_delay_periods == 2
    with pytest.raises(ConfigError, match="unknown key plant.bogus"):
        HoverEnv(overrides={"plant": {"bogus": 1.0}})
    with pytest.raises(ConfigError, match="sensor.noise: expected a number"):
        HoverEnv(RunConfig(), overrides={"sensor": {"noise": "high"}})
    with pytest.raises(ConfigError, match="scenario.duration"):
        HoverEnv(duration=0.0011)


def test_both_envs_are_built_by_one_setup(monkeypatch):
    """HoverEnv and HoverVectorEnv take their shared keywords, declared once as the fields of
    EnvOptions (neither constructor repeats one: only config stays positional), to one place,
    EnvSetup.build: the same keywords, or the same EnvOptions, give the same configuration, weights,
    plant and spaces."""
    import inspect

    from hover_twin.env.setup import EnvSetup

    assert "config" in {f.name for f in dataclasses.fields(EnvOptions)}
    for cls, own in ((HoverEnv, ()), (HoverVectorEnv, ("num_envs", "record_env", "nthread"))):
        assert list(inspect.signature(cls.__init__).parameters) == ["self", *own[:1], "config", *own[1:], "env_options", "keywords"]
    calls = []
    real = EnvSetup.build.__func__

    def build(cls, options, **kwargs):
        calls.append((options, kwargs.get("num_envs", 1)))
        return real(cls, options, **kwargs)

    monkeypatch.setattr(EnvSetup, "build", classmethod(build))
    keywords = dict(
        scenario="roll", duration=0.5, initial_euler_deg=(1, 2, 3), overrides={"faults": {"sensor_delay_periods": 2}},
        action="virtual", env={"effort_weight": 0.01},
    )  # fmt: skip
    one, many = HoverEnv(**keywords), HoverVectorEnv(3, **keywords)
    options = EnvOptions(**keywords)
    assert calls == [(options, 1), (options, 3)]
    assert one.config == many.config and one.env_params == many.env_params and one.plant is many.plant
    assert one.config.scenario.name == "roll" and one.config.faults.sensor_delay_periods == 2 and one.env_params.effort_weight == 0.01
    assert one.env_setup.config == one.config and many.env_setup.lanes is many.lanes and many.lanes.num == 3
    assert (one.output, one.action_kind) == (many.output, many.action_kind)
    assert one.action_space == many.single_action_space and one.observation_space == many.single_observation_space
    given = HoverEnv(env_options=options)
    assert given.env_setup.options == options and given.config == one.config and given.env_params == one.env_params


def test_env_options_and_keywords_together():
    """The keywords given beside env_options replace its fields (config too, positional or not);
    gymnasium.make passes either through."""
    options = EnvOptions(config=RunConfig(), scenario="roll", action="virtual")
    env = HoverEnv(SHORT, env_options=options, action="voltage")
    assert env.env_setup.options == dataclasses.replace(options, config=SHORT, action="voltage")
    assert env.action_kind == "voltage" and env.config.scenario.name == "roll" and env.config.scenario.duration == SHORT.scenario.duration
    made = gymnasium.make("HoverTwin-v0", env_options=EnvOptions(config=SHORT, action="virtual")).unwrapped
    assert made.action_kind == "virtual" and made.config == SHORT
    many = HoverVectorEnv(2, env_options=options, duration=0.1, record_env=1)
    assert many.config.scenario.name == "roll" and many.config.scenario.duration == 0.1 and many.action_kind == "virtual"
    with pytest.raises(TypeError, match=r"^HoverEnv\(\) got an unexpected keyword argument 'scenaro'; expected one of config, scenario"):
        HoverEnv(scenaro="roll")
    with pytest.raises(TypeError, match=r"^HoverVectorEnv\(\) got an unexpected keyword argument 'nthreads'"):
        HoverVectorEnv(2, nthreads=1)
    with pytest.raises(TypeError, match=r"^env_options: expected an EnvOptions, got dict$"):
        HoverEnv(env_options={"scenario": "roll"})


def test_the_constructors_refuse_bad_keywords_in_their_own_words(tmp_path):
    with pytest.raises(ValueError, match=r"^action: expected one of voltage, virtual, got 'torque'$"):
        HoverEnv(action="torque")
    with pytest.raises(ValueError, match=r"^action: expected one of voltage, virtual, got 'torque'$"):
        HoverVectorEnv(2, action="torque")
    with pytest.raises(ValueError, match=r"^render_mode: this environment does not render \(record to Rerun with rrd=PATH\), got 'human'$"):
        HoverEnv(render_mode="human")
    with pytest.raises(ValueError, match=r"^render_mode: this environment does not render, got 'human'$"):
        HoverVectorEnv(2, render_mode="human")
    for bad in (0, True, 1.5):
        with pytest.raises(ValueError, match=rf"^num_envs: expected a whole number >= 1, got {bad!r}$"):
            HoverVectorEnv(bad)
    with pytest.raises(ValueError, match=r"^record_env: expected an environment index 0..1, got 2$"):
        HoverVectorEnv(2, rrd=tmp_path / "x.rrd", record_env=2)


def test_reset_options_set_the_initial_attitude():
    env = HoverEnv(SHORT)
    _, info = env.reset(seed=0, options={"initial_euler_deg": (0.0, 0.0, 0.0)})
    np.testing.assert_array_equal(info["quat_wxyz"], [1.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="unknown key"):
        env.reset(options={"yaw": 3.0})


def test_desired_quaternion_rate_is_the_derivative_of_the_reference():
    for name in ("pitch", "roll"):
        scenario = ScenarioParams.preset(name, frequency=2.0)
        t, h = np.linspace(0.0, 5.0, 101), 1e-6
        numeric = (desired_quat(scenario, t + h) - desired_quat(scenario, t - h)) / (2 * h)
        np.testing.assert_allclose(desired_quat_rate(scenario, t), numeric, atol=1e-8)
    assert not desired_quat_rate(ScenarioParams.preset("pitch-experiment", amplitude_deg=0.0), t).any()


# ---------------------------------------------------------------------------------------------
# the vector env


def test_make_vec_gives_the_compiled_vector_env_with_next_step_autoreset():
    envs = gymnasium.make_vec("HoverTwin-v0", num_envs=3, vectorization_mode="vector_entry_point", config=SHORT)
    assert isinstance(envs.unwrapped, HoverVectorEnv)
    assert envs.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    obs, infos = envs.reset(seed=10)
    assert obs.shape == (3, 12) and list(infos["seed"]) == [10, 11, 12]
    assert envs.action_space.shape == (3, 4) and obs in envs.observation_space


def test_vector_lanes_are_single_envs_through_desynchronised_autoresets():
    """Each lane's episodes are those of a HoverEnv seeded alike, bit for bit, after a controller fault
    desynchronises the lanes' period counters and autoresets start new episodes."""
    num, steps = 3, 70
    rng = np.random.default_rng(0)
    actions = rng.uniform(0.0, 12.0, (steps, num, 4))
    actions[4, 1, 2] = np.nan  # lane 1 faults at its 5th step
    envs = HoverVectorEnv(num, SHORT)
    obs, infos = envs.reset(seed=3)
    vec = [(obs, np.zeros(num), np.zeros(num, bool), np.zeros(num, bool), infos)]
    for t in range(steps):
        vec.append(envs.step(actions[t]))
    for lane in range(num):
        single = HoverEnv(SHORT)
        obs, info = single.reset(seed=3 + lane)
        expected = [(obs, 0.0, False, False, info)]
        restart = False
        for t in range(steps):
            if restart:  # NEXT_STEP: this step resets the lane and ignores its action
                obs, info = single.reset()
                expected.append((obs, 0.0, False, False, info))
                restart = False
                continue
            out = single.step(actions[t, lane])
            expected.append(out)
            restart = out[2] or out[3]
        for t, (got, want) in enumerate(zip(vec, expected)):
            np.testing.assert_array_equal(got[0][lane], want[0], err_msg=f"lane {lane} step {t}")
            assert (got[1][lane], got[2][lane], got[3][lane]) == tuple(want[1:4]), f"lane {lane} step {t}"
            np.testing.assert_array_equal(got[4]["quat_wxyz"][lane], want[4]["quat_wxyz"])
            assert got[4]["status"][lane] is want[4]["status"]
    terminated = np.array([v[2] for v in vec])
    assert terminated[5, 1] and terminated.sum() == 1  # the fault, then only truncations
    assert np.array([v[4]["time_s"] for v in vec[1:]]).std(axis=1).max() > 0  # the lanes' clocks differ


# ---------------------------------------------------------------------------------------------
# recording


def _scalars(path):
    """{entity: (rows, values)} of the per-period Scalars of a recording."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    out: dict[str, list] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        batch = chunk.to_record_batch()
        if chunk.is_static or "Scalars:scalars" not in batch.schema.names or "sim_time" not in batch.schema.names:
            continue
        out.setdefault(chunk.entity_path.lstrip("/"), []).append(batch)
    result = {}
    for entity, batches in out.items():
        times = np.concatenate([b.column("sim_time").cast(pa.int64()).to_numpy(zero_copy_only=False) for b in batches])
        values = pa.concat_arrays([b.column("Scalars:scalars") for b in batches])
        order = np.argsort(times, kind="stable")
        values = values.take(pa.array(order))
        result[entity] = (times[order], values.flatten().to_numpy(zero_copy_only=False).reshape(len(values), -1))
    return result


def _texts(path) -> list[str]:
    from rerun.chunk import RrdReader

    from hover_twin.recording import EVENTS

    texts = []
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.entity_path.lstrip("/") == EVENTS and not chunk.is_static:
            texts += [t[0] if isinstance(t, list) else t for t in chunk.to_record_batch().column("TextLog:text").to_pylist()]
    return texts


def check_reference_lines(scalars, config):
    """The bias and limit lines have a row at the ends of every send: how many sends a run takes
    depends on the wall clock (the sink's latency), so only their values are the run's."""
    times, values = scalars[VOLTAGE_REF]
    assert times[0] == 0 and times[-1] == round((config.n_periods - 1) * config.rates.control_dt * 1e9)
    np.testing.assert_array_equal(values, np.tile([config.actuator.bias_voltage, config.actuator.max_voltage], (len(times), 1)))


def test_an_episode_records_through_the_runs_sink_like_the_run(tmp_path):
    from hover_twin.recording import CONTROLLER_U, controller_entity, record_run

    # two chunks of rows and a part; events: a motor at V_max, a torque on and off, the exit status
    config = build_config(
        {
            "scenario": {"duration": 1.5},
            "actuator": {"max_voltage": 12.0},
            "disturbance": {"torque_body": [0.02, 0.0, 0.0], "torque_start": 0.5, "torque_end": 1.2},
        }
    )
    record_run(config, rrd=tmp_path / "run.rrd")
    env = HoverEnv(config, action="virtual", rrd=tmp_path / "env.rrd")
    drive(env, paper_virtual(config), seed=0)
    drive(env, paper_virtual(config), seed=0)  # a second episode goes to its own file
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.zeros(3))
    env.close()  # a third, unfinished: closed as interrupted
    assert sorted(p.name for p in tmp_path.iterdir()) == ["env-1.rrd", "env-2.rrd", "env.rrd", "run.rrd"]
    for name in ("env.rrd", "env-2.rrd"):
        done = subprocess.run(
            [str(RERUN_CLI), "rrd", "verify", str(tmp_path / name)], capture_output=True, text=True, timeout=120
        )
        assert done.returncode == 0, done.stderr
    assert _texts(tmp_path / "env.rrd") == _texts(tmp_path / "run.rrd") and len(_texts(tmp_path / "run.rrd")) == 4
    assert any(t.startswith("interrupted: the episode was left unfinished") for t in _texts(tmp_path / "env-2.rrd"))
    run, rec = _scalars(tmp_path / "run.rrd"), _scalars(tmp_path / "env.rrd")
    shared = set(run) - {controller_entity(p) for p in ("p", "eta", "e_f")}  # the env's controller has no filter states
    assert shared == set(rec) and len(shared) >= 8
    check_reference_lines(rec, config)
    for entity in shared - {VOLTAGE_REF}:
        np.testing.assert_array_equal(rec[entity][0], run[entity][0], err_msg=entity)
        np.testing.assert_array_equal(rec[entity][1], run[entity][1], err_msg=entity)
    assert len(rec[CONTROLLER_U][0]) == config.n_periods


def test_the_vector_env_records_its_chosen_environment_like_the_run(tmp_path):
    from hover_twin.recording import CONTROLLER_U, controller_entity, record_run

    config = build_config({"scenario": {"duration": 1.5}, "actuator": {"max_voltage": 12.0}})
    record_run(config, rrd=tmp_path / "run.rrd")
    envs = HoverVectorEnv(2, config, action="virtual", rrd=tmp_path / "env.rrd", record_env=1)
    policies = [paper_virtual(config), paper_virtual(config)]
    obs, _ = envs.reset(seed=[5, 0])  # environment 1 runs the run's seed
    while True:
        actions = np.stack([policy(o) for policy, o in zip(policies, obs)])
        obs, _, terminated, truncated, _ = envs.step(actions)
        if terminated[1] or truncated[1]:
            break
    envs.step(np.zeros((2, 3)))  # the autoreset begins the next episode: its own file
    envs.close()  # which ends as interrupted
    assert sorted(p.name for p in tmp_path.iterdir()) == ["env-1.rrd", "env.rrd", "run.rrd"]
    assert _texts(tmp_path / "env.rrd") == _texts(tmp_path / "run.rrd")
    assert any(t.startswith("interrupted: the episode was left unfinished") for t in _texts(tmp_path / "env-1.rrd"))
    run, rec = _scalars(tmp_path / "run.rrd"), _scalars(tmp_path / "env.rrd")
    shared = set(run) - {controller_entity(p) for p in ("p", "eta", "e_f")}
    assert shared == set(rec)
    check_reference_lines(rec, config)
    for entity in shared - {VOLTAGE_REF}:
        np.testing.assert_array_equal(rec[entity][1], run[entity][1], err_msg=entity)
    with pytest.raises(ValueError, match="record_env"):
        HoverVectorEnv(2, config, rrd=tmp_path / "x.rrd", record_env=2)


def test_a_recording_that_fails_is_raised_after_the_step_and_the_envs_go_on(tmp_path, monkeypatch):
    from hover_twin.files import WriteFailed
    from hover_twin.recording.sink import RecordingSink

    def full_disk(self, result):
        raise WriteFailed("--rrd", str(tmp_path / "env.rrd"), OSError(28, "No space left on device"))

    monkeypatch.setattr(RecordingSink, "finish", full_disk)
    config = build_config({"scenario": {"duration": 0.1}})
    envs = HoverVectorEnv(2, config, action="virtual", rrd=tmp_path / "env.rrd")
    envs.reset(seed=0)
    with pytest.raises(WriteFailed, match="No space left"):
        for _ in range(config.n_periods):
            envs.step(np.zeros((2, 3)))
    monkeypatch.undo()
    # the step that failed to record was complete: both episodes ended, the next step resets them
    obs, rewards, terminated, truncated, infos = envs.step(np.zeros((2, 3)))
    assert not terminated.any() and not truncated.any() and list(infos["_seed"]) == [True, True]
    for _ in range(5):
        envs.step(np.zeros((2, 3)))
    envs.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["env-1.rrd"]  # the failed one is not published

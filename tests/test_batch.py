"""The batched runner gives every run the arrays the single run gives it, bit for bit."""

import dataclasses
import math

import numpy as np
import pytest

from hover_twin.core.batch import BatchRun, group_key, run_batch
from hover_twin.metrics import compute
from hover_twin.params import RunConfig, ScenarioParams
from hover_twin.result import ExitStatus
from hover_twin.core.simulation import simulate


def _cfg(scenario="pitch", initial=10.0, duration=3.0, **parts):
    config = RunConfig(scenario=ScenarioParams.preset(scenario, initial_euler_deg=(initial,) * 3 if np.isscalar(initial) else initial, duration=duration))
    return dataclasses.replace(config, **parts) if parts else config


def assert_same(batched, single):
    assert batched.status is single.status, (batched.message, single.message)
    assert batched.message == single.message
    np.testing.assert_array_equal(batched.raw, single.raw)
    np.testing.assert_array_equal(batched.quat_des_wxyz, single.quat_des_wxyz)
    assert batched.controller_signals == single.controller_signals
    assert batched.events == single.events
    assert compute(batched) == compute(single)


def test_paper_family_bit_identical_to_single_runs():
    # the paper's family (diagonal 5..25 deg, both scenarios, 10 % noise), 4 s each, in one batch
    configs = [_cfg(s, a, 4.0) for s in ("pitch", "roll") for a in (5, 10, 15, 20, 25)]
    for b, c in zip(run_batch(configs), configs):
        assert_same(b, simulate(c))


def test_full_length_run_bit_identical():
    config = _cfg("roll", 25.0, 20.0)
    (b,) = run_batch([config])
    assert_same(b, simulate(config))


def test_mixed_structures_parameters_and_seeds():
    base = _cfg("pitch", 15.0, 2.0)
    p = base.plant
    configs = [
        base,
        dataclasses.replace(base, plant=dataclasses.replace(p, rotor_inertia=0.0)),  # no rotor joints
        dataclasses.replace(base, plant=dataclasses.replace(p, motor_time_constant=0.05)),  # actuator dynamics
        dataclasses.replace(base, plant=dataclasses.replace(p, rotor_reaction=True)),
        dataclasses.replace(base, plant=dataclasses.replace(p, thrust_coef=p.thrust_coef * 1.3, inertia=(0.06, 0.06, 0.11))),
        dataclasses.replace(base, sensor=dataclasses.replace(base.sensor, seed=7)),
        dataclasses.replace(base, sensor=dataclasses.replace(base.sensor, counts_per_rev=0, noise=0.0)),  # no tables
        dataclasses.replace(base, gains=dataclasses.replace(base.gains, filter_init="bumpless", k=(3.0, 1.0, 0.5))),
        dataclasses.replace(base, actuator=dataclasses.replace(base.actuator, max_voltage=10.0)),  # saturates
        dataclasses.replace(base, scenario=ScenarioParams.preset("roll-experiment", duration=2.0)),
        base.ideal(),
    ]
    assert len({group_key(c) for c in configs}) >= 4  # several batches
    for b, c in zip(run_batch(configs), configs):
        assert_same(b, simulate(c))


def test_models_differ_within_one_batch():
    base = _cfg("pitch", 20.0, 2.0)
    configs = [dataclasses.replace(base, plant=dataclasses.replace(base.plant, drag_coef=base.plant.drag_coef * f)) for f in (0.5, 1.0, 2.0)]
    run = BatchRun(configs)
    assert len({id(p.model) for p in run.plants}) == 3
    results = run.run()
    for b, c in zip(results, configs):
        assert_same(b, simulate(c))
    assert not np.array_equal(results[0].raw, results[2].raw)


def test_a_run_is_the_same_whatever_batch_it_is_in():
    configs = [_cfg("pitch", a, 2.0) for a in (5, 10, 15, 20)]
    together = run_batch(configs)
    alone = run_batch(configs[2:3])
    np.testing.assert_array_equal(together[2].raw, alone[0].raw)
    split = run_batch(configs, max_batch=3)
    for a, b in zip(together, split):
        np.testing.assert_array_equal(a.raw, b.raw)


def test_two_threads_in_the_batch_change_nothing():
    configs = [_cfg("roll", a, 2.0) for a in (5, 25)]
    for a, b in zip(run_batch(configs, nthread=1), run_batch(configs, nthread=2)):
        np.testing.assert_array_equal(a.raw, b.raw)


def test_faulted_runs_stop_with_their_status_while_the_others_go_on():
    base = _cfg("pitch", 10.0, 3.0)
    nonfinite = dataclasses.replace(base, estimates=dataclasses.replace(base.estimates, thrust_coef=1e-320))
    diverging = dataclasses.replace(
        base,
        estimates=dataclasses.replace(base.estimates, thrust_coef=1e-7, drag_coef=1e-7 / 14),
        actuator=dataclasses.replace(base.actuator, max_voltage=math.inf),
        plant=dataclasses.replace(base.plant, tilt_limit_deg=math.inf),
    )
    configs = [base, nonfinite, diverging, dataclasses.replace(base, sensor=dataclasses.replace(base.sensor, seed=3))]
    results = run_batch(configs)
    assert [r.status for r in results] == [
        ExitStatus.COMPLETED,
        ExitStatus.CONTROLLER_FAULT,
        ExitStatus.DIVERGED,
        ExitStatus.COMPLETED,
    ]
    assert results[1].n == 0 and 0 < results[2].n < base.n_periods
    for b, c in zip(results, configs):
        assert_same(b, simulate(c))


def test_views_without_copy_hold_the_same_numbers():
    configs = [_cfg("pitch", a, 1.0) for a in (5, 15)]
    a = BatchRun(configs).run(copy=False)
    b = run_batch(configs)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.raw, y.raw)
        assert compute(x) == compute(y)


def test_structures_must_not_mix_in_one_batch():
    base = _cfg("pitch", 10.0, 1.0)
    with pytest.raises(ValueError):
        BatchRun([base, dataclasses.replace(base, plant=dataclasses.replace(base.plant, rotor_inertia=0.0))])

"""The keyword-only, shape-checked calls of the compiled entry points (hover_twin.core.entry).

Each refuses a wrong shape, dtype, layout (not C-contiguous), a read-only output and a wrong
scalar with one ValueError naming the argument, before any compiled code runs; a call through it
gives the direct call's numbers bit for bit. The arrays are the drivers' own (ClosedLoop's,
BatchRun's, the replay's layouts of hover_twin.core.open_loop), with gusts and dropouts on so that
no input is empty.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_array_equal

from hover_twin.controllers import make_controller
from hover_twin.core import binding, entry, loop, open_loop
from hover_twin.core.batch import BatchRun
from hover_twin.core.mujoco_c import quiet_engine
from hover_twin.params import DisturbanceParams, FaultParams, RunConfig, ScenarioParams
from hover_twin.plant import cached_plant
from hover_twin.core.simulation import ClosedLoop, simulate


def noisy_config(duration: float = 0.5, **scenario) -> RunConfig:
    return RunConfig(
        scenario=ScenarioParams.preset("pitch", duration=duration, **scenario),
        disturbance=DisturbanceParams(gust_std=(0.01, 0.01, 0.005), torque_body=(0.0, 0.0, 0.02)),
        faults=FaultParams(sensor_delay_periods=2, encoder_dropout_probability=0.1, motor=2, motor_efficiency=0.8, motor_fault_time=0.2),
    )


# --- the arrays of each entry point (bound, called), fresh on every call --------------------------


def single_arrays(config: RunConfig | None = None, periods: int = 50):
    """A ClosedLoop, its bound arrays and a first chunk of ``periods`` (none: its inputs not drawn)."""
    config = config or noisy_config()
    cl = ClosedLoop(config, cached_plant(config.plant, config.rates), make_controller(config))
    ctl = cl.controller
    bound = dict(
        kind=ctl.kind, output=ctl.output, ctl_params=ctl.params, ctl_state=ctl.initial_state(), pointers=cl.pointers,
        sizes=cl.sizes, run_params=cl.run_params, run_state=cl.run_state, fault=cl.fault, work=cl.work,
    )  # fmt: skip
    if not periods:
        return cl, bound, None
    q_des, noise = cl.inputs.chunk(0, periods)
    gust, dropout = cl.inputs.plant_chunk(0, periods)
    call = dict(k0=0, q_des=q_des, noise=noise, gust_normals=gust, dropout=dropout, rows=cl.raw[:periods])
    return cl, bound, call


def batch_arrays():
    batch = BatchRun([noisy_config(), noisy_config(initial_euler_deg=(5.0, -5.0, 0.0))])
    bound = dict(
        kind=batch.kind, output=batch.output, ctl_params=batch.params, ctl_states=batch.states, pointers=batch.pointers,
        sizes=batch.sizes, run_params=batch.run_params, run_states=batch.run_states, q_des=batch.q_des, noise=batch.noise,
        gust_normals=batch.gust_normals, dropout=batch.dropout, rows=batch.raw, faults=batch.faults, work=batch.work,
    )  # fmt: skip
    call = dict(active=np.ones(batch.nsim, dtype=np.bool_), k0=0, k1=50, done=np.zeros(batch.nsim, dtype=np.int64))
    return batch, bound, call


WINDOWS, LENGTH, LANES = 3, 40, 2


def replay_arrays():
    config = RunConfig()
    plant = cached_plant(config.plant, config.rates)
    datas = [plant.new_data() for _ in range(LANES)]
    m = plant.model
    rng = np.random.default_rng(5)
    bound = dict(
        pointers=np.stack([open_loop.lane_pointers(plant, d) for d in datas]),
        sizes=binding.sizes(datas[0]),
        na=m.na,
        run_params=binding.run_params(config),
        run_state=np.zeros((LANES, loop.run_state_size(0))),
        starts=np.arange(WINDOWS, dtype=np.int64) * LENGTH,
        voltages=rng.uniform(5.0, 7.0, (WINDOWS * LENGTH, 4)),
        rows=np.zeros((WINDOWS, LENGTH, open_loop.ROW_WIDTH)),
        faults=np.zeros((WINDOWS, loop.N_FAULT)),
        done=np.zeros(WINDOWS, dtype=np.int64),
    )
    qpos0 = np.zeros((WINDOWS, m.nq))
    qpos0[:, plant.pivot_qpos : plant.pivot_qpos + 4] = [[1.0, 0.0, 0.0, 0.0], [0.99, 0.1, 0.0, 0.0], [0.99, 0.0, 0.1, 0.0]]
    qpos0[:, :4] /= np.linalg.norm(qpos0[:, :4], axis=1, keepdims=True)
    qvel0 = rng.normal(0.0, 0.1, (WINDOWS, m.nv))
    call = dict(qpos0=qpos0, qvel0=qvel0, act0=np.zeros((WINDOWS, max(m.na, 1))))
    return datas, bound, call


# --- bit identity ------------------------------------------------------------------------------------


@pytest.mark.parametrize("controller", ["paper", "lqr"])
def test_a_single_run_through_the_wrapper_is_the_direct_call_bit_for_bit(controller):
    from hover_twin.params import ControllerParams

    config = dataclasses.replace(noisy_config(1.5), controller=ControllerParams(controller))
    direct, bound, _ = single_arrays(config, 0)
    chunk = int(config.rates.control_hz)  # simulate's chunk
    with quiet_engine():
        for k0 in range(0, config.n_periods, chunk):
            k1 = min(k0 + chunk, config.n_periods)
            q_des, noise = direct.inputs.chunk(k0, k1)
            gust, dropout = direct.inputs.plant_chunk(k0, k1)
            m = loop.run_periods(
                bound["kind"], bound["output"], bound["ctl_params"], bound["ctl_state"], bound["pointers"], bound["sizes"],
                bound["run_params"], bound["run_state"], k0, q_des, noise, gust, dropout, direct.raw[k0:k1], bound["fault"],
                bound["work"],
            )  # fmt: skip
            assert m == k1 - k0
    wrapped = simulate(config)
    assert_array_equal(wrapped.raw, direct.raw)
    # and the wrapper called by hand, chunk by chunk, on a third MjData
    by_hand, bound, _ = single_arrays(config, 0)
    periods = entry.RunPeriods(**bound)
    with quiet_engine():
        for k0 in range(0, config.n_periods, chunk):
            k1 = min(k0 + chunk, config.n_periods)
            q_des, noise = by_hand.inputs.chunk(k0, k1)
            gust, dropout = by_hand.inputs.plant_chunk(k0, k1)
            assert periods(k0=k0, q_des=q_des, noise=noise, gust_normals=gust, dropout=dropout, rows=by_hand.raw[k0:k1]) == k1 - k0
    assert_array_equal(by_hand.raw, direct.raw)
    assert_array_equal(by_hand.run_state, direct.run_state)
    assert_array_equal(by_hand.data.qpos, direct.data.qpos)


def test_a_batch_through_the_wrapper_is_the_direct_call_bit_for_bit():
    direct, bound, call = batch_arrays()
    args = list(bound.values())
    done_direct = call["done"].copy()
    with quiet_engine():
        for k0 in range(0, direct.n, 100):
            loop.run_batch_periods(*args, call["active"], k0, min(k0 + 100, direct.n), done_direct)
    wrapped, bound, call = batch_arrays()
    periods = entry.BatchPeriods(**bound)
    with quiet_engine():
        for k0 in range(0, wrapped.n, 100):
            periods(active=call["active"], k0=k0, k1=min(k0 + 100, wrapped.n), done=call["done"])
    assert_array_equal(call["done"], done_direct)
    assert_array_equal(wrapped.raw, direct.raw)
    assert_array_equal(wrapped.run_states, direct.run_states)
    assert_array_equal(wrapped.states, direct.states)


def test_a_replay_through_the_wrapper_is_the_direct_call_bit_for_bit():
    _, bound, call = replay_arrays()
    b = bound
    with quiet_engine():
        open_loop.replay_windows(
            b["pointers"], b["sizes"], b["na"], b["run_params"], b["run_state"], b["starts"], call["qpos0"], call["qvel0"],
            call["act0"], b["voltages"], b["rows"], b["faults"], b["done"],
        )  # fmt: skip
    direct = {k: b[k].copy() for k in ("rows", "faults", "done")}
    _, bound, call = replay_arrays()
    with quiet_engine():
        entry.ReplayWindows(**bound)(**call)
    assert (bound["done"] == LENGTH).all()
    for k, v in direct.items():
        assert_array_equal(bound[k], v)


# --- refusals --------------------------------------------------------------------------------------

# per entry point: bound arguments, called arguments, and for each array the axes whose size is
# fixed by that argument itself or by one checked before it (growing one is refused naming it)
SPECS = {
    "single": (
        single_arrays,
        entry.RunPeriods,
        {
            "ctl_params": (), "ctl_state": (), "pointers": (0,), "sizes": (0,), "run_params": (0,), "run_state": (),
            "fault": (0,), "work": (),
            "q_des": (1,), "noise": (0, 1), "gust_normals": (0, 1), "dropout": (0,), "rows": (0, 1),
        },
    ),
    "batch": (
        batch_arrays,
        entry.BatchPeriods,
        {
            "ctl_params": (), "ctl_states": (0,), "pointers": (0, 1), "sizes": (0,), "run_params": (0, 1),
            "run_states": (0,), "q_des": (0, 2), "noise": (0, 1, 2), "gust_normals": (0, 1, 2), "dropout": (0, 1),
            "rows": (0, 1), "faults": (0, 1), "work": (0, 1),
            "active": (0,), "done": (0,),
        },
    ),
    "replay": (
        replay_arrays,
        entry.ReplayWindows,
        {
            "pointers": (1,), "sizes": (0,), "run_params": (0,), "run_state": (0,), "starts": (), "rows": (0, 2),
            "voltages": (1,), "faults": (0, 1), "done": (0,),
            "qpos0": (0, 1), "qvel0": (0, 1), "act0": (0, 1),
        },
    ),
}
OUTPUTS = {"ctl_state", "ctl_states", "run_state", "run_states", "fault", "faults", "work", "rows", "done"}
CASES = [(driver, name) for driver, (_, _, axes) in SPECS.items() for name in axes]


@functools.cache
def made(driver: str):
    """(owner of the MjData, bound, called): the owner is kept, so the pointers stay valid."""
    make, _, _ = SPECS[driver]
    return make()


def arrays(driver: str):
    return made(driver)[1:]


def attempt(driver: str, name: str, value):
    """Bind and call the entry point with ``name`` replaced by ``value`` (in a copy of every array)."""
    _, cls, _ = SPECS[driver]
    bound, call = arrays(driver)
    bound = {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in bound.items()}
    call = {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in call.items()}
    (bound if name in bound else call)[name] = value
    with quiet_engine():
        cls(**bound)(**call)


def refused(driver: str, name: str, value) -> str:
    with pytest.raises(ValueError) as info:
        attempt(driver, name, value)
    message = str(info.value)
    assert f": {name}: expected " in message, message
    return message


def original(driver: str, name: str) -> np.ndarray:
    bound, call = arrays(driver)
    return (bound if name in bound else call)[name]


WRONG_DTYPE = {np.dtype(np.float64): np.float32, np.dtype(np.int64): np.int32, np.dtype(np.bool_): np.float64, np.dtype(np.uintp): np.int64}


@settings(max_examples=60, deadline=None)
@given(case=st.sampled_from(CASES), data=st.data())
def test_a_wrong_shape_is_refused_naming_the_argument(case, data):
    driver, name = case
    a = original(driver, name)
    fixed = SPECS[driver][2][name]
    how = data.draw(st.sampled_from(["extra axis", "missing axis", *(["grown"] if fixed else [])]))
    if how == "extra axis":
        shape = (*a.shape, data.draw(st.integers(1, 3)))
    elif how == "missing axis":
        shape = a.shape[:-1]
    else:
        axis = data.draw(st.sampled_from(fixed))
        shape = tuple(n + data.draw(st.integers(1, 5)) if i == axis else n for i, n in enumerate(a.shape))
    message = refused(driver, name, np.zeros(shape, dtype=a.dtype))
    assert f"got {a.dtype} {shape}" in message, message


@pytest.mark.parametrize("driver, name", CASES)
def test_a_wrong_dtype_a_non_contiguous_or_a_read_only_array_is_refused_naming_the_argument(driver, name):
    a = original(driver, name)
    message = refused(driver, name, a.astype(WRONG_DTYPE[a.dtype]))
    assert str(a.dtype) in message and str(np.dtype(WRONG_DTYPE[a.dtype])) in message
    if a.size > 1:
        strided = np.repeat(a, 2, axis=-1)[..., ::2] if a.shape[-1] > 1 else np.repeat(a, 2, axis=0)[::2]
        assert strided.shape == a.shape and not strided.flags.c_contiguous
        assert "not C-contiguous" in refused(driver, name, strided)
    fortran = np.asfortranarray(a)
    if not fortran.flags.c_contiguous:
        refused(driver, name, fortran)
    if name in OUTPUTS:
        frozen = a.copy()
        frozen.flags.writeable = False
        assert "read-only" in refused(driver, name, frozen)
    refused(driver, name, a.tolist())


@pytest.mark.parametrize(
    "driver, name, value",
    [
        ("single", "k0", -1), ("single", "k0", 1.0), ("single", "kind", True), ("single", "output", 2),
        ("batch", "k0", -1), ("batch", "k1", 10_000), ("batch", "output", -1),
        ("replay", "na", -1), ("replay", "starts", np.array([0, 40, 90], dtype=np.int64)),
    ],
)  # fmt: skip
def test_a_wrong_scalar_or_range_is_refused_naming_it(driver, name, value):
    refused(driver, name, value)


def test_the_relations_between_arguments_are_checked():
    """The rows of a chunk's inputs agree with q_des; the run state holds the delay line; a batch
    has one number of physics steps per period."""
    bound, call = arrays("single")
    assert "(50, 4)" in refused("single", "noise", np.ones((49, 4)))
    assert "(100, 3) or (0, 3)" in refused("single", "gust_normals", np.zeros((99, 3)))
    assert "at least" in refused("single", "run_state", np.zeros(loop.run_state_size(1)))
    rows = call["rows"]
    assert f"(50, {rows.shape[1]})" in refused("single", "rows", np.zeros((50, rows.shape[1] + 1)))
    bound, _ = arrays("batch")
    mixed = bound["run_params"].copy()
    mixed[1, loop.R_SUBSTEPS] = 4.0
    assert "physics steps" in refused("batch", "run_params", mixed)
    n = bound["q_des"].shape[1]
    assert f"at least {entry.MIN_COLUMNS} columns" in refused("batch", "rows", np.zeros((2, n, entry.MIN_COLUMNS - 1)))
    bound, _ = arrays("replay")
    assert "sizes" in refused("replay", "sizes", np.array([3, 3, 4, 1, 1], dtype=np.int64))

"""The compiled core (hover_twin.core): the paper's law against a plain-Python transcription, faults
alike in single runs and batches, bit-identity across batch sizes, threads and processes."""

import dataclasses
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from hover_twin.controllers import make_controller
from hover_twin.controllers import lqr as lqr_module
from hover_twin.controllers import paper as paper_module
from hover_twin.controllers.paper import PaperController
from hover_twin.core.batch import BatchRun, group_key, run_batch
from hover_twin.metrics import compute
from hover_twin.params import ControllerParams, RunConfig, ScenarioParams
from hover_twin.result import N_STATE_COLS, ExitStatus
from hover_twin.plant import cached_plant
from hover_twin.core.simulation import ClosedLoop, simulate

ROOT = Path(__file__).resolve().parent.parent


def _with(config, **parts):
    return dataclasses.replace(config, **{k: dataclasses.replace(getattr(config, k), **v) for k, v in parts.items()})


def _cfg(controller="paper", scenario="pitch", duration=3.0, **overrides):
    config = RunConfig(scenario=ScenarioParams.preset(scenario, duration=duration), controller=ControllerParams(name=controller))
    return _with(config, **overrides) if overrides else config


def assert_same(a, b):
    """Status, message, rows (bit for bit), reference, events and metrics."""
    assert a.status is b.status, (a.message, b.message)
    assert a.message == b.message
    assert a.n == b.n
    np.testing.assert_array_equal(a.raw, b.raw)
    np.testing.assert_array_equal(a.quat_des_wxyz, b.quat_des_wxyz)
    assert a.controller_signals == b.controller_signals
    assert a.events == b.events
    assert compute(a) == compute(b)


# --- the paper's law, written out once more -------------------------------------------------


def _qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


class PlainPaperLaw:
    """Eqs. (17)-(19), (30)-(31) in plain Python, independent of hover_twin's controller code:
    e = q_d^-1 (x) q; per axis the filter d/dt [p, eta] = A [p, eta] + b e_v by exact ZOH
    (scipy's expm of the augmented matrix); e_f = p - 2(k + alpha) e_v from the state before the
    update; u = B_hat^-1 k e_f; zero initial filter state."""

    signal_names = ("u1", "u2", "u3") + PaperController.internal_names

    def __init__(self, config: RunConfig):
        g, est, dt = config.gains, config.estimates, config.rates.control_dt
        kv2 = est.voltage_const**2
        b_hat = (est.thrust_coef * est.arm_length * kv2,) * 2 + (est.drag_coef * kv2,)  # eq. (31)
        self.law_gain = [k / bh for k, bh in zip(g.k, b_hat)]
        self.error_gain = [2.0 * (k + a) for k, a in zip(g.k, g.alpha)]
        self.ad, self.bd = [], []
        for k, a in zip(g.k, g.alpha):
            aug = np.zeros((3, 3))
            aug[:2, :2] = [[-(k + 2 * a), -1.0], [1.0, -a]]  # (17), (18)
            aug[:2, 2] = [2 * (k + a) ** 2 + 1.0, -2 * (k + a)]
            phi = scipy.linalg.expm(aug * dt)
            self.ad.append(phi[:2, :2].tolist())
            self.bd.append(phi[:2, 2].tolist())
        self.reset()

    def reset(self):
        self.p = [0.0, 0.0, 0.0]
        self.eta = [0.0, 0.0, 0.0]

    def control(self, q_meas, q_des):
        w, x, y, z = q_des
        e = _qmul((w, -x, -y, -z), tuple(q_meas))  # q_d^-1 (x) q (unit q_d)
        ev = e[1:]
        p, eta = self.p, self.eta
        ef = [p[i] - self.error_gain[i] * ev[i] for i in range(3)]  # (19), before the update
        u = [self.law_gain[i] * ef[i] for i in range(3)]  # (30)
        self.p = [self.ad[i][0][0] * p[i] + self.ad[i][0][1] * eta[i] + self.bd[i][0] * ev[i] for i in range(3)]
        self.eta = [self.ad[i][1][0] * p[i] + self.ad[i][1][1] * eta[i] + self.bd[i][1] * ev[i] for i in range(3)]
        return (*u, *ev, e[0], *p, *eta, *ef)


@pytest.mark.parametrize(
    "config",
    [
        RunConfig(scenario=ScenarioParams(duration=5.0)),
        RunConfig(scenario=ScenarioParams.preset("roll-experiment", duration=5.0)).ideal(),
    ],
    ids=["default", "roll-experiment-ideal"],
)
def test_compiled_paper_law_equals_a_plain_python_transcription(config):
    # measured (default, 5 s): max |difference| 1.1e-12 over all columns, 7.2e-13 of each column's
    # largest value; the rows differ from row 1 on, in the last bits of expm (ZOH entries differ by
    # 1e-16). A sign flip of u, e_f after the update, e = q (x) q_d^-1 or forward-Euler filters
    # instead of ZOH each break this comparison (checked by hand).
    compiled = simulate(config)
    python = simulate(config, controller=PlainPaperLaw(config))
    assert compiled.status is python.status is ExitStatus.COMPLETED
    assert python.controller_signals == compiled.controller_signals
    assert python.n == compiled.n == config.n_periods
    scale = np.abs(compiled.raw).max(axis=0)
    diff = np.abs(python.raw - compiled.raw)
    allowed = 1e-9 * np.abs(compiled.raw) + 1e-10 * scale  # rtol 1e-9, and 1e-10 of the column near its zeros
    worst = np.unravel_index(np.argmax(diff - allowed), diff.shape)
    assert np.all(diff <= allowed), f"row {worst[0]} column {worst[1]}: {diff[worst]:.3e} > {allowed[worst]:.3e}"
    # row 0: zero filter state, so the ZOH does not enter yet: state, measurement, voltages agree to the bit
    np.testing.assert_array_equal(python.raw[0, :N_STATE_COLS], compiled.raw[0, :N_STATE_COLS])


# --- faults: the same status, message and rows alone and in a batch --------------------------


assert paper_module.P_GAIN == lqr_module.P_K == 0


def _set_nan_gain(data, params):
    params[0] = math.nan  # paper: B_hat^-1 k of axis 1 (P_GAIN); LQR: K[rotor 1, yaw] (P_K)


def _set_nan_rate(data, params):
    data.qvel[0] = math.nan  # a NaN state inside MuJoCo: it warns and resets


def _spin_up(data, params):
    data.qvel[:3] = 60.0  # |omega_B| = 103.9 rad/s


def _break_norm(data, params):
    data.qpos[0:4] *= 1.01


INJECTIONS = {
    "controller-fault": (_set_nan_gain, ExitStatus.CONTROLLER_FAULT, "non-finite"),
    "physics-warning": (_set_nan_rate, ExitStatus.PHYSICS_FAULT, "MuJoCo warning"),
    "diverged": (_spin_up, ExitStatus.DIVERGED, "exceeds 50 rad/s"),
    "unit-norm": (_break_norm, ExitStatus.PHYSICS_FAULT, "off unit norm"),
}


def _single_injected(config, inject, after_chunks):
    """simulate(config) with ``inject(data, controller params)`` before period 0 (after_chunks = 0)
    or at the end of chunk ``after_chunks`` (one second each)."""
    plant = cached_plant(config.plant, config.rates)
    ctl = make_controller(config)
    seen = []

    def observer(chunk, k0, k1):
        seen.append(k1)
        if len(seen) == after_chunks:
            inject(loop.data, ctl.params)

    loop = ClosedLoop(config, plant, ctl, on_chunk=observer)
    if after_chunks == 0:
        inject(loop.data, ctl.params)
    return loop.run()


def _batch_injected(configs, victim, inject, after_chunks, nthread=0):
    """The same through BatchRun, on run ``victim`` only."""
    batch = BatchRun(configs, nthread=nthread)
    chunks = []

    def progress(periods):
        chunks.append(periods)
        if len(chunks) == after_chunks:
            inject(batch.data[victim], batch.params[victim])

    if after_chunks == 0:
        inject(batch.data[victim], batch.params[victim])
    return batch.run(progress)


def _three(controller):
    """Three runs of one group: the middle one is the victim."""
    base = _cfg(controller, "pitch", 3.0)
    return [base, _with(base, sensor=dict(seed=4)), _cfg(controller, "roll", 3.0)]


@pytest.mark.parametrize("after_chunks", [0, 1], ids=["before-the-run", "after-1-s"])
@pytest.mark.parametrize("kind", sorted(INJECTIONS))
@pytest.mark.parametrize("controller", ["paper", "lqr"])
def test_injected_fault_is_the_same_alone_and_in_a_batch(controller, kind, after_chunks):
    inject, status, text = INJECTIONS[kind]
    configs = _three(controller)
    victim = 1
    alone = _single_injected(configs[victim], inject, after_chunks)
    batched = _batch_injected(configs, victim, inject, after_chunks, nthread=2)
    assert alone.status is status, alone.message
    assert text in alone.message
    start = 500 * after_chunks
    # the check at the start of a period catches a bad state before the row; a NaN rate gets
    # through it (NaN > 50 is false) and MuJoCo warns inside the period, so that row stands
    assert alone.n == start + (1 if kind == "physics-warning" else 0)
    assert_same(batched[victim], alone)
    if start:  # the rows before the fault are the clean run's
        np.testing.assert_array_equal(alone.raw[:start], simulate(configs[victim]).raw[:start])
    for i in (0, 2):  # the other runs of the batch do not notice
        assert batched[i].status is ExitStatus.COMPLETED
        assert_same(batched[i], simulate(configs[i]))


def _ideal_from_rest(controller, **overrides):
    scenario = ScenarioParams.preset("custom", track_axis="pitch", initial_euler_deg=(0.0, 0.0, 0.0), duration=2.0)
    config = dataclasses.replace(RunConfig(controller=ControllerParams(name=controller)).ideal(), scenario=scenario)
    return _with(config, **overrides)


INF = math.inf
# faults from parameters alone (what a sweep can run into): status, text, rows (measured)
CF, PF, DV = ExitStatus.CONTROLLER_FAULT, ExitStatus.PHYSICS_FAULT, ExitStatus.DIVERGED
LQR_Q = RunConfig().lqr.q_diag


def _lqr_q(factor):
    return dict(q_diag=tuple(factor * q for q in LQR_Q))


# faults from parameters alone (what a sweep can run into): config, status, text, rows (measured)
PARAMETER_FAULTS = {
    # B_hat ~ 1e-318: B_hat^-1 k overflows to inf, so u = -inf at once
    "paper-non-finite": (_cfg("paper", estimates=dict(thrust_coef=1e-320)), CF, "non-finite", 0),
    # ideal (V_max = inf), from rest on the sine: u = 0 at t = 0, then u2 = 4.6e9 V^2 at the first error
    "paper-out-of-range": (_ideal_from_rest("paper", estimates=dict(thrust_coef=3e-16)), CF, "out-of-range", 1),
    "paper-physics-warning": (_cfg("paper", estimates=dict(thrust_coef=1e-10), actuator=dict(max_voltage=INF)), PF, "QACC", 1),
    "paper-diverged": (
        _cfg("paper", estimates=dict(thrust_coef=1e-7, drag_coef=1e-7 / 14), actuator=dict(max_voltage=INF), plant=dict(tilt_limit_deg=INF)),
        DV, "omega_B", 53,
    ),  # fmt: skip
    "lqr-out-of-range": (_cfg("lqr", lqr=_lqr_q(1e9), actuator=dict(max_voltage=INF)), CF, "out-of-range", 0),
    "lqr-physics-warning": (_cfg("lqr", lqr=_lqr_q(1e6), actuator=dict(max_voltage=INF)), PF, "QACC", 1),
    "lqr-diverged": (_ideal_from_rest("lqr", lqr=_lqr_q(1e3)), DV, "omega_B", 56),
}


@pytest.mark.parametrize("name", sorted(PARAMETER_FAULTS))
def test_fault_from_parameters_is_the_same_alone_and_in_a_batch(name):
    config, status, text, rows = PARAMETER_FAULTS[name]
    alone = simulate(config)
    assert alone.status is status, alone.message
    assert text in alone.message
    assert alone.n == rows
    assert np.isfinite(alone.raw).all()
    (single_batch,) = run_batch([config])
    assert_same(single_batch, alone)
    # between two runs of the same group with sane estimates, weights and V_max, which go on
    # (not V_max = inf for the LQR: its noise-driven chatter reaches 700 V and diverges in 0.07 s)
    default = RunConfig()
    clean = dataclasses.replace(config, estimates=default.estimates, lqr=default.lqr, actuator=default.actuator)
    neighbours = [clean, _with(clean, sensor=dict(seed=9))]
    assert {group_key(c) for c in neighbours} == {group_key(config)}
    results = run_batch([neighbours[0], config, neighbours[1]], nthread=2)
    assert_same(results[1], alone)
    for r, c in zip((results[0], results[2]), neighbours):
        assert r.status is ExitStatus.COMPLETED, r.message
        assert_same(r, simulate(c))


def test_two_faults_and_two_clean_runs_in_one_batch_at_different_periods():
    """Different kinds in one batch: each run stops at its own period, the others go on."""
    configs = [_cfg("paper", "pitch", 3.0, sensor=dict(seed=s)) for s in range(4)]
    batch = BatchRun(configs, nthread=2)
    done = []

    def progress(periods):
        done.append(periods)
        if len(done) == 1:
            _spin_up(batch.data[2], batch.params[2])
        if len(done) == 2:
            _set_nan_gain(batch.data[3], batch.params[3])

    _break_norm(batch.data[0], batch.params[0])
    results = batch.run(progress)
    assert [r.status for r in results] == [PF, ExitStatus.COMPLETED, DV, CF]
    assert [r.n for r in results] == [0, 1500, 500, 1000]
    assert_same(results[0], _single_injected(configs[0], _break_norm, 0))
    assert_same(results[1], simulate(configs[1]))
    assert_same(results[2], _single_injected(configs[2], _spin_up, 1))
    assert_same(results[3], _single_injected(configs[3], _set_nan_gain, 2))


# --- bit-identity: batch sizes, threads, processes --------------------------------------------


def _family(controller):
    """Six 4-s runs of one group: both tracked axes, three starts, two seeds."""
    return [
        RunConfig(
            scenario=ScenarioParams.preset(s, initial_euler_deg=(a,) * 3, duration=4.0),
            controller=ControllerParams(name=controller),
            sensor=dataclasses.replace(RunConfig().sensor, seed=seed),
        )
        for s, a, seed in [
            ("pitch", 5.0, 0), ("pitch", 15.0, 1), ("pitch", 25.0, 0), ("roll", 5.0, 2), ("roll", 15.0, 0), ("roll", 25.0, 3),
        ]  # fmt: skip
    ]


@pytest.mark.parametrize("controller", ["paper", "lqr"])
def test_bit_identical_across_batch_sizes_and_thread_counts(controller):
    configs = _family(controller)
    singles = [simulate(c) for c in configs]
    for kwargs in (dict(nthread=1), dict(nthread=2), dict(nthread=2, max_batch=4), dict(nthread=1, max_batch=1)):
        for b, s in zip(run_batch(configs, **kwargs), singles):
            assert_same(b, s)
    # another run alone in a batch of one, and in a batch of another order
    (alone,) = run_batch(configs[3:4], nthread=2)
    assert_same(alone, singles[3])
    for b, s in zip(run_batch(configs[::-1], nthread=2), singles[::-1]):
        assert_same(b, s)


SUBPROCESS = textwrap.dedent(
    """
    import dataclasses, sys
    import numpy as np
    from hover_twin.core.batch import run_batch
    from hover_twin.params import ControllerParams, RunConfig, ScenarioParams
    from hover_twin.core.simulation import simulate

    out = sys.argv[1]
    for name in ("paper", "lqr"):
        config = RunConfig(scenario=ScenarioParams.preset("roll", initial_euler_deg=(20.0,) * 3, duration=4.0),
                           controller=ControllerParams(name=name))
        np.save(f"{out}/{name}-single.npy", simulate(config).raw)
        np.save(f"{out}/{name}-batch.npy", run_batch([config] * 3, nthread=1)[1].raw)
    """
)


def test_bit_identical_in_another_process(tmp_path):
    subprocess.run([sys.executable, "-c", SUBPROCESS, str(tmp_path)], cwd=ROOT, check=True, timeout=120)
    scenario = ScenarioParams.preset("roll", initial_euler_deg=(20.0,) * 3, duration=4.0)
    for name in ("paper", "lqr"):
        config = RunConfig(scenario=scenario, controller=ControllerParams(name=name))
        here = simulate(config).raw
        assert here.shape == (2000, N_STATE_COLS + len(make_controller(config).signal_names))
        np.testing.assert_array_equal(np.load(tmp_path / f"{name}-single.npy"), here)
        np.testing.assert_array_equal(np.load(tmp_path / f"{name}-batch.npy"), here)
        (batched,) = run_batch([config], nthread=2)
        np.testing.assert_array_equal(batched.raw, here)


# --- Quanser's LQR in sweeps --------------------------------------------------------------------


def test_lqr_sweep_rows_equal_single_runs():
    base = _cfg("lqr", "pitch", 4.0)
    configs = [
        base,
        _cfg("lqr", "roll", 4.0),
        _cfg("lqr", "pitch-experiment", 4.0),
        _cfg("lqr", "roll-experiment", 4.0, lqr=dict(bias_voltage=12.0)),
        _with(base, lqr=dict(bias_voltage=12.0)),  # the default is 2 V
        _with(base, lqr=dict(_lqr_q(10.0), r_diag=(0.01, 0.02, 0.005, 0.03))),
        _with(base, lqr=dict(filter_cutoff_hz=10.0, filter_damping=0.9)),
        _with(base, sensor=dict(seed=11)),
        _with(base, actuator=dict(max_voltage=16.0)),
        _with(base, plant=dict(thrust_coef=base.plant.thrust_coef * 0.8, motor_time_constant=0.02)),  # its own group
        _with(base, plant=dict(rotor_inertia=0.0)),  # another group
        _with(base, lqr=_lqr_q(1e6), actuator=dict(max_voltage=INF)),  # a physics fault
    ]
    assert len({group_key(c) for c in configs}) >= 3
    results = run_batch(configs, nthread=2, max_batch=5)
    assert results[-1].status is ExitStatus.PHYSICS_FAULT
    assert sum(r.status is ExitStatus.COMPLETED for r in results) == len(configs) - 1
    for b, c in zip(results, configs):
        assert b.controller_signals[3:] == ("yaw_meas_rad", "pitch_meas_rad", "roll_meas_rad",
                                            "yaw_rate_est_rad_s", "pitch_rate_est_rad_s", "roll_rate_est_rad_s",
                                            "yaw_des_rad", "pitch_des_rad", "roll_des_rad")  # fmt: skip
        assert_same(b, simulate(c))
    # the runs differ: a sweep over LQR parameters is not one run repeated
    assert not np.array_equal(results[0].raw, results[4].raw)
    assert not np.array_equal(results[0].raw, results[5].raw)

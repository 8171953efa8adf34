"""The closed-loop fit of a rig's log: the twin runs the rig's controller on the log's references,
and the plant keys are fitted to the rig's encoder angles (simulation error, Levenberg-Marquardt).

For a real rig this is the fit that holds. A rig sits in a stiction band much of the time, so the
open-loop replay of its voltages from a fitted start state (:mod:`.fitting`) sticks or slips on a
hair of the start numbers, and that fit does not converge; in closed loop the controller keeps the
twin near the rig. What is fitted is what a user wants of the twin: the rig's angles under its own
controller. The cost is still rough on the scale of an encoder count (the controller feeds back
quantised angles), so the Jacobian is a slope through five points per key at steps of
:data:`STEPS` of its scale, and the steps are chosen by trying several at once
(:func:`levenberg_marquardt`).

Residual: the twin's true angles (the encoders' expected reading: their rounding has zero mean)
minus the rig's encoder angles, per axis and period (yaw wrapped), over the log from its first
attitude at rest; a run that faults gets :data:`FAULTED_RESIDUAL_DEG` from there. The encoder
quantisation is the only measurement noise (a real log has no noise model); what is left is model
error, correlated over time, so the intervals are cluster-robust: the residual's scores summed over
blocks of :data:`CLUSTER_S` (sandwich, times W / (W - 1)), the larger of that and the classic
s^2 (J^T J)^-1, and the fit's resolution on the rough cost added, with t(0.975, W - 1).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.stats import t as student_t

from .. import quat
from ..compare.comparison import replay_config
from ..logs import FlightLog, LogError
from ..params import ParameterError, PlantParams, RunConfig
from ..plant import DEFAULT_MODEL, Plant, cached_plant
from ..core.simulation import simulate
from .fitting import FitError, _inverse, errors_of
from .plant_fit import PlantFit
from .parameters import Parameterization
from .blas import single_threaded_blas

# finite-difference steps, in units of each key's scale (its factor): a coarse stage that does not feel the
# encoder counts' roughness, then a fine one (also the intervals' Jacobian)
STEPS = (0.3, 0.1)
STEP = STEPS[-1]
CLUSTER_S = 1.0  # blocks of the residual taken as independent for the intervals (a stiction phase lasts about that long)
MAX_ITERATIONS = 25  # each: one batch for the Jacobian (one run per key), one batch of trial steps
LINE = (0.5, 2.0, 4.0)  # multiples of the undamped step, also tried
DAMPING = (1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0)  # Levenberg-Marquardt's lambda, times diag(J^T J): the trial steps of an iteration
TOLERANCE = 1e-6  # stop when the best trial lowers the cost by less than this fraction
LEVEL = 0.95
FAULTED_RESIDUAL_DEG = 90.0
# first guesses (factors of the key's scale) where the base plant has 0: a rig has some friction and lag,
# and the least-squares steps start from inside the stiction band's influence (measured on Quanser's sample log)
START = {
    "joint_friction": 3.0, "joint_damping": 1.0, "motor_time_constant": 2.5, "thrust_linear_V": 0.2, "thrust_deadzone_V": 0.6,
    "joint_breakaway": 1.0, "motor_slew_V_s": 2.0,
}  # fmt: skip


@dataclass
class ClosedLoopFit(PlantFit):
    """A closed-loop fit: the rig's controller on the log's references, one run from the log's first attitude."""

    parameterization: Parameterization
    plant: PlantParams
    estimate: np.ndarray
    std_error: np.ndarray
    std_classic: np.ndarray
    std_cluster: np.ndarray
    half_width: np.ndarray
    correlation: np.ndarray
    rms_deg: float
    rms_axis_deg: np.ndarray
    rms_base_deg: float
    rms_base_axis_deg: np.ndarray
    fit_s: float  # the part of the log fitted, from its start
    replayed: np.ndarray  # (n, 3) the twin's angles with the fitted plant, deg (read it with replayed_deg())
    evaluations: int  # closed-loop runs
    wall_time_s: float
    message: str
    method: str = "closed-loop"
    dof: int = 1  # of the intervals' t-quantile: blocks - 1

    @property
    def replay_periods(self) -> tuple[int, int]:
        return 0, self.replayed.shape[0]

    @property
    def replay_starts(self) -> np.ndarray:
        return np.zeros(1, dtype=np.int64)

    def replayed_deg(self) -> np.ndarray:
        return self.replayed.copy()


class ClosedLoopProblem:
    """Residuals of plant factor vectors, run as one batch of closed loops."""

    def __init__(
        self,
        log: FlightLog,
        config: RunConfig,
        parameterization: Parameterization,
        fit_s: float,
        fitted: np.ndarray | None = None,
        model_path=DEFAULT_MODEL,
    ):
        self.log = log
        self.p = parameterization
        self.model_path = model_path  # the MJCF model every run of the fit compiles
        self.config = replay_config(config, log)
        periods = config.rates.periods(min(fit_s, log.n * log.dt))
        if fitted is not None:  # the periods whose residuals count: the replay runs to the last of them
            fitted = np.asarray(fitted, dtype=bool)[:periods]
            periods = int(np.flatnonzero(fitted)[-1]) + 1 if fitted.any() else 0
        if periods < 2:
            raise LogError(f"{log.path.name}: nothing to fit before {fit_s:g} s")
        # 1 where a period's residual counts, 0 where it is held out (the replay still runs through it)
        self.weight = np.ones(periods) if fitted is None else fitted[:periods].astype(float)
        scenario = dataclasses.replace(self.config.scenario, duration=periods * config.rates.control_dt)
        self.config = dataclasses.replace(self.config, scenario=scenario)
        self.periods = periods
        self.measured = np.ascontiguousarray(log.angles_deg[:periods])
        self.evaluations = 0
        self._cache: dict[bytes, np.ndarray] = {}

    def plant_of(self, config: RunConfig) -> Plant:
        return cached_plant(config.plant, config.rates, self.model_path)

    def replay(self, plant: PlantParams):
        config = dataclasses.replace(self.config, plant=plant)
        return simulate(config, plant=self.plant_of(config))

    def residuals(self, xs: list[np.ndarray]) -> list[np.ndarray]:
        from ..core.batch import run_batch

        todo = [x for x in xs if x.tobytes() not in self._cache]
        configs, slots = [], []
        for x in todo:
            try:
                configs.append(dataclasses.replace(self.config, plant=self.p.plant(x)))
                slots.append(x)
            except ParameterError:  # not a physical plant: least_squares steps back from a non-finite cost
                self._cache[x.tobytes()] = np.full(self.periods * 3, np.inf)
        if configs:
            self.evaluations += len(configs)
            for x, result in zip(slots, run_batch(configs, plants=[self.plant_of(c) for c in configs])):
                self._cache[x.tobytes()] = self._residual(result.euler_deg)
        return [self._cache[x.tobytes()] for x in xs]

    def _residual(self, twin_deg: np.ndarray) -> np.ndarray:
        r = np.full((self.periods, 3), FAULTED_RESIDUAL_DEG)
        n = min(twin_deg.shape[0], self.periods)
        d = twin_deg[:n] - self.measured[:n]
        d[:, 2] = np.degrees(quat.wrap_angle(np.radians(d[:, 2])))
        r[:n] = d
        return (r * self.weight[:, None]).ravel()

    def fun(self, x: np.ndarray) -> np.ndarray:
        return self.residuals([np.asarray(x, dtype=float)])[0]

    def jacobian(self, x: np.ndarray, lo: np.ndarray, hi: np.ndarray, h: float = STEP) -> np.ndarray:
        """Slopes by least squares over steps of -2h, -h, h, 2h per key (one-sided at a bound), all runs in
        one batch: a slope through five points averages out the encoder counts' roughness that a single
        difference picks up."""
        x = np.asarray(x, dtype=float)
        offsets = np.array([-2.0, -1.0, 1.0, 2.0]) * h
        points, used = [], []
        for i in range(x.size):
            d = offsets if x[i] - 2 * h >= lo[i] and x[i] + 2 * h <= hi[i] else (np.abs(offsets) if x[i] - 2 * h < lo[i] else -np.abs(offsets))
            used.append(d)
            points += [x + np.eye(x.size)[i] * di for di in d]
        f0, *fs = self.residuals([x, *points])
        cols, self.resolution = [], np.zeros(x.size)
        for i, d in enumerate(used):
            block = np.stack([fs[4 * i + j] - f0 for j in range(4)])  # (4, m)
            slope = d @ block / float(d @ d)  # through the origin (f0) and the four points
            cols.append(slope)
            # what the straight line leaves: the closed loop's roughness on this key, as a change of the key
            misfit = np.sqrt(np.mean((block - np.outer(d, slope)) ** 2, axis=0)).sum() / max(np.abs(slope).sum(), 1e-300)
            self.resolution[i] = misfit
        return np.column_stack(cols)


def levenberg_marquardt(
    problem: "ClosedLoopProblem", x0: np.ndarray, lo: np.ndarray, hi: np.ndarray, h: float, max_iterations: int = MAX_ITERATIONS
) -> tuple[np.ndarray, int, str]:
    """Levenberg-Marquardt whose trial steps (one per damping of :data:`DAMPING`, and the undamped
    one halved) run as one batch and the best is taken: the closed loop's cost is rough on the
    scale of an encoder count, where a trust region that trusts one prediction shrinks to nothing
    (scipy's least_squares stopped half-way along a slope it had measured)."""
    x = np.asarray(x0, dtype=float)
    f = problem.fun(x)
    cost = float(f @ f)
    for iteration in range(1, max_iterations + 1):
        jac = problem.jacobian(x, lo, hi, h)
        if not np.isfinite(jac).all():  # a step of the slopes left the physical plants: no direction to trust
            return x, iteration, "a slope's steps left the physical range"
        a, g = jac.T @ jac, jac.T @ f
        scale = np.diag(a).copy()
        scale[scale <= 0] = max(float(scale.max()), 1.0) * 1e-12
        trials = []
        for lam in DAMPING:
            step = np.linalg.solve(a + lam * np.diag(scale), -g)
            trials.append(np.clip(x + step, lo, hi))
        gauss_newton = trials[0] - x
        trials += [np.clip(x + m * gauss_newton, lo, hi) for m in LINE]
        costs = [float(r @ r) for r in problem.residuals(trials)]
        best = int(np.argmin(costs))
        if not costs[best] < cost * (1 - TOLERANCE):
            return x, iteration, "no trial step lowered the cost"
        x, cost = trials[best], costs[best]
        f = problem.fun(x)
    return x, max_iterations, f"stopped after {max_iterations} iterations"


def start_factors(p: Parameterization) -> np.ndarray:
    x = p.initial()
    values = p.values(p.base)
    for i, name in enumerate(p.names):
        key = name.split("[")[0]
        if values[i] == 0.0 and key in START:
            x[i] = START[key]
    return x


def cluster_intervals(jac: np.ndarray, r: np.ndarray, periods_per_block: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(classic std, cluster std, correlation, number of blocks) of the factors at the optimum."""
    m, n = jac.shape
    a_inv, undetermined = _inverse(jac.T @ jac)
    s2 = float(r @ r) / max(m - n, 1)
    rows = periods_per_block * 3
    blocks = max(1, m // rows)
    scores = np.array([jac[b * rows : (b + 1) * rows].T @ r[b * rows : (b + 1) * rows] for b in range(blocks)])
    meat = scores.T @ scores * (blocks / max(blocks - 1, 1))
    covs = (s2 * a_inv, a_inv @ meat @ a_inv)
    stds, corr = errors_of(covs, undetermined)
    return stds[0], stds[1], corr, blocks


def fit_closed_loop(
    log: FlightLog,
    config: RunConfig,
    keys: tuple[str, ...] | Parameterization,
    *,
    fit_s: float = math.inf,
    also: tuple[FlightLog, ...] = (),
    fitted: np.ndarray | None = None,
    start: np.ndarray | None = None,
    steps: tuple[float, ...] = STEPS,
    max_iterations: int = MAX_ITERATIONS,
    model_path=DEFAULT_MODEL,
) -> ClosedLoopFit:
    """Fit ``keys`` of ``config.plant`` to the log's angles in closed loop over its first ``fit_s`` seconds
    (and to those of the logs ``also``, together: :mod:`.joint`).

    ``fitted``: a boolean per period of the log, the periods whose residuals count (blocked cross-validation
    fits some parts and holds out the others; the replay runs from the log's start through all of them).
    ``start``: first factors (e.g. a fit's on the whole log), ``steps``: the finite-difference steps of the stages,
    ``max_iterations``: of each stage; ``model_path``: the MJCF model of the twin's runs (as ``hover-twin run --model``)."""
    from .joint import closed_loop_problem

    t0 = time.perf_counter()
    p = keys if isinstance(keys, Parameterization) else Parameterization(config.plant, keys)
    if fitted is not None:
        if also:
            raise ValueError("fit_closed_loop: a mask of the periods fitted is for one log, not with also")
        problem = ClosedLoopProblem(log, config, p, fit_s, fitted, model_path)
    else:
        problem = closed_loop_problem((log, *also), config, p, fit_s, model_path)
    lo, hi = p.bounds()
    x0 = np.clip(start_factors(p) if start is None else start, lo + 1e-9, hi - 1e-9)
    base = problem.residuals([np.clip(p.initial(), lo, hi)])[0].reshape(-1, 3)
    x, iterations = x0, 0
    with single_threaded_blas():
        for h in steps:
            x, n, message = levenberg_marquardt(problem, x, lo, hi, h, max_iterations)
            iterations += n
    r = problem.fun(x)
    if not np.isfinite(r).all() or np.abs(r).max() >= FAULTED_RESIDUAL_DEG:
        raise FitError("the closed-loop replay faulted at the optimum (diverged or a MuJoCo warning)")
    jac = problem.jacobian(x, lo, hi)
    if not np.isfinite(jac).all():
        bad = [n for n, ok in zip(p.names, np.isfinite(jac).all(axis=0)) if not ok]
        raise FitError(f"the closed loop's slopes in {', '.join(bad)} are not finite at the optimum (their steps left the physical range)")
    block = max(1, config.rates.periods(CLUSTER_S))
    counted = np.repeat(problem.weight > 0, 3)  # held-out periods carry no information on the keys
    std_classic, std_cluster, corr, blocks = cluster_intervals(jac[counted], r[counted], block)
    scales = p.scales()
    # the statistical error and the fit's resolution on the rough cost (:meth:`ClosedLoopProblem.jacobian`) together
    std = np.sqrt(np.maximum(std_classic, std_cluster) ** 2 + problem.resolution**2) * scales
    t = float(student_t.ppf(0.5 + LEVEL / 2, max(blocks - 1, 1)))
    plant = p.plant(x)
    counted = problem.weight > 0
    rr, base = r.reshape(-1, 3)[counted], base[counted]
    replayed = r.reshape(-1, 3) + problem.measured if counted.all() else problem.replay(plant).euler_deg[: problem.periods]
    return ClosedLoopFit(
        parameterization=p,
        plant=plant,
        estimate=x * scales,
        std_error=std,
        std_classic=std_classic * scales,
        std_cluster=std_cluster * scales,
        half_width=t * std,
        correlation=corr,
        rms_deg=float(np.sqrt(np.mean(rr**2))),
        rms_axis_deg=np.sqrt(np.mean(rr**2, axis=0)),
        rms_base_deg=float(np.sqrt(np.mean(base**2))),
        rms_base_axis_deg=np.sqrt(np.mean(base**2, axis=0)),
        fit_s=problem.periods * config.rates.control_dt,
        replayed=replayed,
        evaluations=problem.evaluations,
        wall_time_s=time.perf_counter() - t0,
        message=f"{message} ({iterations} iterations)",
        dof=max(blocks - 1, 1),
    )

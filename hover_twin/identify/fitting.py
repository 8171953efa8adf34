"""The fit: scipy's least_squares over the compiled multiple-shooting residual, and 95 % intervals.

Unknowns: the fitted plant keys (as factors of their scales, :mod:`.parameters`) and six start
numbers per window (:mod:`.rollout`). The Jacobian is finite differences that use its structure:
a window's residuals depend on the plant and on that window's own six numbers only, so one
residual evaluation perturbs the same start number of every window at once, and a Jacobian costs
(plant components + 6) replays of the log, whatever its length.

Two stages:

1. Short windows (:data:`SHORT_WINDOW_S`), equal weights, from the base plant: first the start
   states alone (this gives the base plant's residual), then everything. Short windows keep the
   open-loop replay close to the log even where the base plant is 30 % off.
2. Long windows (:data:`WINDOW_S`, a whole number of short ones, started from stage 1's states at
   their starts): a window constrains the plant by how the voltages bend its trajectory, which
   grows faster with its length than the six free start numbers cost. Each residual is weighted
   by 1 / sigma of a noise model fitted to stage 1's residuals, sigma^2 = a^2 + c^2 angle^2 per axis
   (a: encoder steps and additive noise; c: noise that grows with the angle, as the paper's
   relative noise on the quaternion components does); with a's floor at the encoder's
   quantisation variance. On a log without added noise c comes out ~0 and the weights are equal.

Intervals come from the Jacobian J at the optimum. The windows' start numbers are eliminated
exactly (Schur complement): with J_w = [G_w, L_w] the rows of window w (plant and own columns),
G~_w = (I - L_w L_w^+) G_w, and the plant block of (J^T J)^-1 is A^-1 with A = sum_w G~_w^T G~_w.
Three covariances of the plant factors are formed:

- classic: s^2 A^-1, s^2 = |r|^2 / (m - n): independent residuals of equal (weighted) variance;
- sample-clustered (sandwich): A^-1 (sum_k g_k g_k^T) A^-1, g_k = G~_k^T r_k over the three axes of
  period k: residuals of unequal variance, and correlated across the axes of one sample (the paper's
  noise scales all four quaternion components, then normalises: the w factor enters every angle;
  measured on a 10 % noise log this widens the drag interval by 40 % over the classic one);
- window-clustered (sandwich): the same with g_w = G~_w^T r_w, times W / (W - 1): residuals
  correlated in time within a window (an encoder count held over many samples);

and the reported standard error is the largest of the three. The 95 % half width is
t(0.975, W - 1) times it (W windows).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.optimize import least_squares, nnls
from scipy.stats import t as student_t

from ..errors import HoverTwinError
from ..params import PlantParams, RateParams, RunConfig
from ..plant import DEFAULT_MODEL
from .blas import single_threaded_blas
from ..logs import FlightLog
from .parameters import Parameterization
from .plant_fit import PlantFit
from .rollout import N_LOCAL, Windows

SHORT_WINDOW_S = 0.5  # stage 1
WINDOW_S = 2.0  # stage 2 (the intervals' windows); a whole number of short windows
MIN_WINDOW_S = 0.25  # shorter windows: more start numbers than the dense final step should carry
MIN_WINDOWS = 2
LEAD_IN_S = 0.2  # the log's first rows only set the actuator states: the log starts from a motor and rotor state it does not show
TOLERANCE = 1e-10  # ftol, xtol, gtol of the final least_squares
ROUGH_TOLERANCE = 1e-3  # of stage 1 (1e-5 gave the same final estimates to 4 digits, with 25 % more replays)
MAX_STEPS = 30  # least_squares' max_nfev: its own residual evaluations, about one per step (each step's
# Jacobian costs another plant components + 6 replays); the fits here take 3 to 6
LEVEL = 0.95
FAULTED_RESIDUAL = 1e6  # deg, the residual of a sample after its window's replay faulted
VERBOSE = 0
TR_OPTIONS: dict = {}


class FitError(HoverTwinError, RuntimeError):
    """The fit failed (no convergence, the replay left the physical range), as one line."""


def min_duration_s(window_s: float = WINDOW_S) -> float:
    return LEAD_IN_S + MIN_WINDOWS * window_s


@dataclass
class FitResult(PlantFit):
    """An open-loop fit (multiple shooting): the windows of the log, each replayed from its own fitted state."""

    parameterization: Parameterization
    plant: PlantParams  # the base plant with the fitted keys at their estimates
    estimate: np.ndarray  # fitted values, physical units
    std_error: np.ndarray  # reported standard error: the largest of the three below
    std_classic: np.ndarray
    std_sample: np.ndarray
    std_window: np.ndarray
    half_width: np.ndarray  # 95 % half width
    correlation: np.ndarray  # of the fitted values (of the covariance the larger errors came from)
    rms_deg: float  # RMS of the (unweighted) residual at the optimum, all axes
    rms_axis_deg: np.ndarray  # per axis (roll, pitch, yaw)
    rms_base_deg: float  # RMS with the base plant and the start states fitted for it (short windows)
    short_window_s: float
    noise_model: np.ndarray  # (3, 2): a (deg), c (deg per rad of angle) per axis
    local: np.ndarray  # (W, 6) fitted start states of the long windows
    windows: Windows
    evaluations: int
    wall_time_s: float
    message: str
    method: str = "open-loop"
    dof: int = 1  # of the intervals' t-quantile: windows - 1

    @property
    def fit_s(self) -> float:
        """The whole log (its windows tile it after the lead-in)."""
        return self.windows.log.duration_s

    @property
    def replay_periods(self) -> tuple[int, int]:
        return self.windows.lead_in, self.windows.end

    @property
    def replay_starts(self) -> np.ndarray:
        return self.windows.starts

    def replayed_deg(self) -> np.ndarray:
        """(n_periods, 3) the windows' replayed angles with the fitted plant, yaw wrapped to (-180, 180]."""
        return np.degrees(self.windows.angles_rad(self.plant, self.local)).reshape(-1, 3)


def window_lengths(n: int, rates: RateParams, window_s: float, short_window_s: float) -> tuple[int, int, int]:
    """Periods of the lead-in, a short and a long window: the long windows (about ``window_s``, a whole
    number m of short ones) tile the log after the lead-in but for fewer than m W periods."""
    lead = rates.periods(LEAD_IN_S)
    target = max(1, rates.periods(window_s))
    m = max(1, round(window_s / min(short_window_s, window_s)))
    count = max(1, round((n - lead) / target))
    long = max(m, (n - lead) // count // m * m)
    return lead, long // m, long


class Problem:
    """The residual of a parameter vector [plant factors, start states of every window] and its Jacobian."""

    def __init__(self, windows: Windows, parameterization: Parameterization, weights: np.ndarray | None = None):
        self.windows = windows
        self.p = parameterization
        self.weights = None if weights is None else np.asarray(weights, dtype=float).ravel()
        self.evaluations = 0
        self._last: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def n_global(self) -> int:
        return self.p.size

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        g = self.p.size
        return x[:g], x[g:].reshape(self.windows.count, N_LOCAL)

    def residual(self, x: np.ndarray) -> np.ndarray:
        if self._last is not None and np.array_equal(self._last[0], x):
            return self._last[1]
        self.evaluations += 1
        g, local = self.split(x)
        if self.p.check(g) is not None:  # not a physical plant: least_squares steps back from a non-finite cost
            return np.full(self.windows.residual_size, np.inf)
        r = self.windows.residual_deg(self.p.plant(g), local).ravel()
        r = np.where(np.isfinite(r), r, FAULTED_RESIDUAL)  # a faulted window: large but finite
        if self.weights is not None:
            r = r * self.weights
        self._last = (x.copy(), r)
        return r

    def jacobian(self, x: np.ndarray, dense: bool):
        """Forward differences, one evaluation per plant component and one per start number (all windows at once)."""
        f0 = self.residual(x)
        g = self.n_global
        W, rows_per = self.windows.count, self.windows.length * 3
        step = math.sqrt(np.finfo(float).eps) * np.maximum(np.abs(x), 1.0)
        glob = np.empty((f0.size, g))
        for i in range(g):
            xi = x.copy()
            xi[i] += step[i]
            glob[:, i] = (self.residual(xi) - f0) / (xi[i] - x[i])
        loc = np.empty((W, rows_per, N_LOCAL))
        for j in range(N_LOCAL):
            xj = x.copy()
            idx = g + N_LOCAL * np.arange(W) + j
            xj[idx] += step[idx]
            h = xj[idx] - x[idx]
            loc[:, :, j] = (self.residual(xj) - f0).reshape(W, rows_per) / h[:, None]
        if dense:
            jac = np.zeros((f0.size, g + N_LOCAL * W))
            jac[:, :g] = glob
            for w in range(W):
                jac[w * rows_per : (w + 1) * rows_per, g + N_LOCAL * w : g + N_LOCAL * (w + 1)] = loc[w]
            return jac
        # CSR: each row holds the g plant columns, then its window's six
        cols = np.empty((W, rows_per, g + N_LOCAL), dtype=np.int64)
        cols[:, :, :g] = np.arange(g)
        cols[:, :, g:] = (g + N_LOCAL * np.arange(W))[:, None, None] + np.arange(N_LOCAL)
        data = np.concatenate([glob.reshape(W, rows_per, g), loc], axis=2)
        indptr = np.arange(0, f0.size * (g + N_LOCAL) + 1, g + N_LOCAL)
        return sparse.csr_matrix((data.ravel(), cols.ravel(), indptr), shape=(f0.size, g + N_LOCAL * W))

    def solve(self, x0: np.ndarray, *, dense: bool, tolerance: float):
        g = self.n_global
        lo, hi = self.p.bounds()
        inf = np.full(x0.size - g, np.inf)
        res = least_squares(
            self.residual, x0, jac=lambda x: self.jacobian(x, dense),
            bounds=(np.concatenate([lo, -inf]), np.concatenate([hi, inf])),
            method="trf", tr_solver="exact" if dense else "lsmr", x_scale="jac", **({} if dense else {"tr_options": TR_OPTIONS}),
            ftol=tolerance, xtol=tolerance, gtol=tolerance, max_nfev=MAX_STEPS, verbose=VERBOSE,
        )  # fmt: skip
        return res


def noise_model(residual_deg: np.ndarray, angles_deg: np.ndarray, floor_deg: float) -> np.ndarray:
    """(3, 2) a (deg) and c (deg/rad) per axis of sigma^2 = a^2 + c^2 angle^2, by non-negative least squares on r^2."""
    out = np.zeros((3, 2))
    for axis in range(3):
        r2 = residual_deg[..., axis].ravel() ** 2
        a2 = np.radians(angles_deg[..., axis].ravel()) ** 2
        ok = np.isfinite(r2) & np.isfinite(a2)
        coef, _ = nnls(np.column_stack([np.ones(ok.sum()), a2[ok]]), r2[ok])
        out[axis] = math.sqrt(max(coef[0], floor_deg**2)), math.sqrt(coef[1])
    return out


def noise_weights(model: np.ndarray, angles_deg: np.ndarray) -> np.ndarray:
    a, c = model[:, 0], model[:, 1]
    return 1.0 / np.sqrt(a**2 + (c * np.radians(angles_deg)) ** 2)


def fit(log: FlightLog, config: RunConfig, keys: tuple[str, ...], **options) -> FitResult:
    """Fit ``keys`` of ``config.plant`` to the log (options: window_s, short_window_s, model_path)."""
    with single_threaded_blas():
        return _fit(log, config, keys, **options)


def _fit(
    log: FlightLog,
    config: RunConfig,
    keys: tuple[str, ...],
    *,
    window_s: float = WINDOW_S,
    short_window_s: float = SHORT_WINDOW_S,
    model_path=DEFAULT_MODEL,
) -> FitResult:
    start = time.perf_counter()
    lead, short, long = window_lengths(log.n, config.rates, window_s, short_window_s)
    p = Parameterization(config.plant, keys)
    g0 = np.clip(p.initial(), *p.bounds())

    # stage 1: short windows, equal weights
    win1 = Windows(log, config, short, model_path, lead_in=lead)
    base = Problem(win1, Parameterization(config.plant, ()))
    b = base.solve(win1.initial_guess().ravel(), dense=False, tolerance=ROUGH_TOLERANCE)
    rms_base = float(np.sqrt(np.mean(base.residual(b.x) ** 2)))
    first = Problem(win1, p)
    s1 = first.solve(np.concatenate([g0, b.x]), dense=False, tolerance=ROUGH_TOLERANCE)
    g1, local1 = first.split(s1.x)
    plant1 = p.plant(g1)
    counts = config.sensor.counts_per_rev
    floor = math.degrees(2 * math.pi / counts) / math.sqrt(12) if counts else 1e-4
    angles1 = np.degrees(win1.angles_rad(plant1, local1))
    model = noise_model(win1.residual_deg(plant1, local1), angles1, floor)

    # stage 2: long windows from stage 1's states at their starts, weighted by the noise model
    win2 = Windows(log, config, long, model_path, lead_in=lead)
    local2 = local1[:: long // short][: win2.count]
    weights = noise_weights(model, angles1.reshape(-1, 3)[: win2.n_periods])  # the same periods: short windows tile long ones
    final = Problem(win2, p, weights)
    res = final.solve(np.concatenate([g1, local2.ravel()]), dense=True, tolerance=TOLERANCE)
    if res.status == 0:
        raise FitError(f"the fit did not converge in {MAX_STEPS} steps")
    g, local = final.split(res.x)
    r = res.fun
    if not np.isfinite(r).all() or np.abs(r / final.weights).max() >= FAULTED_RESIDUAL:
        raise FitError("the replay left the physical range at the optimum (diverged or a MuJoCo warning)")
    std_classic, std_sample, std_window, corr = intervals(res.jac, r, win2, p.size)
    scales = p.scales()
    std = np.maximum.reduce([std_classic, std_sample, std_window]) * scales
    t = float(student_t.ppf(0.5 + LEVEL / 2, max(win2.count - 1, 1)))
    plain = win2.residual_deg(p.plant(g), local).reshape(-1, 3)
    return FitResult(
        parameterization=p,
        plant=p.plant(g),
        estimate=g * scales,
        std_error=std,
        std_classic=std_classic * scales,
        std_sample=std_sample * scales,
        std_window=std_window * scales,
        half_width=t * std,
        correlation=corr,
        rms_deg=float(np.sqrt(np.mean(plain**2))),
        rms_axis_deg=np.sqrt(np.mean(plain**2, axis=0)),
        rms_base_deg=rms_base,
        short_window_s=config.rates.duration_s(short),
        noise_model=model,
        local=local,
        windows=win2,
        evaluations=base.evaluations + first.evaluations + final.evaluations,
        wall_time_s=time.perf_counter() - start,
        message=str(res.message),
        dof=max(win2.count - 1, 1),
    )


def _inverse(a: np.ndarray, rcond: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """A^-1 of a symmetric A >= 0 on the directions the data determine, and which parameters have a
    share in a direction they do not (an eigenvalue below rcond times the largest, or A all zero:
    a log without the excitation); those get infinite errors."""
    lam, v = np.linalg.eigh(a)
    top = lam.max() if lam.size else 0.0
    tiny = lam <= rcond * top if top > 0 else np.ones(lam.shape, dtype=bool)
    inv = (v[:, ~tiny] / lam[~tiny]) @ v[:, ~tiny].T
    undetermined = (np.abs(v[:, tiny]) > 1e-8).any(axis=1)
    inv[undetermined, :] = 0.0
    inv[:, undetermined] = 0.0
    return inv, undetermined


def intervals(jac, r: np.ndarray, windows: Windows, n_global: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Standard errors of the plant factors (classic, sample-clustered, window-clustered) and the
    correlation of the covariance with the largest errors."""
    rows_per = windows.length * 3
    m, n = jac.shape
    a = np.zeros((n_global, n_global))
    meat_sample = np.zeros((n_global, n_global))
    scores = []
    for w in range(windows.count):
        block = jac[w * rows_per : (w + 1) * rows_per]
        block = block.toarray() if sparse.issparse(block) else np.asarray(block)
        gw = block[:, :n_global]
        lw = block[:, n_global + N_LOCAL * w : n_global + N_LOCAL * (w + 1)]
        q, _ = np.linalg.qr(lw)
        gt = gw - q @ (q.T @ gw)  # the plant columns with the window's own start numbers projected out
        a += gt.T @ gt
        terms = gt * r[w * rows_per : (w + 1) * rows_per, None]
        per_sample = terms.reshape(windows.length, 3, n_global).sum(axis=1)  # the three axes of one period together
        meat_sample += per_sample.T @ per_sample
        scores.append(terms.sum(axis=0))
    a_inv, undetermined = _inverse(a)
    s2 = float(r @ r) / max(m - n, 1)
    s = np.array(scores)
    count = windows.count
    covs = (
        s2 * a_inv,
        a_inv @ meat_sample @ a_inv,
        a_inv @ (s.T @ s * (count / max(count - 1, 1))) @ a_inv,
    )
    stds, corr = errors_of(covs, undetermined)
    return stds[0], stds[1], stds[2], corr


def errors_of(covs: tuple[np.ndarray, ...], undetermined: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """The standard errors of each covariance (infinite where undetermined) and the correlation of the
    one with the largest errors."""
    stds = [np.where(undetermined, np.inf, np.sqrt(np.clip(np.diag(c), 0, None))) for c in covs]
    cov = covs[int(np.argmax([np.trace(c) for c in covs]))]
    d = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    corr = cov / np.outer(d, d)
    corr[undetermined, :] = np.nan
    corr[:, undetermined] = np.nan
    return stds, corr

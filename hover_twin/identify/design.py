"""``identify --suggest``: the safe experiment that would shrink the fit's intervals most.

On the fitted twin, each candidate reference (square waves per axis within the lab's limits,
:data:`LIMITS_DEG`, at most :data:`MAX_DURATION_S`) runs in closed loop with the rig's controller;
a candidate whose run holds a motor at V_max for more than :data:`MAX_SATURATED_S` is not safe and
is left out. For the others, the sensitivities of the closed loop's encoder angles to the keys
(fitted and undetermined) are the fit's own (:meth:`ClosedLoopProblem.jacobian`: five-point slopes
in one batch), and the predicted intervals of a joint fit of today's log(s) and the candidate are
the fit's formula (:func:`~hover_twin.identify.closed_loop.fit_closed_loop`) on their stacked
information: s^2 (A_0 + A_c)^-1 with today's residual variance s^2, times today's ratio of the
reported to the classic variance (the cluster-robust widening; its median for keys not fitted today),
with the resolution of the rough cost over both logs added, and t(0.975, blocks - 1). The best
candidate makes the worst relative half width smallest.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.stats import t as student_t

from ..compare.comparison import replay_config
from ..core.batch import run_batch
from ..files import write_text
from ..logs import FlightLog, LogError
from ..reference import square_wave
from .blas import single_threaded_blas
from .closed_loop import CLUSTER_S, LEVEL, ClosedLoopProblem
from .joint import closed_loop_problem
from .parameters import Parameterization
from .identification import Identification

LIMITS_DEG = (8.0, 8.0, 15.0)  # roll, pitch, yaw: what a lab runs on a 3 DOF Hover without touching its stops
MAX_DURATION_S = 30.0
MAX_SATURATED_S = 0.1  # no motor at V_max (24 V) for longer than this at a stretch
REFERENCE_COLUMNS = ("time_s", "roll_des_deg", "pitch_des_deg", "yaw_des_deg")


@dataclass(frozen=True)
class Candidate:
    name: str
    amplitude_deg: tuple[float, float, float]
    period_s: tuple[float, float, float]
    phase_s: tuple[float, float, float]
    duration_s: float
    step: bool = False  # steps from 0 to the amplitude at the phases instead of square waves

    def desired_deg(self, time_s: np.ndarray) -> np.ndarray:
        """(n, 3) per axis a square wave (+A for the first half of each period after the phase, -A before and
        in the second half) or a step (0, then A from the phase on); amplitude 0: a constant 0."""

        def axis(a: float, period: float, phase: float) -> np.ndarray:
            if not a:
                return np.zeros_like(time_s)
            return np.where(time_s >= phase, a, 0.0) if self.step else square_wave(a, period, phase, time_s)

        return np.column_stack([axis(*v) for v in zip(self.amplitude_deg, self.period_s, self.phase_s)])

    def check(self) -> None:
        for a, limit, axis in zip(self.amplitude_deg, LIMITS_DEG, ("roll", "pitch", "yaw")):
            if abs(a) > limit:
                raise ValueError(f"{self.name}: {axis} amplitude {a:g} deg beyond the lab's +/-{limit:g} deg")
        if not 0 < self.duration_s <= MAX_DURATION_S:
            raise ValueError(f"{self.name}: {self.duration_s:g} s; at most {MAX_DURATION_S:g} s")


def candidates(duration_s: float = 20.0) -> tuple[Candidate, ...]:
    """Square waves at the lab's limits: one axis at a time and all three, two periods each; and a step on
    each axis (at 1 s) and on all three (at 1, 2, 3 s)."""
    r, p, y = LIMITS_DEG
    out = [
        Candidate("roll step", (r, 0.0, 0.0), (duration_s,) * 3, (1.0,) * 3, duration_s, step=True),
        Candidate("pitch step", (0.0, p, 0.0), (duration_s,) * 3, (1.0,) * 3, duration_s, step=True),
        Candidate("yaw step", (0.0, 0.0, y), (duration_s,) * 3, (1.0,) * 3, duration_s, step=True),
        Candidate("steps on all three", (r, p, y), (duration_s,) * 3, (1.0, 2.0, 3.0), duration_s, step=True),
    ]
    for period in (4.0, 8.0):
        half = period / 2
        out += [
            Candidate(f"roll {period:g} s", (r, 0.0, 0.0), (period,) * 3, (half / 2,) * 3, duration_s),
            Candidate(f"pitch {period:g} s", (0.0, p, 0.0), (period,) * 3, (half / 2,) * 3, duration_s),
            Candidate(f"yaw {period:g} s", (0.0, 0.0, y), (period,) * 3, (half / 2,) * 3, duration_s),
            Candidate(f"all three {period:g} s", (r, p, y), (period, period * 1.25, period * 1.5), (half / 2, half, half * 1.5), duration_s),
        ]
    return tuple(out)


@dataclass(frozen=True)
class Prediction:
    candidate: Candidate
    time_s: np.ndarray
    desired_deg: np.ndarray
    names: tuple[str, ...]
    estimate: np.ndarray  # the twin's values of every component (fitted and undetermined)
    today_half_width: np.ndarray  # inf where today's log did not determine it
    predicted_half_width: np.ndarray  # after a joint fit of today's log(s) and this candidate
    magnitude: np.ndarray  # what an interval is judged against (the fit's rule)
    max_saturated_s: float

    @property
    def score(self) -> float:
        return float(np.max(self.predicted_half_width / self.magnitude))


def _saturated_stretch_s(voltage_V: np.ndarray, max_voltage: float, dt: float) -> float:
    """The longest stretch (s) with some motor at V_max."""
    at = (voltage_V >= max_voltage - 1e-9).any(axis=1)
    longest = run = 0
    for flag in at:
        run = run + 1 if flag else 0
        longest = max(longest, run)
    return longest * dt


def _information(problem: ClosedLoopProblem, x: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """(J^T J, resolution numerator, resolution denominator) of the closed loop's angles at factors x."""
    jac = problem.jacobian(x, lo, hi)
    denominator = np.abs(jac).sum(axis=0)
    return jac.T @ jac, problem.resolution * denominator, denominator, jac.shape[0]


def _synthetic_log(folder: Path, name: str, config, time_s: np.ndarray, desired: np.ndarray):
    """The candidate as a reference CSV (for the closed loop's file scenario) and the fitted twin's run on it
    as a log (its angles only enter the residual, not the slopes)."""
    path = folder / f"{name.replace(' ', '_')}.csv"
    write_reference_table(path, time_s, desired)
    stub = FlightLog(path, time_s, np.zeros((time_s.size, 4)), np.zeros((time_s.size, 3)), desired, "csv")
    run = run_batch([replay_config(config, stub)])[0]
    log = FlightLog(path, time_s[: run.n], run.voltage_V, run.euler_meas_deg, desired[: run.n], "csv")
    return log, run


def suggest(ident: Identification, pool: tuple[Candidate, ...] | None = None) -> Prediction:
    """The best safe candidate for ``ident`` (a closed-loop fit) and what it predicts; LogError if none is safe."""
    if ident.result.method != "closed-loop":
        raise LogError("the experiment is worked out for a closed-loop fit (a rig's log, method closed-loop)")
    pool = pool if pool is not None else candidates()
    config = ident.fitted
    r = ident.result
    undetermined_keys = tuple(dict.fromkeys(n.split("[")[0] for n in ident.undetermined))
    keys = tuple(dict.fromkeys((*r.parameterization.keys, *undetermined_keys)))
    p = Parameterization(config.plant, keys)
    scales = p.scales()
    x = p.values(config.plant) / scales  # the fitted twin itself (not the fit's first guess)
    lo, hi = p.bounds()
    x = np.clip(x, lo, hi)
    # today: the fit's log(s) at the fitted twin, with every key
    today = closed_loop_problem([ident.log], ident.base, p, r.fit_s)
    with single_threaded_blas():
        a0, n0, d0, m0 = _information(today, x, lo, hi)
    res0 = today.fun(x)
    s2 = float(res0 @ res0) / max(m0 - p.size, 1)
    # the cluster-robust widening today: reported over classic variance of the fitted components
    fitted = [p.names.index(n) for n in r.names]
    ratio = np.ones(p.size)
    if fitted:
        classic = np.asarray(r.std_classic, dtype=float)
        widen = np.where(classic > 0, (np.maximum(np.asarray(r.std_cluster), classic) / np.where(classic > 0, classic, 1)) ** 2, 1.0)
        ratio[:] = float(np.median(widen))
        ratio[fitted] = widen
    today_hw = np.full(p.size, math.inf)
    for i, n in zip(fitted, r.names):
        today_hw[i] = r.half_width[list(r.names).index(n)]
    magnitude = p.magnitudes(x * scales)
    dt = config.rates.control_dt
    block = max(1, config.rates.periods(CLUSTER_S))
    best: Prediction | None = None
    with tempfile.TemporaryDirectory() as tmp:
        for cand in pool:
            cand.check()
            t = np.arange(int(round(cand.duration_s / dt))) * dt
            desired = cand.desired_deg(t)
            log, run = _synthetic_log(Path(tmp), cand.name, config, t, desired)
            stretch = _saturated_stretch_s(run.voltage_V, config.actuator.max_voltage, dt)
            if run.status.value != "completed" or stretch > MAX_SATURATED_S:
                continue
            problem = ClosedLoopProblem(log, config, Parameterization(config.plant, keys), math.inf)
            with single_threaded_blas():
                ac, nc, dc, mc = _information(problem, x, lo, hi)
            info = a0 + ac
            lam, vec = np.linalg.eigh(info)
            keep = lam > 1e-12 * max(lam.max(), 1e-300)
            inv = (vec[:, keep] / lam[keep]) @ vec[:, keep].T
            var = np.where(np.abs(vec[:, ~keep]).max(axis=1, initial=0.0) > 1e-8, math.inf, np.diag(inv))
            resolution = (n0 + nc) / np.maximum(d0 + dc, 1e-300)
            std = np.sqrt(ratio * s2 * var + resolution**2) * scales
            blocks = max(1, (m0 + mc) // (3 * block))
            tq = float(student_t.ppf(0.5 + LEVEL / 2, max(blocks - 1, 1)))
            pred = Prediction(cand, t, desired, p.names, x * scales, today_hw, tq * std, magnitude, stretch)
            if best is None or pred.score < best.score:
                best = pred
    if best is None:
        raise LogError(f"no candidate reference is safe on the fitted twin (a motor at V_max for more than {MAX_SATURATED_S:g} s)")
    return best


def write_reference_table(path: Path, time_s: np.ndarray, desired_deg: np.ndarray, flag: str = "suggest") -> None:
    rows = "\n".join(f"{t:.6g},{r:.6g},{p:.6g},{y:.6g}" for t, (r, p, y) in zip(time_s, desired_deg))
    write_text(path, ",".join(REFERENCE_COLUMNS) + "\n" + rows + "\n", flag)


def write_reference(pred: Prediction, path: Path) -> None:
    write_reference_table(path, pred.time_s, pred.desired_deg)


def format_suggestion(pred: Prediction, path: Path | None = None) -> str:
    c = pred.candidate
    if c.step:
        shape = "steps " + ", ".join(f"{axis} to {a:g} deg at {ph:g} s" for axis, a, ph in zip(("roll", "pitch", "yaw"), c.amplitude_deg, c.phase_s) if a)
    else:
        shape = "square waves " + ", ".join(
            f"{axis} +/-{a:g} deg every {per:g} s" for axis, a, per in zip(("roll", "pitch", "yaw"), c.amplitude_deg, c.period_s) if a
        )
    lines = [
        f"suggested experiment: {c.name}: {shape}, {c.duration_s:g} s"
        + (f" ({path})" if path is not None else "")
        + f"; longest stretch of a motor at V_max on the fitted twin {pred.max_saturated_s:g} s",
        f"{'key':<22}{'value':>12}  {'95 % half width today':>22}  {'predicted after it':>19}",
    ]
    for n, e, today, new in zip(pred.names, pred.estimate, pred.today_half_width, pred.predicted_half_width):
        now = f"{today:.3g}" if math.isfinite(today) else "not determined"
        lines.append(f"{n:<22}{e:>12.5g}  {now:>22}  {new:>19.3g}")
    lines.append("(predicted: a fit of today's log and this run together, identify LOG RUN; on the fitted twin)")
    return "\n".join(lines)

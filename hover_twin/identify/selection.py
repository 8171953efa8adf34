"""Model selection by prediction: the plant keys a rig's log supports, chosen by blocked cross-validation.

A key set that fits a log closer need not predict the rig better: a key the log hardly excites bends to
fit its noise and its model errors. So candidates are judged by prediction. The log is cut into parts
where its references switch (:func:`parts`: each part is one set of moves, unlike the others); each
candidate is fitted on all parts but one, in closed loop from the log's start (the held-out part's
residuals do not count, the replay runs through it), and its error on the held-out part is its
prediction error there. A candidate's score is the RMS of its held-out errors over every fold, axis
and period (:attr:`Candidate.cv_rms_deg`).

The search is forward: from the base set (:data:`~.parameters.RIG_KEYS`), each round tries one more
key of :data:`EXTRAS` and keeps the best if it predicts at least :data:`MARGIN` better; a key that a
fit on the whole log cannot bound (its 95 % interval wider than the key's magnitude) is not fitted:
the components it leaves open are fixed at the base config's values and named, and a key none of
whose components the log determines is dropped.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..compare.comparison import axis_difference, replay_config
from ..logs import FlightLog, LogError
from ..params import ParameterError, RunConfig
from ..plant import DEFAULT_MODEL, cached_plant
from ..core.simulation import simulate
from .closed_loop import STEPS, ClosedLoopFit, fit_closed_loop, start_factors
from .fitting import FitError
from .parameters import ADDITIVE, RIG_KEYS, FitKeyError, Parameterization, parse_keys

# keys tried beside the base set (docs/model-selection.md): viscous friction, the yaw gain, the thrust curve, an
# imbalance. Not tried by default (each costs a fit per part; --fit names them): thrust_deadzone_V (Quanser's
# sample log does not bound it), joint_breakaway and thrust_gain (fitted on its first 5 s they predicted the
# next 5 s worse than the base keys, docs/rig-physics.md), rotor_inertia (its slopes leave the physical plants
# there), motor_slew_V_s and stribeck_speed (fits that stop in another valley of the rough cost)
EXTRAS = ("joint_damping", "drag_coef", "thrust_linear_V", "com_offset")
# the pivot: the ball joint, or the rig's own gimbal (docs/rig-gimbal.md); the base keys are tried on each
JOINTS = ("ball", "gimbal")
MIN_PART_S = 1.0  # a part shorter than this joins the one before (a switch of another axis soon after)
MARGIN = 0.05  # a larger key set is kept only if its held-out RMS is this much lower
MAX_ROUNDS = 2  # keys added at most (each round costs a fit per remaining key and part)
MAX_RELATIVE_HALF_WIDTH = 1.0  # as identify's: an interval wider than the magnitude leaves the component open
FOLD_STEPS = STEPS[-1:]  # folds start from the whole-log fit: the fine stage alone,
FOLD_ITERATIONS = 4  # of at most this many steps: a fold moves the whole log's estimate a little
AXES = ("roll", "pitch", "yaw")


def parts(log: FlightLog, min_part_s: float = MIN_PART_S) -> tuple[tuple[float, float], ...]:
    """(start, end) in seconds from the log's start, cut where a reference begins to move after holding
    still (the rate-limited desired angles start a ramp); parts shorter than ``min_part_s`` are merged
    into the one before."""
    if log.desired_deg is None:
        raise LogError(f"{log.path.name}: no desired angles: the parts of a log are cut where its references switch")
    t = log.time_s - log.time_s[0]
    moving = np.abs(np.diff(log.desired_deg, axis=0)).max(axis=1) > 0
    starts = [0.0] + [float(t[i + 1]) for i in range(1, moving.size) if moving[i] and not moving[i - 1]]
    end = float(t[-1] + log.dt)
    cuts = [0.0]
    for s in starts[1:]:
        if s - cuts[-1] >= min_part_s and end - s >= min_part_s:
            cuts.append(s)
    cuts.append(end)
    return tuple(zip(cuts[:-1], cuts[1:]))


@dataclass(frozen=True)
class Fold:
    held_out: tuple[float, float]  # s
    rms_axis_deg: np.ndarray  # (3,) the held-out part's RMS difference, twin minus rig
    fit_rms_axis_deg: np.ndarray  # (3,) on the parts fitted


@dataclass(frozen=True)
class Candidate:
    """One key set: its fit on the whole log, what that fit left open, and its folds."""

    keys: tuple[str, ...]
    joint: str  # the plant's pivot it was fitted with
    fixed: tuple[str, ...]  # components the log did not determine (left at the base config's values)
    why_fixed: tuple[str, ...]  # one phrase per fixed component
    full: ClosedLoopFit | None  # None: no component determined, or the fit failed
    folds: tuple[Fold, ...]
    wall_time_s: float
    failure: str = ""  # why there is no score

    @property
    def label(self) -> str:
        extra = [k for k in self.keys if k not in RIG_KEYS]
        text = "base" if not extra else "base + " + " + ".join(extra)
        return text if self.joint == "ball" else f"{text} ({self.joint})"

    @property
    def scored(self) -> bool:
        return bool(self.folds) and not self.failure

    @property
    def cv_rms_axis_deg(self) -> np.ndarray:
        """Held-out RMS per axis over every fold, weighted by the parts' lengths."""
        if not self.scored:
            return np.full(3, math.nan)
        w = np.array([b - a for a, b in (f.held_out for f in self.folds)])
        sq = np.array([f.rms_axis_deg**2 for f in self.folds])
        return np.sqrt((sq * w[:, None]).sum(axis=0) / w.sum())

    @property
    def cv_rms_deg(self) -> float:
        return float(np.sqrt(np.mean(self.cv_rms_axis_deg**2)))


@dataclass(frozen=True)
class Selection:
    parts: tuple[tuple[float, float], ...]
    candidates: tuple[Candidate, ...]  # in the order tried
    selected: int  # index into candidates
    wall_time_s: float

    @property
    def best(self) -> Candidate:
        return self.candidates[self.selected]


def _open_components(fit: ClosedLoopFit) -> list[tuple[str, str, tuple[bool, float]]]:
    """(name, why, how open) of each component whose interval is wider than its magnitude; how open ranks a
    component at a bound of its range first (the fit pushed it there because the log holds nothing against
    it, as a friction above any torque the log shows), then by the relative half width."""
    p = fit.parameterization
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = fit.half_width / p.magnitudes(fit.estimate)
    rel = np.where(np.isnan(rel), np.inf, rel)
    lo, hi = p.bounds()
    x = fit.estimate / p.scales()
    at_bound = (np.isclose(x, lo, rtol=1e-6, atol=1e-9) & (lo > 0)) | np.isclose(x, hi, rtol=1e-6, atol=1e-9)
    out = []
    for name, r, edge in zip(fit.names, rel, at_bound):
        if not r <= MAX_RELATIVE_HALF_WIDTH:
            kind = "scale" if name.split("[")[0] in ADDITIVE else "estimate"
            why = f"95 % interval +/-{100 * r:.3g} % of its {kind}" + (", at the bound of its range" if edge else "")
            out.append((name, why, (bool(edge), float(r))))
    return out


def held_out_rms(
    log: FlightLog, config: RunConfig, fit: ClosedLoopFit, part: tuple[float, float], model_path=DEFAULT_MODEL
) -> np.ndarray:
    """The twin with ``fit``'s plant replayed in closed loop over the whole log: RMS per axis over ``part``."""
    replay = dataclasses.replace(replay_config(config, log), plant=fit.plant)
    twin = simulate(replay, plant=cached_plant(replay.plant, replay.rates, model_path))
    n = min(twin.euler_meas_deg.shape[0], log.n)
    d = axis_difference(twin.euler_meas_deg[:n], log.angles_deg[:n])
    t = log.time_s[:n] - log.time_s[0]
    inside = (t >= part[0] - 1e-9) & (t < part[1] - 1e-9)
    if n < log.n and t[-1] < part[1] - log.dt:  # the replay faulted before the part's end
        return np.full(3, math.inf)
    return np.sqrt(np.mean(d[inside] ** 2, axis=0))


def warm_start(p: Parameterization, parent: ClosedLoopFit | None) -> np.ndarray:
    """First factors of ``p``: the parent set's estimates where it has the component, the usual start elsewhere."""
    x = start_factors(p)
    if parent is not None:
        known = dict(zip(parent.names, parent.estimate / parent.parameterization.scales()))
        x = np.array([known.get(n, v) for n, v in zip(p.names, x)])
    return x


def evaluate(
    log: FlightLog,
    config: RunConfig,
    keys: tuple[str, ...],
    cuts: tuple[tuple[float, float], ...],
    tick: Callable[[], None],
    parent: ClosedLoopFit | None = None,
    model_path=DEFAULT_MODEL,
) -> Candidate:
    """Fit ``keys`` on the whole log (fixing what it leaves open; from ``parent``'s estimates), then once per
    part held out."""
    start = time.perf_counter()
    joint = config.plant.joint
    fixed: dict[str, str] = {}
    full: ClosedLoopFit | None = None
    try:
        while True:
            p = Parameterization(config.plant, keys, frozenset(fixed))
            if p.size == 0:
                tick()
                return Candidate(keys, joint, tuple(fixed), tuple(fixed.values()), None, (), time.perf_counter() - start,
                                 "the log determines none of its components")  # fmt: skip
            full = fit_closed_loop(log, config, p, start=warm_start(p, full or parent), model_path=model_path)
            open_ = _open_components(full)
            if not open_:
                break
            # the widest first, then refit: one free undetermined component widens the intervals of those it is
            # correlated with, which the log may determine well once it is fixed
            name, why, _ = max(open_, key=lambda item: item[2])
            fixed[name] = why
        tick()
        t = log.time_s - log.time_s[0]
        folds = []
        for part in cuts:
            fitted = ~((t >= part[0] - 1e-9) & (t < part[1] - 1e-9))
            fold = fit_closed_loop(log, config, full.parameterization, fitted=fitted,
                                   start=full.estimate / full.parameterization.scales(), steps=FOLD_STEPS,
                                   max_iterations=FOLD_ITERATIONS, model_path=model_path)  # fmt: skip
            folds.append(Fold(part, held_out_rms(log, config, fold, part, model_path), fold.rms_axis_deg))
            tick()
    except (FitError, LogError) as exc:
        return Candidate(keys, joint, tuple(fixed), tuple(fixed.values()), full, (), time.perf_counter() - start, str(exc))
    return Candidate(keys, joint, tuple(fixed), tuple(fixed.values()), full, tuple(folds), time.perf_counter() - start)


def select(
    log: FlightLog,
    config: RunConfig,
    *,
    base: tuple[str, ...] = RIG_KEYS,
    extras: tuple[str, ...] | None = None,
    max_rounds: int = MAX_ROUNDS,
    margin: float = MARGIN,
    joints: tuple[str, ...] | None = None,
    progress: Callable[[int, int, str], None] | None = None,
    model_path=DEFAULT_MODEL,
) -> Selection:
    """Forward selection of plant keys by blocked cross-validation (module docstring).

    ``progress(done, total, label)`` is called after every fit (total is an upper bound); ``model_path``: the
    MJCF model of the twin's runs."""
    start = time.perf_counter()
    extras = EXTRAS if extras is None else extras
    joints = JOINTS if joints is None else joints
    cuts = parts(log)
    if len(cuts) < 2:
        raise LogError(
            f"{log.path.name}: its references switch fewer than twice {MIN_PART_S:g} s apart: "
            "no part to hold out (name the fit keys)"
        )
    per_candidate = 1 + len(cuts)
    others = [j for j in joints if j != config.plant.joint]
    total = per_candidate * (1 + len(others) + sum(len(extras) - r for r in range(max_rounds)))
    done = 0
    label = "base"

    def tick() -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total, label)

    order = {k: i for i, k in enumerate((*base, *extras))}
    candidates = [evaluate(log, config, tuple(base), cuts, tick, model_path=model_path)]
    if not candidates[0].scored:
        raise FitError(f"the base keys ({', '.join(base)}) could not be fitted: {candidates[0].failure}")
    current = 0
    for joint in others:  # the same keys on another pivot: kept if it predicts better by the margin
        try:
            on_joint = dataclasses.replace(config, plant=dataclasses.replace(config.plant, joint=joint))
        except ParameterError:  # e.g. a disturbance, which the gimbal does not model
            total -= per_candidate
            continue
        label = f"base ({joint})"
        candidates.append(evaluate(log, on_joint, tuple(base), cuts, tick, candidates[0].full, model_path))
        if candidates[-1].scored and candidates[-1].cv_rms_deg < (1 - margin) * candidates[current].cv_rms_deg:
            current = len(candidates) - 1
    config = dataclasses.replace(config, plant=dataclasses.replace(config.plant, joint=candidates[current].joint))
    remaining = list(extras)
    for _ in range(max_rounds):
        trials = []
        for key in remaining:
            keys = tuple(sorted((*candidates[current].keys, key), key=order.__getitem__))
            try:
                parse_keys(",".join(keys))  # a set identify refuses (e.g. thrust_gain with thrust_coef and drag_coef)
            except FitKeyError:
                total -= per_candidate
                continue
            label = "base + " + " + ".join(k for k in keys if k not in base) + ("" if config.plant.joint == "ball" else f" ({config.plant.joint})")
            candidates.append(evaluate(log, config, keys, cuts, tick, candidates[current].full, model_path))
            trials.append(len(candidates) - 1)
        scored = [i for i in trials if candidates[i].scored and candidates[i].full is not None and candidates[i].full.names]
        if not scored:
            break
        best = min(scored, key=lambda i: candidates[i].cv_rms_deg)
        if not candidates[best].cv_rms_deg < (1 - margin) * candidates[current].cv_rms_deg:
            break
        remaining = [k for k in remaining if k not in candidates[best].keys]
        # a key that predicted worse than the set it joined is not tried again
        remaining = [k for k in remaining if any(
            candidates[i].scored and k in candidates[i].keys and candidates[i].cv_rms_deg < candidates[current].cv_rms_deg
            for i in trials
        )]  # fmt: skip
        current = best
        if not remaining:
            break
    if progress is not None:
        progress(total, total, "done")
    return Selection(cuts, tuple(candidates), current, time.perf_counter() - start)


def format_selection(sel: Selection) -> str:
    """The cross-validation table identify prints."""
    parts_text = ", ".join(f"{a:g}-{b:g} s" for a, b in sel.parts)
    out = [
        "model selection by prediction (blocked cross-validation): each key set fitted on all parts of the log but one",
        f"and judged on the held-out one; parts cut where the references switch: {parts_text}",
        "",
    ]
    head = ["keys", *(f"held out {a:g}-{b:g} s" for a, b in sel.parts), "held-out RMS", "fit RMS (whole log)", "not determined"]
    rows = [head]
    for i, c in enumerate(sel.candidates):
        mark = " *" if i == sel.selected else ""
        cells = [c.label + mark]
        if c.scored:
            cells += [" / ".join(f"{v:.2f}" for v in f.rms_axis_deg) for f in c.folds]
            cells.append(f"{c.cv_rms_deg:.3f}")
        else:
            cells += ["-"] * len(sel.parts) + ["-"]
        cells.append(" / ".join(f"{v:.2f}" for v in c.full.rms_axis_deg) if c.full is not None else "-")
        cells.append(", ".join(c.fixed) if c.fixed else ("-" if not c.failure else c.failure))
        rows.append(cells)
    widths = [max(len(r[j]) for r in rows) for j in range(len(head))]
    for r in rows:
        out.append("  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip())
    out.append("(RMS deg; per part roll / pitch / yaw; held-out RMS over every fold and axis; * the selected set)")
    best = sel.best
    out.append("")
    out.append(f"selected: {', '.join(best.full.names) if best.full is not None else '-'}")
    for c in sel.candidates:
        for name, why in zip(c.fixed, c.why_fixed):
            out.append(f"not fitted: {name} ({c.label}): the log does not bound it ({why}); it stays at the base config's value")
    out.append(f"selection: {len(sel.candidates)} key sets, {sel.wall_time_s:.0f} s")
    return "\n".join(out)


def selection_dict(sel: Selection) -> dict:
    """The cross-validation table as plain values (``identify --json``)."""
    from ..jsonfile import per_axis

    return {
        "parts_s": [list(part) for part in sel.parts],
        "selected": sel.best.label,
        "selected_keys": list(sel.best.full.names) if sel.best.full is not None else [],
        "wall_time_s": sel.wall_time_s,
        "candidates": [
            {
                "label": c.label,
                "keys": list(c.keys),
                "joint": c.joint,
                "not_determined": [{"component": n, "why": w} for n, w in zip(c.fixed, c.why_fixed)],
                "failure": c.failure,
                "held_out": [{"part_s": list(f.held_out), "rms_deg": per_axis(f.rms_axis_deg), "fit_rms_deg": per_axis(f.fit_rms_axis_deg)} for f in c.folds],
                "held_out_rms_deg": c.cv_rms_deg if c.scored else None,
                "held_out_rms_axis_deg": per_axis(c.cv_rms_axis_deg),
                "fit_rms_whole_log_deg": per_axis(c.full.rms_axis_deg) if c.full is not None else None,
                "wall_time_s": c.wall_time_s,
            }
            for c in sel.candidates
        ],
    }

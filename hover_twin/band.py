"""Prediction bands: how far the twin's angles may be off, from what its fit knows and does not know.

An ensemble of twins is drawn from the config's ``[fit]`` table (:mod:`hover_twin.fit_table`): the
fitted components from the fit's covariance, as a multivariate t with the intervals' degrees of
freedom (so that each component's 95 % interval is the one identify printed), clipped to the fit's
bounds; every component the log did not determine (``undetermined``) uniformly from its prior range
(:data:`hover_twin.identify.parameters.PRIORS`, or ``[fit.priors]``); every other key, the sensor
and the controller as the config has them. The members run as one threaded batch of closed loops
(:func:`hover_twin.core.batch.run_batch`) on the same references.

At each period the band is the 2.5 and 97.5 % quantiles of the members' angles (the encoders'
expected reading) with the fit's residual per axis about each (a mixture of normals: what is left
after the fit is model error the keys do not explain, and a rig's samples carry it); with a residual
of 0 it is the members' own quantiles, and with a zero covariance and no undetermined key every
member is the nominal twin, bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

from . import quat
from .core.batch import run_batch
from .errors import HoverTwinError
from .fit_table import FitTable
from .identify.parameters import FITTABLE, Parameterization, prior_range
from .params import ParameterError, PlantParams, RunConfig
from .result import SimResult

DEFAULT_MEMBERS = 64
MIN_MEMBERS = 8  # fewer do not give a 2.5 % quantile worth the name
LEVEL = 0.95
DRAW_ATTEMPTS = 100  # redraws of a member whose plant is not physical (e.g. an inertia off the triangle inequality)
MIN_MOTOR_TIME_CONSTANT_S = 1e-4  # a drawn lag stays a lag: the batch's structure (and group) is the nominal's
BISECTION_STEPS = 40


class BandError(HoverTwinError, ValueError):
    """A band that cannot be drawn, as one line."""


def check_members(n: int, flag: str = "n") -> None:
    if isinstance(n, bool) or not isinstance(n, int) or n < MIN_MEMBERS:
        raise BandError(f"{flag}: expected at least {MIN_MEMBERS} twins (a 95 % band of fewer is noise), got {n!r}", argument=flag)


def require_fit(fit: FitTable | None, source: str = "the config", flag: str = "fit") -> FitTable:
    if fit is None:
        raise BandError(f"{flag}: {source} has no [fit] table (write one with hover-twin identify --out FITTED.toml)", argument=flag)
    return fit


def _split(name: str) -> tuple[str, int | None]:
    key, _, index = name.partition("[")
    return key, (int(index.rstrip("]")) if index else None)


def component(plant: PlantParams, name: str) -> float:
    key, i = _split(name)
    value = getattr(plant, key)
    return float(value[i] if i is not None else value)


def with_components(plant: PlantParams, values: dict[str, float]) -> PlantParams:
    """``plant`` with the named components (``thrust_coef``, ``joint_friction[2]``) set; ParameterError if not physical."""
    changes: dict[str, object] = {}
    for name, v in values.items():
        key, i = _split(name)
        if i is None:
            changes[key] = float(v)
        else:
            vec = list(changes.get(key, getattr(plant, key)))  # type: ignore[arg-type]
            vec[i] = float(v)
            changes[key] = tuple(vec)
    return dataclasses.replace(plant, **changes)


def prior_of(fit: FitTable, name: str) -> tuple[float, float]:
    pair = fit.priors.get(name) or prior_range(name)
    if pair is None:
        raise BandError(
            f"[fit] undetermined: {name} has no prior range (give one in [fit.priors] as \"{name}\" = [lo, hi])"
        )
    return pair


def _bounds(plant: PlantParams, names: list[str]) -> np.ndarray:
    """(k, 2) the fit's own bounds of the components, physical units (its factor bounds times the keys' scales)."""
    keys = tuple(dict.fromkeys(_split(m)[0] for m in names))
    p = Parameterization(plant, keys)
    lo, hi = p.bounds()
    scales = p.scales()
    where = {m: i for i, m in enumerate(p.names)}
    out = np.array([[lo[where[m]] * scales[where[m]], hi[where[m]] * scales[where[m]]] for m in names]).reshape(-1, 2)
    for i, m in enumerate(names):
        if m == "motor_time_constant" and plant.motor_time_constant > 0:
            out[i, 0] = max(out[i, 0], MIN_MOTOR_TIME_CONSTANT_S)
    return out


def draw_plants(plant: PlantParams, fit: FitTable, n: int, seed: int = 0) -> list[PlantParams]:
    """``n`` plants: the fitted components from the fit's covariance (multivariate t, ``fit.dof``),
    the undetermined ones uniformly from their prior ranges, the rest as ``plant``."""
    check_members(n)
    names = list(fit.names)
    est = np.array(fit.estimate, dtype=float)
    for name in names:
        if _split(name)[0] not in FITTABLE:
            raise BandError(f"[fit] names: {name} is not a fittable key ({', '.join(FITTABLE)})")
    for name, e in zip(names, est):
        value = component(plant, name)
        if not math.isclose(value, e, rel_tol=1e-9, abs_tol=1e-15):
            raise BandError(f"[fit] estimate of {name} is {e!r}, [plant] has {value!r}: the table is not this plant's fit")
    priors = [(u, prior_of(fit, u)) for u in fit.undetermined]
    cov = np.array(fit.covariance, dtype=float).reshape(len(names), len(names))
    lam, vec = np.linalg.eigh(cov) if names else (np.zeros(0), np.zeros((0, 0)))
    root = vec * np.sqrt(np.clip(lam, 0.0, None))
    bounds = _bounds(plant, names)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        for _attempt in range(DRAW_ATTEMPTS):
            scale = math.sqrt(fit.dof / rng.chisquare(fit.dof))
            x = est + root @ rng.standard_normal(len(names)) * scale
            x = np.clip(x, bounds[:, 0], bounds[:, 1])
            values = {m: float(v) for m, v in zip(names, x)}
            values.update({u: float(rng.uniform(a, b)) for u, (a, b) in priors})
            try:
                out.append(with_components(plant, values) if values else plant)
                break
            except ParameterError:
                continue
        else:
            raise BandError(f"[fit]: no physical plant in {DRAW_ATTEMPTS} draws (check the covariance and the prior ranges)")
    return out


@dataclass(frozen=True)
class Band:
    """The 95 % band of the encoder angles (deg, roll / pitch / yaw) at each period."""

    time_s: np.ndarray  # (n,)
    nominal_deg: np.ndarray  # (n, 3) the nominal twin's angles (the encoders' expected reading)
    lo_deg: np.ndarray  # (n, 3) 2.5 % quantile, the fit's residual included
    hi_deg: np.ndarray  # (n, 3) 97.5 % quantile
    spread_lo_deg: np.ndarray  # (n, 3) the members' own 2.5 % quantile (no residual)
    spread_hi_deg: np.ndarray
    members: int
    faulted: int  # members that stopped before the end (their remaining periods left out)
    residual_rms_deg: np.ndarray  # (3,)
    undetermined: tuple[str, ...]
    seed: int

    @property
    def width_deg(self) -> np.ndarray:
        return self.hi_deg - self.lo_deg

    def inside(self, angles_deg: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """(3,) share of the samples ``angles_deg`` (n, 3) inside the band, over ``rows`` (a mask; all by default)."""
        n = min(self.time_s.size, np.asarray(angles_deg).shape[0])
        d = relative(angles_deg[:n], self.nominal_deg[:n])
        ok = (d >= self.lo_deg[:n]) & (d <= self.hi_deg[:n])
        ok = ok if rows is None else ok[rows[: ok.shape[0]]]
        return ok.mean(axis=0) if ok.shape[0] else np.full(3, np.nan)

    def median_width(self, rows: np.ndarray | None = None) -> np.ndarray:
        w = self.width_deg if rows is None else self.width_deg[rows[: self.time_s.size]]
        return np.median(w, axis=0) if w.shape[0] else np.full(3, np.nan)


def relative(angles_deg: np.ndarray, nominal_deg: np.ndarray) -> np.ndarray:
    """``angles_deg`` on the nominal's branch: yaw differences wrapped to (-180, 180]."""
    d = np.asarray(angles_deg, dtype=float) - nominal_deg
    d[..., 2] = np.degrees(quat.wrap_angle(np.radians(d[..., 2])))
    return nominal_deg + d


def mixture_quantiles(offsets: np.ndarray, sigma: np.ndarray, p: float) -> np.ndarray:
    """(n, 3) the p-quantile of an equal mixture of N(offset_i, sigma^2) over members i (offsets (N, n, 3),
    NaN where a member has no sample), by bisection; with sigma 0 on an axis, the members' quantile."""
    out = np.empty(offsets.shape[1:])
    for axis in range(3):
        m = offsets[:, :, axis]
        s = float(sigma[axis])
        if s == 0.0:
            out[:, axis] = np.nanpercentile(m, 100 * p, axis=0)
            continue
        valid = np.isfinite(m)
        count = valid.sum(axis=0)
        filled = np.where(valid, m, 0.0)
        lo = np.nanmin(m, axis=0) - 8 * s
        hi = np.nanmax(m, axis=0) + 8 * s
        for _ in range(BISECTION_STEPS):
            mid = (lo + hi) / 2
            cdf = (ndtr((mid - filled) / s) * valid).sum(axis=0) / count
            below = cdf < p
            lo = np.where(below, mid, lo)
            hi = np.where(below, hi, mid)
        out[:, axis] = (lo + hi) / 2
    return out


def band_of(nominal: SimResult, members: list[SimResult], fit: FitTable, seed: int = 0) -> Band:
    """The band of ``members`` about ``nominal``, with the fit's residual."""
    n = nominal.n
    nominal_deg = nominal.euler_deg
    offsets = np.full((len(members), n, 3), np.nan)
    faulted = 0
    for i, r in enumerate(members):
        k = min(r.n, n)
        faulted += r.n < n
        offsets[i, :k] = relative(r.euler_deg[:k], nominal_deg[:k]) - nominal_deg[:k]
    if np.isnan(offsets).all(axis=0).any():
        raise BandError("band: every member faulted before the end of the run")
    sigma = np.asarray(fit.residual_rms_deg, dtype=float)
    tail = (1 - LEVEL) / 2
    zero = np.zeros(3)
    return Band(
        time_s=nominal.time_s,
        nominal_deg=nominal_deg,
        lo_deg=nominal_deg + mixture_quantiles(offsets, sigma, tail),
        hi_deg=nominal_deg + mixture_quantiles(offsets, sigma, 1 - tail),
        spread_lo_deg=nominal_deg + mixture_quantiles(offsets, zero, tail),
        spread_hi_deg=nominal_deg + mixture_quantiles(offsets, zero, 1 - tail),
        members=len(members),
        faulted=faulted,
        residual_rms_deg=sigma,
        undetermined=tuple(fit.undetermined),
        seed=seed,
    )


def run_members(config: RunConfig, fit: FitTable, n: int, seed: int = 0, *, nthread: int = 0) -> list[SimResult]:
    """The ensemble's closed loops of ``config`` (one threaded batch)."""
    plants = draw_plants(config.plant, fit, n, seed)
    return run_batch([dataclasses.replace(config, plant=p) for p in plants], nthread=nthread)


def band(config: RunConfig, fit: FitTable, n: int = DEFAULT_MEMBERS, seed: int = 0, *, nominal: SimResult | None = None) -> tuple[SimResult, Band]:
    """(the nominal run, its band): the nominal twin and ``n`` members; the nominal runs in the members' batch
    unless given (a batch's run is the single run's, bit for bit)."""
    if nominal is None:
        plants = draw_plants(config.plant, fit, n, seed)
        results = run_batch([config] + [dataclasses.replace(config, plant=p) for p in plants])
        nominal, members = results[0], results[1:]
    else:
        members = run_members(config, fit, n, seed)
    return nominal, band_of(nominal, members, fit, seed)


BAND_COLUMNS = tuple(f"{a}_{q}_deg" for a in ("roll", "pitch", "yaw") for q in ("p2_5", "p97_5"))


def band_table(b: Band) -> np.ndarray:
    """(n, 6) columns of :data:`BAND_COLUMNS`."""
    return np.column_stack([c for axis in range(3) for c in (b.lo_deg[:, axis], b.hi_deg[:, axis])])

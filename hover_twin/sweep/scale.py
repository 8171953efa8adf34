"""The B-scale sweep of ``hover-twin check-gains``: the same closed loop with the true B scaled by a
factor s (b and d times s, so the paper's Lambda times s), on the paper's family of initial
conditions; :func:`scale_sweep` finds the smallest and largest s for which every run still
converges (:func:`hover_twin.sweep.rows.converged`: completed, error angle below 5 deg over the last
quarter of the run). Any controller; the paper's reading of it (Lambda, condition 43) is
:mod:`hover_twin.controllers.paper_gains`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Sequence

from ..params import PAPER_ANGLES, PAPER_SCENARIOS, RunConfig
from .plan import RunSpec, SweepRequest, plan
from .runner import execute
from .settings import SweepSettings



def scaled(config: RunConfig, factor: float) -> RunConfig:
    """The plant with B times ``factor`` (b and d scaled; l and Kv kept)."""
    p = config.plant
    return dataclasses.replace(config, plant=dataclasses.replace(p, thrust_coef=p.thrust_coef * factor, drag_coef=p.drag_coef * factor))


@dataclass
class ScaleSweep:
    factors: list[float]
    converged: list[bool]
    worst_error_deg: list[float]  # max of the last-quarter error angle over the family (nan if a run faulted)
    smallest: float  # smallest factor tried with every run converged (nan if none)
    largest: float
    bracket_low: float  # largest factor below `smallest` tried that failed (nan if none)
    bracket_high: float
    runs: int


def _family(config: RunConfig, ics: str, angles: Sequence[float], scenarios: Sequence[str]):
    return [s.config for s in plan(SweepRequest(config, SweepSettings(), ics=ics, angles=angles, scenarios=scenarios))]


def scale_sweep(
    config: RunConfig,
    *,
    ics: str = "diagonal",
    angles: Sequence[float] = PAPER_ANGLES,
    scenarios: Sequence[str] = PAPER_SCENARIOS,
    coarse: Sequence[float] = tuple(2.0**e for e in range(-6, 7)),
    refine: int = 3,
    workers: int = 0,
) -> ScaleSweep:
    """Converged or not for each factor on a coarse log grid, then ``refine`` bisections (in log)
    of the bracket at each end of the converging range."""
    family = _family(config, ics, angles, scenarios)
    results: dict[float, tuple[bool, float]] = {}
    runs = 0

    def evaluate(factors: Sequence[float]) -> None:
        nonlocal runs
        factors = [f for f in factors if f not in results]
        if not factors:
            return
        specs = []
        for f in factors:
            for c in family:
                specs.append(RunSpec(len(specs), c.scenario.name, c.scenario.initial_euler_deg, 0, 0, scaled(c, f)))
        rows = execute(specs, workers=workers)
        runs += len(specs)
        by_run = {r["run"]: r for r in rows}
        per = len(family)
        for j, f in enumerate(factors):
            members = [by_run[j * per + i] for i in range(per)]
            ok = all(r["converged"] for r in members)
            worst = max(r["tail_max_error_deg"] for r in members)
            results[f] = (ok, worst)

    evaluate(list(coarse))

    def ok_factors():
        return sorted(f for f, (ok, _) in results.items() if ok)

    for _ in range(refine):
        good = ok_factors()
        if not good:
            break
        lo, hi = good[0], good[-1]
        bad_below = [f for f, (ok, _) in results.items() if not ok and f < lo]
        bad_above = [f for f, (ok, _) in results.items() if not ok and f > hi]
        new = []
        if bad_below:
            new.append(math.sqrt(lo * max(bad_below)))
        if bad_above:
            new.append(math.sqrt(hi * min(bad_above)))
        if not new:
            break
        evaluate(new)
    factors = sorted(results)
    good = ok_factors()
    smallest = good[0] if good else float("nan")
    largest = good[-1] if good else float("nan")
    below = [f for f in factors if f < smallest and not results[f][0]] if good else []
    above = [f for f in factors if f > largest and not results[f][0]] if good else []
    return ScaleSweep(
        factors=factors,
        converged=[results[f][0] for f in factors],
        worst_error_deg=[results[f][1] for f in factors],
        smallest=smallest,
        largest=largest,
        bracket_low=max(below) if below else float("nan"),
        bracket_high=min(above) if above else float("nan"),
        runs=runs,
    )

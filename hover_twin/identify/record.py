"""The ``[fit]`` table of an identification (:mod:`hover_twin.fit_table`): what a prediction band draws from."""

from __future__ import annotations

from ..fit_table import FitTable, fit_toml
from .fitting import LEVEL
from .identification import Identification, plant_toml


def fit_table_of(ident: Identification) -> FitTable:
    r = ident.result
    cov = r.covariance()
    return FitTable(
        names=tuple(r.names),
        estimate=tuple(float(v) for v in r.estimate),
        covariance=tuple(tuple(float(v) for v in row) for row in cov),
        dof=int(r.dof),
        residual_rms_deg=tuple(float(v) for v in r.rms_axis_deg),  # type: ignore[arg-type]
        undetermined=tuple(ident.undetermined),
        method=r.method,
        log=ident.log.path.name,
        level=LEVEL,
    )


def fitted_toml(ident: Identification) -> str:
    """What ``identify --out`` writes: the fitted ``[plant]`` table (and the closed loop it ran), then ``[fit]``."""
    return plant_toml(ident) + "\n" + fit_toml(fit_table_of(ident))

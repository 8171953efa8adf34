"""The ``[fit]`` table of an identification (:mod:`hover_twin.fit_table`): what a prediction band draws from."""

from __future__ import annotations

import numpy as np

from ..fit_table import FitTable, fit_toml
from .fitting import LEVEL
from .identification import Identification, plant_toml


def covariance(result) -> np.ndarray:
    """The fitted components' covariance in physical units: the reported standard errors (the largest of
    the fit's covariances, with the closed loop's resolution) with the correlation the fit reports."""
    std = np.asarray(result.std_error, dtype=float)
    corr = np.nan_to_num(np.asarray(result.correlation, dtype=float), nan=0.0)
    np.fill_diagonal(corr, 1.0)
    cov = corr * np.outer(std, std)
    return (cov + cov.T) / 2


def fit_table_of(ident: Identification) -> FitTable:
    r = ident.result
    cov = covariance(r)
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

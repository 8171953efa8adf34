"""Open-loop prediction: the logged voltages replayed on the twin over a horizon from the log's state.

Windows of the horizon's length tile the log after the lead-in; each starts from the log's state
there (the measured angles smoothed by a local cubic and their rates, as identify's first guess)
with the actuators in the state the logged voltages leave them in, and runs open loop. The error
is the twin's expected encoder reading minus the rig's, per axis, over each whole window.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..logs import FlightLog
from ..params import RateParams, RunConfig
from ..plant import DEFAULT_MODEL

DEFAULT_HORIZONS_S = (0.1, 0.5, 2.0)
LEAD_IN_S = 0.2  # as identify's: the first rows set the actuator states


@dataclass(frozen=True)
class Prediction:
    horizon_s: float
    windows: int  # over the whole log
    rms_deg: np.ndarray  # (3,) over every window
    max_deg: np.ndarray
    held_out_windows: int  # windows starting at or after from_s
    held_out_rms_deg: np.ndarray
    held_out_max_deg: np.ndarray
    faulted: int  # windows whose replay left the physical range (their rows after it not counted)


def window_periods(horizon_s: float, rates: RateParams) -> tuple[int, int]:
    """(the lead-in, one window) of a horizon, in control periods."""
    return rates.periods(LEAD_IN_S), max(1, rates.periods(horizon_s))


def predict(log: FlightLog, config: RunConfig, horizon_s: float, *, from_s: float = 0.0, model_path=DEFAULT_MODEL) -> Prediction:
    from ..identify.rollout import Windows

    lead, length = window_periods(horizon_s, config.rates)
    w = Windows(log, config, length, model_path, lead_in=lead)
    if w.count == 0:
        nan = np.full(3, np.nan)
        return Prediction(horizon_s, 0, nan, nan, 0, nan, nan, 0)
    err = w.residual_deg(config.plant, w.initial_guess())  # (W, L, 3), NaN after a fault
    held = config.rates.duration_s(w.starts) >= from_s - 1e-9

    def stats(e):
        flat = e.reshape(-1, 3)
        flat = flat[np.isfinite(flat).all(axis=1)]
        if flat.shape[0] == 0:
            return np.full(3, np.nan), np.full(3, np.nan)
        return np.sqrt(np.mean(flat**2, axis=0)), np.abs(flat).max(axis=0)

    r_all, m_all = stats(err)
    r_held, m_held = stats(err[held])
    faulted = int((~np.isfinite(err).all(axis=(1, 2))).sum())
    return Prediction(horizon_s, w.count, r_all, m_all, int(held.sum()), r_held, m_held, faulted)

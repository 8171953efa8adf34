"""Fitting the twin's plant to a recorded run (``hover-twin identify``).

One job per module:

- :mod:`.log`: read time, voltages and measured angles from a CSV (nothing else), check them;
- :mod:`.parameters`: the fittable keys, their scaling, the combinations refused (J^-1 B);
- :mod:`.rollout`: multiple shooting: windows, their start states, the compiled replay
  (:mod:`hover_twin.core.replay`), the encoders' expected reading, the residual;
- :mod:`.fitting`: least_squares in two stages, 95 % intervals from the Jacobian;
- :mod:`.report`: the printed report, Lambda and condition (43) of the fitted plant, the [plant] TOML;
- :mod:`.overlay`: the Rerun recording of measured and re-simulated angles.
"""

from __future__ import annotations

from pathlib import Path

from ..params import RunConfig
from ..plant import DEFAULT_MODEL
from .fitting import MIN_WINDOW_S, WINDOW_S, FitError, FitResult, fit, min_duration_s
from .log import LOG_COLUMNS, FlightLog, LogError, check_excitation, check_sampling, read_log
from .parameters import DEFAULT_KEYS, FITTABLE, ROLL_PITCH_KEYS, YAW_KEYS, FitKeyError, parse_keys
from .report import Identification, format_report, identification, plant_toml, relative_half_width

__all__ = [
    "DEFAULT_KEYS",
    "FITTABLE",
    "LOG_COLUMNS",
    "MAX_RELATIVE_HALF_WIDTH",
    "MIN_WINDOW_S",
    "WINDOW_S",
    "FitError",
    "FitKeyError",
    "FitResult",
    "FlightLog",
    "Identification",
    "LogError",
    "check_log",
    "fit",
    "format_report",
    "identify",
    "parse_keys",
    "plant_toml",
    "read_log",
]

MAX_RELATIVE_HALF_WIDTH = 1.0  # a 95 % interval wider than +/-100 % of the estimate: the log does not determine the key


def check_log(log: FlightLog, config: RunConfig, keys: tuple[str, ...], window_s: float = WINDOW_S) -> None:
    """LogError unless the log is sampled at the control rate, long enough, and excites what ``keys`` act on."""
    check_sampling(log, config, min_duration_s(window_s))
    check_excitation(log, config, any(k in ROLL_PITCH_KEYS for k in keys), any(k in YAW_KEYS for k in keys))


def identify(
    path: Path | FlightLog,
    config: RunConfig,
    keys: tuple[str, ...] = DEFAULT_KEYS,
    *,
    window_s: float = WINDOW_S,
    model_path=DEFAULT_MODEL,
) -> Identification:
    """Read and check the log, fit ``keys`` of ``config.plant`` to it; LogError, FitError on failure."""
    log = path if isinstance(path, FlightLog) else read_log(path)
    check_log(log, config, keys, window_s)
    result = fit(log, config, keys, window_s=window_s, model_path=model_path)
    rel = relative_half_width(result)
    worst = int(rel.argmax())
    if rel[worst] > MAX_RELATIVE_HALF_WIDTH:
        raise LogError(
            f"{log.path.name}: no excitation of {result.names[worst]}: "
            f"its 95 % interval is +/-{100 * rel[worst]:.3g} % of the estimate "
            f"{result.estimate[worst]:.4g} (the log does not determine it)"
        )
    return identification(log, config, result)

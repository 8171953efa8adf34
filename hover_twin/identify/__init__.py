"""Fitting the twin's plant to a recorded run (``hover-twin identify``).

:func:`identify_plant` (also ``hover_twin.identify_plant``) reads and checks a log, fits the chosen
``[plant]`` keys to it and gives an :class:`Identification`: the estimates with their 95 %
intervals, the fitted config, and its report::

    import hover_twin as ht

    ident = ht.identify_plant("rig-log/", ht.load_config("rig.toml"))
    print(ht.identify.format_report(ident))
    print(ht.identify.plant_toml(ident))     # the [plant] table of the fitted twin

One job per module (the logs themselves are read by :mod:`hover_twin.logs`: a CSV or a QUARC folder):

- :mod:`.log`: the checks of a log (sampling, length, excitation);
- :mod:`.parameters`: the fittable keys, their scaling, the combinations refused (J^-1 B);
- :mod:`.rollout`: multiple shooting: windows, their start states, the compiled replay
  (:mod:`hover_twin.core.open_loop`), the encoders' expected reading, the residual;
- :mod:`.fitting`: the open-loop fit: least_squares in two stages, 95 % intervals from the Jacobian;
- :mod:`.closed_loop`: the closed-loop fit of a rig's log (its controller on its references);
  :mod:`.joint`: several logs of one rig fitted together;
- :mod:`.selection`: the keys a log supports, chosen by blocked cross-validation (``keys="auto"``);
- :mod:`.identification`: the result, the printed report, Lambda and condition (43) of the fitted
  plant, the ``[plant]`` TOML;
- :mod:`.record`: the ``[fit]`` table a prediction band draws from; :mod:`.design`: the experiment
  that would shrink the intervals most;
- :mod:`.plant_fit`: what both fits' results answer (:class:`PlantFit`);
- :mod:`.overlay`: the Rerun recording of measured and re-simulated angles;
  :mod:`.blas`: one BLAS thread while the fit's linear algebra runs.
"""

from __future__ import annotations

import math
from pathlib import Path

from ..params import RunConfig
from ..plant import DEFAULT_MODEL
from .fitting import MIN_WINDOW_S, WINDOW_S, FitError, FitResult, fit, min_duration_s
from ..logs import LOG_COLUMNS, FlightLog, LogError, read_log
from .log import check_excitation, check_sampling
from .closed_loop import CLUSTER_S, ClosedLoopFit, fit_closed_loop
from .plant_fit import PlantFit
from .parameters import DEFAULT_KEYS, FITTABLE, RIG_KEYS, ROLL_PITCH_KEYS, YAW_KEYS, FitKeyError, parse_keys
from .identification import Identification, format_report, identification, plant_toml, relative_half_width, report_dict
from .selection import Selection, select

__all__ = [
    "AUTO",
    "METHODS",
    "Selection",
    "report_dict",
    "select",
    "RIG_KEYS",
    "ClosedLoopFit",
    "default_keys",
    "default_method",
    "fit_closed_loop",
    "DEFAULT_KEYS",
    "FITTABLE",
    "LOG_COLUMNS",
    "MAX_RELATIVE_HALF_WIDTH",
    "MIN_WINDOW_S",
    "WINDOW_S",
    "FitError",
    "FitKeyError",
    "FitResult",
    "PlantFit",
    "FlightLog",
    "Identification",
    "LogError",
    "check_log",
    "fit",
    "format_report",
    "identify_plant",
    "parse_keys",
    "plant_toml",
    "read_log",
]

MAX_RELATIVE_HALF_WIDTH = 1.0  # a 95 % interval wider than +/-100 % of the estimate: the log does not determine the key
METHODS = ("open-loop", "closed-loop")
AUTO = "auto"  # --fit auto: the keys chosen by blocked cross-validation


def default_method(log: FlightLog) -> str:
    """A real rig's log (a QUARC folder) is fitted in closed loop; the twin's CSV by the open-loop replay."""
    return "closed-loop" if log.source == "quarc" else "open-loop"


def default_keys(log: FlightLog) -> tuple[str, ...]:
    return RIG_KEYS if log.source == "quarc" else DEFAULT_KEYS


def check_log(log: FlightLog, config: RunConfig, keys: tuple[str, ...], window_s: float = WINDOW_S, method: str = "open-loop") -> None:
    """LogError unless the log is sampled at the control rate, long enough, and excites what ``keys`` act on."""
    if method == "closed-loop":
        if log.desired_deg is None:
            raise LogError(f"{log.path.name}: no desired angles (roll/pitch/yaw_des_deg): a closed-loop fit replays the log's references")
        check_sampling(log, config, 2 * CLUSTER_S)
    else:
        check_sampling(log, config, min_duration_s(window_s))
    check_excitation(log, config, any(k in ROLL_PITCH_KEYS for k in keys), any(k in YAW_KEYS for k in keys))


def identify_plant(
    path: Path | FlightLog,
    config: RunConfig,
    keys: tuple[str, ...] | str | None = None,
    *,
    method: str | None = None,
    window_s: float = WINDOW_S,
    fit_s: float = math.inf,
    model_path=DEFAULT_MODEL,
    progress=None,
    also: tuple[Path | FlightLog, ...] = (),
    undetermined: str = "refuse",
) -> Identification:
    """Read and check the log, fit ``keys`` of ``config.plant`` to it.

    Args:
        path: The log: a QUARC folder, the twin's CSV, or a :class:`FlightLog` already read.
        config: The twin to fit: its plant is the start and holds the keys not fitted; its
            controller is the one the rig ran (closed loop).
        keys: The ``[plant]`` keys to fit (a vector key fits each component); default
            :data:`RIG_KEYS` for a QUARC folder, :data:`DEFAULT_KEYS` else; ``"auto"``: the key set
            that predicts the log's held-out parts best (:mod:`.selection`; closed loop, one log;
            components the log leaves open are fixed and named in the selection).
        method: ``"open-loop"`` (the logged voltages replayed in windows, :mod:`.fitting`) or
            ``"closed-loop"`` (the config's controller on the log's references,
            :mod:`.closed_loop`); default: closed loop for a QUARC folder, open loop else.
        window_s: The open-loop fit's window length, s.
        fit_s: Fit only the log's first seconds (the rest is then held out for a comparison).
        model_path: The MJCF model of the twin (either method).
        progress: Called as ``progress(done, total, label)`` while ``keys="auto"`` searches.
        also: More logs of the same rig, fitted together with the first (closed loop).
        undetermined: ``"refuse"`` a key whose 95 % interval exceeds +/-100 % of its magnitude
            (LogError), or ``"drop"`` it, fit the others and list its components in
            :attr:`Identification.undetermined`.

    Returns:
        The fit (``result``: names, estimates, 95 % half widths; (m,) each for m fitted
        components), the base config and the fitted one (``fitted``), the log, and the components
        left out.

    Raises:
        LogError: The log cannot be read, is not sampled at the control rate, is too short or does
            not excite the keys, has no references for a closed-loop fit, or does not determine a
            key (``undetermined="refuse"``).
        FitKeyError: An unknown or refused key set, or ``"auto"`` without the closed-loop method.
        FitError: The fit did not converge, or its replay left the physical range at the optimum.
    """
    log = path if isinstance(path, FlightLog) else read_log(path)
    others = tuple(a if isinstance(a, FlightLog) else read_log(a) for a in also)
    method = method or default_method(log)
    keys = keys if keys is not None else default_keys(log)
    if others and method != "closed-loop":
        raise LogError(f"{log.path.name}: several logs are fitted together in closed loop only")
    if math.isfinite(fit_s):
        log, others = log.head(fit_s), tuple(o.head(fit_s) for o in others)
    if keys == AUTO:
        if method != "closed-loop" or others:
            raise FitKeyError("fit keys 'auto' selects keys by closed-loop prediction on one log: it needs the closed-loop method")
        check_log(log, config, RIG_KEYS, window_s, method)
        sel = select(log, config, progress=progress, model_path=model_path)
        fit_ = sel.best.full
        return identification(log, config, fit_, tuple(sorted(fit_.parameterization.fixed)), sel)
    for each in (log, *others):
        check_log(each, config, keys, window_s, method)
    dropped: tuple[str, ...] = ()
    while True:
        if method == "closed-loop":
            result = fit_closed_loop(log, config, keys, also=others, model_path=model_path)
        else:
            result = fit(log, config, keys, window_s=window_s, model_path=model_path)
        rel = relative_half_width(result)
        worst = int(rel.argmax())
        if rel[worst] <= MAX_RELATIVE_HALF_WIDTH:
            return identification(log, config, result, dropped)
        bad = [n for n, v in zip(result.names, rel) if v > MAX_RELATIVE_HALF_WIDTH]
        gone = {n.split("[")[0] for n in bad}
        if undetermined != "drop" or gone >= set(keys):
            raise LogError(
                f"{log.path.name}: no excitation of {', '.join(bad)}: "
                f"the 95 % interval of {result.names[worst]} is +/-{100 * rel[worst]:.3g} % of "
                f"{'its scale' if result.parameterization.magnitudes(result.estimate)[worst] != abs(result.estimate[worst]) else 'the estimate'} "
                f"(estimate {result.estimate[worst]:.4g}; the log does not determine it: leave it out of the fit keys)"
            )
        dropped += tuple(n for n in result.names if n.split("[")[0] in gone)  # a key goes with all its components
        keys = tuple(k for k in keys if k not in gone)

"""The ``[env]`` table: the weights of the environment's reward, and how a run's configuration becomes an env's."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..config import TABLES, ConfigError, build_config, check_table, read_toml
from ..params import ParameterError, RunConfig, ScenarioParams

ACTIONS = ("voltage", "virtual")


@dataclass(frozen=True)
class EnvParams:
    """The ``[env]`` table. Reward of the step that runs period k (error angle theta at t_(k+1), rad;
    V_i the applied voltages of period k):

        r_k = -(error_weight theta^2 + effort_weight sum_i V_i^2)

    minus ``termination_cost`` for every period the episode had left when it ends by a fault or
    divergence (the default exceeds the largest cost of a period with the default weights, pi^2 +
    4 * 24^2 * 1e-6 = 9.87, so ending an episode early never pays)."""

    error_weight: float = 1.0  # per rad^2
    effort_weight: float = 1e-6  # per V^2
    termination_cost: float = 10.0  # per period left

    def __post_init__(self):
        for key in ("error_weight", "effort_weight", "termination_cost"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ParameterError(f"env.{key}", f"expected a finite number >= 0, got {v!r}")
            object.__setattr__(self, key, float(v))


@dataclass(frozen=True)
class EnvOptions:
    """What an environment is built from, declared once for :class:`~hover_twin.env.HoverEnv` and
    :class:`~hover_twin.env.HoverVectorEnv`: both take these fields as their keywords (so does
    ``gymnasium.make("HoverTwin-v0", ...)``) or as one ``env_options=EnvOptions(...)``. Checked
    when the environment is built, each error naming its field.

    Attributes:
        config: A TOML file (every key optional, as for ``hover-twin run``; its ``[env]`` table
            holds the reward weights), a :class:`~hover_twin.params.RunConfig`, or None (the defaults).
        scenario: A scenario preset over the config's (``"pitch"``, ``"roll"``, ...).
        duration: The episode's length, s (its truncation).
        initial_euler_deg: (3,) the initial roll, pitch, yaw, deg.
        overrides: Any table's values over the config (``{"faults": {"sensor_delay_periods": 2}}``).
        action: ``"voltage"``: the action is the four motor voltages V1..V4, V, shape (4,) in
            [0, V_max]; ``"virtual"``: u of eq. (5), V^2, shape (3,), turned into voltages by eq. (6).
        env: Reward weights: :class:`~hover_twin.env.settings.EnvParams` or a mapping of its
            fields (over the config's ``[env]``).
        rrd: Record every episode to Rerun: the first to this path, episode i >= 1 to
            ``<stem>-<i><suffix>``; a file is complete when its episode ends, or at ``reset()`` or
            ``close()`` for an unfinished one.
        model: The MJCF file (default: the packaged one).
        render_mode: Must be None: the environment records to Rerun instead (``rrd``).
    """

    # a TOML file (every key optional, as `hover-twin run --config`; its [env] table: the reward
    # weights), a RunConfig, or None (the defaults)
    config: RunConfig | str | Path | None = None
    scenario: str | None = None  # as `hover-twin run --scenario`
    duration: float | None = None  # s, as --duration
    initial_euler_deg: Sequence[float] | None = None  # (roll, pitch, yaw), as --initial-euler
    overrides: Mapping[str, Mapping[str, Any]] | None = None  # any table's values: {"faults": {"sensor_delay_periods": 2}}
    action: str = "voltage"  # "voltage": V1..V4 (V); "virtual": u of eq. 5 (V^2), made voltages by eq. 6
    env: EnvParams | Mapping[str, Any] | None = None  # the reward weights, or some of their fields on the file's
    rrd: str | Path | None = None  # record the episodes to Rerun (episode i >= 1 to <stem>-<i><suffix>)
    model: str | Path | None = None  # the MJCF (default: the packaged one)
    render_mode: str | None = None  # Gymnasium's; the environment does not render (None only)


ENV_OPTIONS = tuple(f.name for f in dataclasses.fields(EnvOptions))


def options_of(owner: str, options: EnvOptions | None, config, keywords: Mapping[str, Any]) -> EnvOptions:
    """The options of ``owner``'s constructor: ``options`` (or the defaults) with its ``config`` (unless
    None) and its other keywords on top; an unknown keyword is a TypeError, as for any signature."""
    if options is None:
        options = EnvOptions()
    elif not isinstance(options, EnvOptions):
        raise TypeError(f"env_options: expected an EnvOptions, got {type(options).__name__}")
    unknown = sorted(set(keywords) - set(ENV_OPTIONS))
    if unknown:
        raise TypeError(f"{owner}() got an unexpected keyword argument {unknown[0]!r}; expected one of {', '.join(ENV_OPTIONS)}")
    given = {"config": config, **keywords} if config is not None else dict(keywords)
    return dataclasses.replace(options, **given) if given else options


def env_params(doc: Mapping | None, overrides: Mapping[str, Any] | None = None) -> EnvParams:
    """The validated ``[env]`` table of a parsed TOML document; errors as :class:`ConfigError`."""
    values = {**check_table("env", EnvParams, dict((doc or {}).get("env", {}))), **dict(overrides or {})}
    try:
        return EnvParams(**values)
    except ParameterError as exc:
        raise ConfigError(str(exc)) from None


def with_overrides(config: RunConfig, overrides: Mapping[str, Mapping[str, Any]]) -> RunConfig:
    """``config`` with per-table overrides (as :func:`hover_twin.config.build_config` takes them);
    a scenario ``name`` picks that preset, with the other scenario overrides on top."""
    parts = {}
    for table, fields in overrides.items():
        fields = dict(fields)
        if not fields:
            continue
        if not hasattr(config, table) or table == "env":
            raise ConfigError(f"unknown table [{table}]")
        part = getattr(config, table)
        names = {f.name for f in dataclasses.fields(part)}
        unknown = sorted(set(fields) - names)
        if unknown:
            raise ConfigError(f"unknown key {table}.{unknown[0]}; expected one of {', '.join(sorted(names))}")
        try:
            if table == "scenario" and "name" in fields:
                name = fields.pop("name")
                keep = {k: getattr(part, k) for k in ("duration", "amplitude_deg", "frequency")}
                parts[table] = ScenarioParams.preset(name, **{**keep, **fields})
            else:
                parts[table] = dataclasses.replace(part, **fields)
        except ParameterError as exc:
            raise ConfigError(str(exc)) from None
    try:
        return dataclasses.replace(config, **parts) if parts else config
    except ParameterError as exc:
        raise ConfigError(str(exc)) from None


def _toml_value(value):
    """An override as TOML holds it: tuples and arrays as lists, numpy scalars as numbers."""
    if isinstance(value, (tuple, list)):
        return [_toml_value(v) for v in value]
    if hasattr(value, "tolist"):
        return value.tolist()
    return value


def resolve(
    config: RunConfig | str | Path | None,
    overrides: Mapping[str, Mapping[str, Any]] | None,
    env: EnvParams | Mapping[str, Any] | None,
) -> tuple[RunConfig, EnvParams]:
    """The run configuration and reward weights of an environment.

    ``config``: a TOML file (as ``hover-twin run --config``; its ``[env]`` table gives the weights),
    a :class:`RunConfig`, or None for the defaults. ``overrides``: per-table values on top, as the
    command line's (``{"scenario": {"name": "roll", "duration": 5.0}}``). ``env``: the weights,
    an :class:`EnvParams` or a mapping of some of its fields (on top of the file's)."""
    overrides = {table: dict(fields) for table, fields in (overrides or {}).items()}
    env_overrides = dict(overrides.pop("env", {}))
    for table, fields in overrides.items():  # each key known and of its field's type, as in a file
        if table not in TABLES:
            raise ConfigError(f"unknown table [{table}]; expected one of {', '.join(TABLES)}")
        overrides[table] = check_table(table, TABLES[table], {k: _toml_value(v) for k, v in fields.items()})
    if isinstance(env, EnvParams):
        env_overrides.update(dataclasses.asdict(env))
    elif env is not None:
        env_overrides.update(env)
    if config is None or isinstance(config, (str, Path)):
        doc = read_toml(Path(config)) if config is not None else {}
        return build_config(doc, overrides), env_params(doc, env_overrides)
    if not isinstance(config, RunConfig):
        raise TypeError(f"config: expected a RunConfig, a TOML file path or None, got {type(config).__name__}")
    return with_overrides(config, overrides), env_params(None, env_overrides)

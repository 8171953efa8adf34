"""The one setup of :class:`~hover_twin.env.HoverEnv` and :class:`~hover_twin.env.HoverVectorEnv`:
their :class:`~hover_twin.env.settings.EnvOptions` checked and resolved, the plant, the lanes and
the recorder (no gymnasium)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..controllers.base import OUTPUT_VIRTUAL, OUTPUT_VOLTAGE
from ..params import RunConfig
from ..plant import DEFAULT_MODEL, Plant, cached_plant
from ..stepping.lanes import Lanes
from .recorder import EpisodeRecorder
from .settings import ACTIONS, EnvOptions, EnvParams, resolve


def scenario_overrides(scenario, duration, initial_euler_deg, overrides) -> dict[str, dict[str, Any]]:
    """The command line's --scenario, --duration, --initial-euler as per-table overrides, on top of ``overrides``."""
    out = {table: dict(fields) for table, fields in (overrides or {}).items()}
    if scenario is not None:
        out.setdefault("scenario", {})["name"] = scenario
    if duration is not None:
        out.setdefault("scenario", {})["duration"] = float(duration)
    if initial_euler_deg is not None:
        out.setdefault("scenario", {})["initial_euler_deg"] = tuple(float(v) for v in initial_euler_deg)
    return out


@dataclass(frozen=True)
class EnvSetup:
    """What an environment is built from, for one environment and for a vector of them alike: its
    options checked and resolved, the plant, and the lanes (one per environment) with the recorder
    of ``record_env`` when ``options.rrd`` is given."""

    options: EnvOptions
    config: RunConfig
    env_params: EnvParams
    action: str  # one of ACTIONS
    output: int  # OUTPUT_VOLTAGE or OUTPUT_VIRTUAL
    plant: Plant
    rrd: Path | None
    lanes: Lanes
    recorder: EpisodeRecorder | None

    @property
    def width(self) -> int:
        """Numbers per action."""
        return 4 if self.output == OUTPUT_VOLTAGE else 3

    @classmethod
    def build(cls, options: EnvOptions, *, num_envs: int = 1, record_env: int = 0, render_hint: str = "") -> "EnvSetup":
        """The checks in this order (each error names its keyword), then the resolved setup.
        ``render_hint``: the constructor's words after "does not render" in the render_mode error."""
        o = options
        if o.action not in ACTIONS:
            raise ValueError(f"action: expected one of {', '.join(ACTIONS)}, got {o.action!r}")
        if o.render_mode is not None:
            raise ValueError(f"render_mode: this environment does not render{render_hint}, got {o.render_mode!r}")
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs: expected a whole number >= 1, got {num_envs!r}")
        run, weights = resolve(o.config, scenario_overrides(o.scenario, o.duration, o.initial_euler_deg, o.overrides), o.env)
        output = OUTPUT_VOLTAGE if o.action == "voltage" else OUTPUT_VIRTUAL
        plant = cached_plant(run.plant, run.rates, Path(o.model) if o.model is not None else DEFAULT_MODEL)
        if isinstance(record_env, bool) or not isinstance(record_env, int) or not 0 <= record_env < num_envs:
            raise ValueError(f"record_env: expected an environment index 0..{num_envs - 1}, got {record_env!r}")
        path = Path(o.rrd) if o.rrd is not None else None
        lanes = Lanes(run, num_envs, output, plant, weights, keep_rows=path is not None)
        recorder = EpisodeRecorder(lanes, record_env, path, plant) if path is not None else None
        return cls(options, run, weights, o.action, output, plant, path, lanes, recorder)

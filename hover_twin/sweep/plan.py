"""What a sweep runs (:class:`SweepRequest`), every run of it in output order (:func:`plan`), and the
hash that ties an output file to its plan (:func:`plan_hash`)."""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass
import itertools
from typing import Any, Sequence

import numpy as np

from .. import controllers
from ..config import TABLES, ConfigError, to_toml
from ..params import PAPER_ANGLES, PAPER_SCENARIOS, ControllerParams, ParameterError, PlantParams, RunConfig, ScenarioParams
from .vary import Axis, apply
from .settings import ICS_MODES, SPREAD_KEYS, SweepSettings


@dataclass(frozen=True)
class SweepRequest:
    """A sweep's family of runs; :func:`plan` gives its runs, :func:`plan_hash` their hash.

    Each initial condition runs ``settings.samples`` plants, each with every combination of the
    ``vary`` axes, each scenario and each controller.

    Attributes:
        base: The configuration every run starts from.
        settings: The ``[sweep]`` settings (None: the defaults).
        ics: The initial conditions over ``angles``: ``"diagonal"`` (roll = pitch = yaw = a for each
            angle a) or ``"grid"`` (every (roll, pitch, yaw) of them).
        angles: Initial angles, deg (default: the paper's 5..25 deg in 5 deg steps).
        scenarios: Scenario presets run from each initial condition (default: the paper's pitch
            and roll runs); ``"custom"`` runs the base config's custom scenario.
        controllers: Controller names each run is run with (None: the base config's).
        vary: :class:`~hover_twin.sweep.vary.Axis` values (``table.field`` and its values) whose
            product each run is run over, each varied key a column of the rows.
    """

    base: RunConfig
    settings: SweepSettings | None = None  # None: the defaults
    ics: str = "diagonal"
    angles: Sequence[float] = PAPER_ANGLES
    scenarios: Sequence[str] = PAPER_SCENARIOS
    controllers: Sequence[str] | None = None
    vary: Sequence[Axis] = ()

    def __post_init__(self):
        if self.settings is None:
            object.__setattr__(self, "settings", SweepSettings())
        object.__setattr__(self, "angles", tuple(self.angles))
        object.__setattr__(self, "scenarios", tuple(self.scenarios))
        object.__setattr__(self, "controllers", tuple(self.controllers) if self.controllers else None)
        object.__setattr__(self, "vary", tuple(self.vary))

    @property
    def controller_names(self) -> tuple[str, ...]:
        """The controllers every run is run with: those named, else the config's."""
        return self.controllers or (self.base.controller.name,)


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: where it sits in the plan and its whole configuration."""

    index: int
    scenario: str
    initial_deg: tuple[float, float, float]
    ic_index: int
    sample: int
    config: RunConfig
    plan_hash: str = ""
    varied: tuple[tuple[str, Any], ...] = ()  # (key, value) of each --vary axis


def initial_conditions(mode: str, angles: Sequence[float]) -> list[tuple[float, float, float]]:
    if mode == "diagonal":
        return [(a, a, a) for a in angles]
    if mode == "grid":
        return [(r, p, y) for r in angles for p in angles for y in angles]
    raise ConfigError(f"ics: expected one of {', '.join(ICS_MODES)}, got {mode!r}", argument="ics")


def _scenario(base: ScenarioParams, name: str, initial: tuple[float, float, float]) -> ScenarioParams:
    if name == "custom":
        if base.name != "custom":
            raise ConfigError('scenarios: custom needs scenario.name = "custom" in the config (track_axis, step_deg)', argument="scenarios")
        return dataclasses.replace(base, initial_euler_deg=initial)
    common = dict(duration=base.duration, amplitude_deg=base.amplitude_deg, frequency=base.frequency)
    return ScenarioParams.preset(name, initial_euler_deg=initial, **common)


def sample_plant(nominal: PlantParams, settings: SweepSettings, rng: np.random.Generator) -> PlantParams:
    """One drawn plant: every spread key draws a factor (in SPREAD_KEYS order), used or not."""
    u = rng.uniform(-1.0, 1.0, size=len(SPREAD_KEYS)).tolist()  # Python floats into the params
    f = {k: 1.0 + getattr(settings, k) * u[i] for i, k in enumerate(SPREAD_KEYS)}
    return dataclasses.replace(
        nominal,
        thrust_coef=nominal.thrust_coef * f["thrust_coef"],
        drag_coef=nominal.drag_coef * f["drag_coef"],
        voltage_const=nominal.voltage_const * f["voltage_const"],
        arm_length=nominal.arm_length * f["arm_length"],
        inertia=tuple(j * f["inertia"] for j in nominal.inertia),
        rotor_inertia=nominal.rotor_inertia * f["rotor_inertia"],
        motor_time_constant=nominal.motor_time_constant * f["motor_time_constant"],
    )


def plan(request: SweepRequest) -> list[RunSpec]:
    """Every run of the sweep, in output order: initial condition, then sample, then the product
    of the ``vary`` axes, then scenario, then controller; each spec carries the plan's hash."""
    base, settings, vary = request.base, request.settings, request.vary
    scenarios, controllers = request.scenarios, request.controller_names
    hash_ = plan_hash(request)
    combos = [tuple(zip((a.key for a in vary), values)) for values in itertools.product(*(a.values for a in vary))]
    conditions = initial_conditions(request.ics, request.angles)
    n = settings.samples
    drawn = n > 1
    streams = np.random.SeedSequence(settings.seed).spawn(len(conditions)) if drawn else []
    specs: list[RunSpec] = []
    try:
        for ic_index, initial in enumerate(conditions):
            children = streams[ic_index].spawn(n) if drawn else [None]
            for sample, child in enumerate(children):
                plant, sensor = base.plant, base.sensor
                if child is not None:
                    rng = np.random.default_rng(child)
                    plant = sample_plant(base.plant, settings, rng)
                    seed = int(rng.integers(0, 2**63 - 1))
                    if settings.noise_seeds:
                        sensor = dataclasses.replace(base.sensor, seed=seed)
                for combo in combos:
                    for name in scenarios:
                        scenario = _scenario(base.scenario, name, initial)
                        for controller in controllers:
                            config = dataclasses.replace(
                                base, plant=plant, sensor=sensor, scenario=scenario, controller=ControllerParams(controller)
                            )
                            config = apply(config, combo)
                            specs.append(RunSpec(len(specs), name, initial, ic_index, sample, config, hash_, combo))
    except ParameterError as exc:
        raise ConfigError(str(exc)) from None
    return specs


def plan_hash(request: SweepRequest) -> str:
    """16 hex digits of the request's every input (the rows of an output file carry it; --resume checks it).

    Of the config it takes the tables the plan's runs read: every shared one and those of the plan's
    own controllers (a --vary axis is hashed with its table), so that another controller's table, or
    a controller added to the registry, leaves the hash of a plan that does not run it as it was."""
    r = request
    angles = repr(tuple(float(a) for a in r.angles))
    others = {t for e in controllers.REGISTRY if e.name not in r.controller_names for t in e.tables}
    parts = [to_toml(r.base, (t for t in TABLES if t not in others), later_at_default=False), repr(r.settings), r.ics, angles, repr(r.scenarios), repr(r.controller_names)]
    if r.vary:
        parts.append(repr(r.vary))
    text = "\n".join(parts)
    return hashlib.sha256(text.encode()).hexdigest()[:16]

"""Every run of a sweep, in output order, and the hash that ties an output file to its plan."""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass
import itertools
from typing import Any, Sequence

import numpy as np

from ..config import ConfigError, to_toml
from ..params import ControllerParams, ParameterError, PlantParams, RunConfig, ScenarioParams
from .vary import Axis, apply
from .settings import ICS_MODES, PAPER_ANGLES, PAPER_SCENARIOS, SPREAD_KEYS, SweepSettings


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
    raise ConfigError(f"--ics: expected one of {', '.join(ICS_MODES)}, got {mode!r}")


def _scenario(base: ScenarioParams, name: str, initial: tuple[float, float, float]) -> ScenarioParams:
    if name == "custom":
        if base.name != "custom":
            raise ConfigError('--scenario custom: needs scenario.name = "custom" in the config (track_axis, step_deg)')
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


def plan(
    base: RunConfig,
    settings: SweepSettings,
    *,
    ics: str = "diagonal",
    angles: Sequence[float] = PAPER_ANGLES,
    scenarios: Sequence[str] = PAPER_SCENARIOS,
    controllers: Sequence[str] | None = None,
    vary: Sequence[Axis] = (),
) -> list[RunSpec]:
    """Every run of the sweep, in output order: initial condition, then sample, then the product
    of the ``vary`` axes, then scenario, then controller (``None``: the config's); each spec
    carries the plan's hash."""
    controllers = tuple(controllers) if controllers else (base.controller.name,)
    vary = tuple(vary)
    hash_ = plan_hash(base, settings, ics, angles, scenarios, controllers, vary)
    combos = [tuple(zip((a.key for a in vary), values)) for values in itertools.product(*(a.values for a in vary))]
    conditions = initial_conditions(ics, angles)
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


def plan_hash(
    base: RunConfig,
    settings: SweepSettings,
    ics: str,
    angles: Sequence[float],
    scenarios: Sequence[str],
    controllers: Sequence[str] | None = None,
    vary: Sequence[Axis] = (),
) -> str:
    controllers = tuple(controllers) if controllers else (base.controller.name,)
    parts = [to_toml(base), repr(settings), ics, repr(tuple(float(a) for a in angles)), repr(tuple(scenarios)), repr(controllers)]
    if vary:
        parts.append(repr(tuple(vary)))
    text = "\n".join(parts)
    return hashlib.sha256(text.encode()).hexdigest()[:16]

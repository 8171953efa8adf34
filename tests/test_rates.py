"""The control rate's numbers (periods, physics steps per period, one second of periods) are worked
out in one place, RateParams, and every copy of the rate (MuJoCo's timestep, the compiled loop's
run_params, the controllers' discretisation, the drivers' chunks) is taken from there."""

import ast
import dataclasses
import math
from pathlib import Path

import pytest

from hover_twin.params import ParameterError, RateParams, RunConfig, ScenarioParams

PACKAGE = Path(__file__).resolve().parent.parent / "hover_twin"
RATE_NAMES = {"control_hz", "physics_hz"}
PERIOD_NAMES = {"control_dt", "physics_dt"}


def _name(node) -> str | None:
    """The last name of ``x``, ``a.b.x`` (None for anything else)."""
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return node.attr
    return None


def rate_arithmetic(tree: ast.AST, skip: ast.AST | None = None) -> list[tuple[int, str]]:
    """(line, what) of each computation on the rates in ``tree`` (but inside ``skip``): arithmetic with
    control_hz or physics_hz, a rate rounded, a period inverted (1 / control_dt) or two periods divided."""
    inside = {id(n) for n in ast.walk(skip)} if skip is not None else set()
    found = []
    for node in ast.walk(tree):
        if id(node) in inside:
            continue
        if isinstance(node, ast.BinOp):
            names = {_name(node.left), _name(node.right)}
            if names & RATE_NAMES:
                found.append((node.lineno, f"arithmetic on {sorted(names & RATE_NAMES)[0]}"))
            elif isinstance(node.op, ast.Div) and _name(node.right) in PERIOD_NAMES:
                if isinstance(node.left, ast.Constant) or _name(node.left) in PERIOD_NAMES:
                    found.append((node.lineno, f"a rate from {_name(node.right)}"))
        elif isinstance(node, ast.Call) and _name(node.func) in {"round", "int", "ceil", "floor"}:
            if any(_name(a) in RATE_NAMES for a in node.args):
                found.append((node.lineno, f"{_name(node.func)}() of a rate"))
    return found


def outside_rate_params(path: Path) -> list[tuple[int, str]]:
    """rate_arithmetic of a module but for the body of class RateParams (the one home)."""
    tree = ast.parse(path.read_text())
    home = next((n for n in ast.walk(tree) if isinstance(n, ast.ClassDef) and n.name == "RateParams"), None)
    return rate_arithmetic(tree, home)


def test_no_module_computes_with_the_rates_but_rate_params():
    """Periods of a duration, one second of periods, substeps, the period of a time: RateParams'
    properties and methods; no module rounds, multiplies or inverts a rate itself."""
    offenders = [
        f"{path.relative_to(PACKAGE.parent)}:{line}: {what}"
        for path in sorted(PACKAGE.rglob("*.py"))
        for line, what in outside_rate_params(path)
    ]
    assert offenders == [], "compute with config.rates' properties and methods instead:\n" + "\n".join(offenders)
    assert outside_rate_params(PACKAGE / "params.py") == [] and rate_arithmetic(ast.parse((PACKAGE / "params.py").read_text()))


@pytest.mark.parametrize(
    "source",
    [
        "n = int(round(duration * config.rates.control_hz))",
        "chunk = max(1, round(rates.control_hz))",
        "dt = 1.0 / rates.control_hz",
        "hz = 1 / config.rates.control_dt",
        "sub = rates.physics_dt / rates.control_dt",
        "k = math.ceil(t * c.rates.control_hz - 1e-9)",
        "t = k / control_hz",
    ],
)
def test_the_scan_sees_each_way_of_recomputing_a_rate(source):
    assert rate_arithmetic(ast.parse(source))


def test_the_scan_lets_uses_of_the_rates_pass():
    source = "n = rates.periods(d); t = k * rates.control_dt; s = f'{rates.control_hz:g} Hz'; x = rates.control_hz > 0"
    assert rate_arithmetic(ast.parse(source)) == []


@pytest.mark.parametrize("physics_hz, control_hz", [(1000.0, 500.0), (1200.0, 400.0), (1000.0, 250.0), (2000.0, 1000.0), (0.6, 0.3)])
def test_the_derived_numbers_are_the_ones_every_site_computed(physics_hz, control_hz):
    """The formulas the call sites had, bit for bit (runs, batches, envs and serve stay bit-identical)."""
    r = RateParams(physics_hz, control_hz)
    assert r.substeps == int(round(physics_hz / control_hz))
    assert r.periods_per_second == max(1, int(round(control_hz)))
    for duration in (0.0, 0.2, 0.5, 1.0, 1.3, 2.5, 20.0, 1e6, 1234.5678):
        assert r.period_count(duration) == duration * control_hz
        assert r.periods(duration) == int(round(duration * control_hz))
        assert r.first_period_at(duration) == math.ceil(duration * control_hz - 1e-9)
    assert r.duration_s(37) == 37 / control_hz
    assert (r.control_dt, r.physics_dt) == (1.0 / control_hz, 1.0 / physics_hz)


def test_every_copy_of_the_rate_comes_from_rate_params():
    """MuJoCo's timestep, run_params' R_DT, R_PHYSICS_DT, R_SUBSTEPS, the controllers' control period,
    the fault's first period and every driver's chunk, at a rate other than the default."""
    import numpy as np

    from hover_twin.controllers import make_controller
    from hover_twin.controllers.base import OUTPUT_VOLTAGE
    from hover_twin.core import binding, loop
    from hover_twin.core.batch import BatchRun
    from hover_twin.core.simulation import ClosedLoop
    from hover_twin.params import ControllerParams, FaultParams
    from hover_twin.plant import cached_plant
    from hover_twin.stepping.lanes import Lanes

    rates = RateParams(1200.0, 400.0)
    faults = FaultParams(motor=1, motor_efficiency=0.5, motor_fault_time=0.1)
    config = RunConfig(rates=rates, scenario=ScenarioParams(duration=0.05), faults=faults)
    plant = cached_plant(config.plant, rates)
    assert plant.model.opt.timestep == rates.physics_dt
    rp = binding.run_params(config)
    assert (rp[loop.R_DT], rp[loop.R_PHYSICS_DT], rp[loop.R_SUBSTEPS]) == (rates.control_dt, rates.physics_dt, 3)
    assert rp[loop.R_FAULT_PERIOD] == rates.first_period_at(0.1) == 40
    for name in ("paper", "lqr"):
        ctl = make_controller(dataclasses.replace(config, controller=ControllerParams(name=name)))
        assert ctl.control_dt == rates.control_dt
    assert config.n_periods == rates.periods(0.05) == 20
    assert ClosedLoop(config, plant, make_controller(config)).chunk == rates.periods_per_second == 400
    assert Lanes(config, 1, OUTPUT_VOLTAGE, plant).chunk == 400
    results = BatchRun([config]).run()
    assert results[0].n == 20 and np.all(np.isfinite(results[0].raw))


def test_a_duration_must_be_whole_periods_of_these_rates():
    RunConfig(rates=RateParams(1200.0, 400.0), scenario=ScenarioParams(duration=0.0125))
    with pytest.raises(ParameterError, match="not a whole number of control periods"):
        RunConfig(rates=RateParams(1200.0, 400.0), scenario=ScenarioParams(duration=0.0126))

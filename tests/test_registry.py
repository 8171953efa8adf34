"""The controller registry (hover_twin.controllers): every registered controller runs alone, in a
batch and in a sweep, its recording shows its own parameters and signals, and no module but the
registry and the controller's own lists it."""

from __future__ import annotations

import ast
import dataclasses
import math
import os
import typing
from pathlib import Path

import numpy as np
import pytest

from hover_twin import config as config_module
from hover_twin import params as params_module
from hover_twin import controllers, recording
from hover_twin.controllers import dispatch
from hover_twin.controllers.base import CompiledController
from hover_twin.core.batch import run_batch
from hover_twin.metrics import compute
from hover_twin.recording.layout import controller_entity
from hover_twin.controllers.policy_params import PolicyParams
from hover_twin.params import ControllerParams, ParameterError, RunConfig, ScenarioParams
from hover_twin.result import COL_CONTROLLER, ExitStatus
from hover_twin.core.simulation import simulate
from hover_twin.sweep import SweepSettings, run_sweep

PACKAGE = Path(controllers.__file__).resolve().parents[1]
SHORT = ScenarioParams(duration=1.0)
SHARED_TABLES = ("plant", "actuator", "sensor", "rates", "scenario", "controller", "disturbance", "faults")


SHIPPED_POLICY = Path(__file__).resolve().parent.parent / "scripts" / "policy" / "paper-scenarios.npz"


def _config(name: str, **scenario) -> RunConfig:
    # a controller with a file of its own (the learned policy) runs the one the repository ships
    files = {"policy": PolicyParams(str(SHIPPED_POLICY))} if name == "policy" else {}
    return RunConfig(scenario=dataclasses.replace(SHORT, **scenario), controller=ControllerParams(name), **files)


def test_the_registry_is_what_the_config_the_command_line_and_the_dispatch_accept():
    from hover_twin.cli import build_parser

    assert controllers.NAMES == tuple(e.name for e in controllers.REGISTRY) and len(set(controllers.NAMES)) == len(controllers.NAMES)
    assert ControllerParams().name == controllers.DEFAULT
    with pytest.raises(ParameterError, match=r"controller.name: expected one of " + ", ".join(controllers.NAMES)):
        ControllerParams("no-such-controller")
    parser = build_parser()
    for command in ("run", "sweep", "drive", "compare", "identify"):
        sub = parser._subparsers._group_actions[0].choices[command]
        (action,) = [a for a in sub._actions if "--controller" in a.option_strings]
        assert tuple(action.choices) == controllers.NAMES, command
    kinds = [kind for kind, _ in dispatch.CONTROLS]
    assert kinds == [m.KIND for m in controllers.modules()] + [dispatch.external.KIND]
    assert len(set(kinds)) == len(kinds)


def test_every_table_of_a_run_config_is_shared_or_one_controllers():
    """A controller's tables are RunConfig fields with a parameter dataclass; each belongs to one controller."""
    hints = typing.get_type_hints(RunConfig)
    owned = [t for e in controllers.REGISTRY for t in e.tables]
    assert len(owned) == len(set(owned)) and not set(owned) & set(SHARED_TABLES)
    assert set(f.name for f in dataclasses.fields(RunConfig)) == set(SHARED_TABLES) | set(owned)
    assert list(config_module.TABLES) == [f.name for f in dataclasses.fields(RunConfig)]
    for table in owned:
        assert dataclasses.is_dataclass(hints[table]) and config_module.TABLES[table] is hints[table]


@pytest.mark.parametrize("name", controllers.NAMES)
def test_a_registered_controller_runs_alone_in_a_batch_and_in_a_sweep(name, tmp_path):
    config = _config(name)
    ctl = controllers.make_controller(config)
    assert isinstance(ctl, CompiledController) and ctl.name == name and ctl.kind == controllers.module(name).KIND
    alone = simulate(config)
    assert alone.status is ExitStatus.COMPLETED and alone.raw.shape[0] == config.n_periods
    assert controllers.label(config).startswith(f"{name} (")
    # in a batch beside a run of another initial attitude: bit for bit the single run
    other = _config(name, initial_euler_deg=(5.0, -5.0, 0.0))
    batch = run_batch([config, other], nthread=1)
    np.testing.assert_array_equal(batch[0].raw, alone.raw)
    np.testing.assert_array_equal(batch[1].raw, simulate(other).raw)
    # in a sweep: its rows name it and hold the single run's figures (after 4 s: a 5 s run)
    longer = _config(name, duration=5.0)
    outcome = run_sweep(longer, SweepSettings(), angles=(10.0,), scenarios=("pitch",), controllers=(name,), out=tmp_path / "s.csv", workers=1)
    (row,) = outcome.rows
    single = compute(simulate(dataclasses.replace(longer, scenario=ScenarioParams.preset("pitch", duration=5.0))))
    assert row["controller"] == name and math.isfinite(single.max_error_deg)
    assert row["max_error_deg"] == single.max_error_deg


@pytest.mark.parametrize("name", controllers.NAMES)
def test_a_registered_controllers_recording_shows_its_own_parameters_signals_and_bias(name, tmp_path):
    from test_rerun import Recording, _view_names

    config = _config(name)
    result = recording.record_run(config, rrd=tmp_path / f"{name}.rrd")
    r = Recording(tmp_path / f"{name}.rrd")
    lines, flat = controllers.recorded_parameters(config)
    text = r.static_value(recording.META_PARAMETERS, "TextDocument:text")
    for line in lines:
        assert line in text
    for key, value in flat.items():
        np.testing.assert_array_equal(np.ravel(r.static_field(recording.META_PARAMETERS, key)), np.ravel(value), err_msg=key)
    groups = controllers.signal_groups(name)
    views = _view_names(tmp_path / f"{name}.rrd")
    for g in groups:
        cols = [COL_CONTROLLER + result.controller_signals.index(n) for n in g.signals]
        np.testing.assert_array_equal(r.values(controller_entity(g.key), "Scalars:scalars", len(g.signals)), result.raw[:, cols])
        assert (f"{g.title} [{g.unit}]" if g.unit else g.title) in views
        assert len(g.series_names) == len(g.signals)
    own = {g.key for g in groups}
    for other in controllers.NAMES:
        for g in controllers.signal_groups(other):
            if g.key not in own:
                assert controller_entity(g.key) not in r.entities(), (name, other, g.key)
    bias = r.values(recording.VOLTAGE_REF, "Scalars:scalars", 2)[0]
    np.testing.assert_array_equal(bias, [controllers.bias_voltage(config), config.actuator.max_voltage])


def _listings(path: Path, names: set[str], modules: set[str]) -> list[str]:
    """Where a module names a controller: a string equal to a registered name, an import of a
    controller's module, or ``controllers.<module>``."""
    found = []
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in names:
            found.append(f"{path.name}:{node.lineno}: the string {node.value!r}")
        elif isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            tail = mod.split(".")[-1]
            if (tail in modules and "controllers" in mod.split(".") or node.level == 1 and tail in modules and path.parent.name == "controllers"):
                found.append(f"{path.name}:{node.lineno}: imports {mod}")
            if mod.endswith("controllers") or mod == "" and path.parent.name == "controllers":
                found += [f"{path.name}:{node.lineno}: imports {a.name}" for a in node.names if a.name in modules]
        elif isinstance(node, ast.Import):
            found += [f"{path.name}:{node.lineno}: imports {a.name}" for a in node.names if a.name.split(".")[-1] in modules and "controllers" in a.name]
        elif isinstance(node, ast.Attribute) and node.attr in modules and isinstance(node.value, ast.Name) and node.value.id == "controllers":
            found.append(f"{path.name}:{node.lineno}: controllers.{node.attr}")
    return found


def test_no_module_lists_a_controller_but_the_registry_and_its_own():
    """Adding a controller is its module and its entry: nothing else in the package names one."""
    names = set(controllers.NAMES)
    modules = {e.module for e in controllers.REGISTRY} | {e.params for e in controllers.REGISTRY if e.params}
    # a controller's room: its module NAME.py and its NAME_*.py (its tables NAME_params.py, the paper's NAME_gains.py)
    rooms = tuple(f"{e.module}_" for e in controllers.REGISTRY)
    own = {PACKAGE / "controllers" / "__init__.py"} | {
        path for path in (PACKAGE / "controllers").glob("*.py") if path.stem in modules or path.stem.startswith(rooms)
    }
    assert {PACKAGE / "controllers" / f"{e.params}.py" for e in controllers.REGISTRY if e.params} <= own
    found = [hit for path in sorted(PACKAGE.rglob("*.py")) if path not in own for hit in _listings(path, names, modules)]
    assert found == []


def test_the_listing_check_finds_a_listing():
    """The check above is not vacuous: the code it replaced is caught."""
    import tempfile

    names = set(controllers.NAMES)
    modules = {e.module for e in controllers.REGISTRY} | {e.params for e in controllers.REGISTRY if e.params}
    samples = [
        'def label(c):\n    if c.controller.name == "lqr":\n        return "LQR"\n',
        "from ..controllers.lqr import LqrController\n",
        "from ..controllers.paper_params import input_gain_mismatch\n",
        "from . import external, lqr, paper\n",
        'CONTROLLERS = ("paper", "lqr")\n',
    ]
    with tempfile.TemporaryDirectory() as folder:
        for i, source in enumerate(samples):
            path = Path(folder) / "controllers" / f"m{i}.py"
            path.parent.mkdir(exist_ok=True)
            path.write_text(source)
            assert _listings(path, names, modules), source


HOLD_PARAMS = '''"""The extension test's controller's table, [hold]: light (no numba), as every controller's tables."""

from dataclasses import dataclass

from ..param_checks import finite_nonneg


@dataclass(frozen=True)
class HoldParams:
    voltage_V: float = 3.5  # every motor's voltage

    def __post_init__(self):
        finite_nonneg("hold.voltage_V", self.voltage_V)


TABLES = {"hold": HoldParams}
'''

HOLD_MODULE = '''"""A controller for the extension test: every motor at the voltage of its table [hold]."""

import numpy as np
from .. import _jit  # noqa: F401
from numba import njit

from .base import OUTPUT_VOLTAGE, CompiledController, SignalGroup

KIND = 7
SIGNAL_GROUPS = (SignalGroup("hold", "Held voltage", ("hold_V",), "V"),)


@njit(cache=True)
def control(params, state, q_meas, q_des, cmd, internals):
    for i in range(4):
        cmd[i] = params[0]
    internals[0] = params[0]


class HoldController(CompiledController):
    name = "hold"
    kind = KIND
    output = OUTPUT_VOLTAGE
    internal_names = ("hold_V",)

    def __init__(self, voltage_V):
        self.params = np.array([voltage_V])
        self.reset()

    def initial_state(self):
        return np.zeros(1)


def make(config):
    return HoldController(config.hold.voltage_V)


def label(config):
    return f"every motor held at {config.hold.voltage_V:g} V"


def recorded_parameters(config):
    return [f"- controller: every motor held at {config.hold.voltage_V:g} V"], {"hold_V": config.hold.voltage_V}


def bias_voltage(config):
    return config.hold.voltage_V
'''

HOLD_CHECK = '''
import csv, dataclasses, math, sys, tomllib
from pathlib import Path
import numpy as np
from hover_twin import controllers
from hover_twin.cli import main
from hover_twin.config import ConfigError, build_config, load_config, to_toml
from hover_twin.core.batch import run_batch
from hover_twin.params import RunConfig
from hover_twin.recording import record_run
from hover_twin.core.simulation import simulate
from hover_twin.sweep import SweepRequest, run_sweep
from hover_twin.sweep.plan import plan_hash

def csv_rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))

assert controllers.NAMES[-1] == "hold", controllers.NAMES
# its table is a table of the config file (at the end of the config's text) and a field of RunConfig
Path("hold.toml").write_text('[controller]\\nname = "hold"\\n\\n[hold]\\nvoltage_V = 7.5\\n')
config = load_config(Path("hold.toml"), {"scenario": {"duration": 0.5}})
assert config.hold.voltage_V == 7.5 and RunConfig().hold.voltage_V == 3.5
text = to_toml(config)
assert text.endswith("[hold]\\nvoltage_V = 7.5\\n") and build_config(tomllib.loads(text)) == config
try:
    load_config(None, {"hold": {"voltage_V": -1.0}})
    raise AssertionError("a negative voltage was accepted")
except ConfigError as exc:
    assert str(exc).startswith("hold.voltage_V: expected a finite number >= 0"), exc
# alone and in a batch: the table's voltage on every motor
alone = simulate(config)
assert alone.status.value == "completed" and np.all(alone.voltage_V == 7.5), alone.voltage_V[:2]
other = dataclasses.replace(config, hold=dataclasses.replace(config.hold, voltage_V=5.0))
batch = run_batch([config, other], nthread=1)
assert np.array_equal(batch[0].raw, alone.raw) and np.all(batch[1].voltage_V == 5.0)
# in a sweep: its row, the paper's own columns NaN
outcome = run_sweep(config, angles=(5.0,), scenarios=("pitch",), workers=1)
(row,) = outcome.rows
assert row["controller"] == "hold" and row["min_voltage_V"] == row["max_voltage_V"] == 7.5, row
assert all(math.isnan(row[f"lambda_{i}"]) for i in (1, 2, 3)), row
record_run(config, rrd=sys.argv[1])
# from the command line: the file's table, the default table, a sweep varying the table's key
assert main(["run", "--config", "hold.toml", "--duration", "0.5", "--csv", "run.csv"]) == 0
rows = csv_rows("run.csv")
assert rows and all(float(r[f"V{i}"]) == 7.5 for r in rows for i in (1, 2, 3, 4))
assert main(["run", "--controller", "hold", "--duration", "0.5", "--csv", "default.csv"]) == 0
assert all(float(r["V1"]) == 3.5 for r in csv_rows("default.csv"))
assert main(["sweep", "--config", "hold.toml", "--duration", "0.5", "--angles", "5", "--scenario", "pitch",
             "--vary", "hold.voltage_V=6,7", "--out", "sweep.csv", "--workers", "1"]) == 0
swept = csv_rows("sweep.csv")
assert sorted((float(r["hold.voltage_V"]), float(r["max_voltage_V"])) for r in swept) == [(6.0, 6.0), (7.0, 7.0)], swept
print("paper plan", plan_hash(SweepRequest(RunConfig())))
print("lqr plan", plan_hash(SweepRequest(RunConfig(), controllers=("lqr",))))
'''


def _package_with_hold(tmp_path: Path, registry_edit=None) -> Path:
    """A copy of the package with the hold controller's two modules and its one registry entry
    (``registry_edit``: a further change of the registry's text, for the check of this test)."""
    import shutil

    root = Path(controllers.__file__).resolve().parents[2]
    copy = tmp_path / "copy"
    shutil.copytree(root / "hover_twin", copy / "hover_twin", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(root / "models", copy / "models")
    (copy / "hover_twin" / "controllers" / "hold.py").write_text(HOLD_MODULE)
    (copy / "hover_twin" / "controllers" / "hold_params.py").write_text(HOLD_PARAMS)
    registry = copy / "hover_twin" / "controllers" / "__init__.py"
    text = registry.read_text()
    anchor = '    ControllerEntry("policy", "policy", "a learned MLP policy ([policy] weights = FILE.npz)", params="policy_params"),\n'
    assert anchor in text
    text = text.replace(anchor, anchor + '    ControllerEntry("hold", "hold", "every motor at one voltage", params="hold_params"),\n')
    registry.write_text(registry_edit(text) if registry_edit else text)
    return copy


def _hold_env(copy: Path, tmp_path: Path) -> dict:
    return {**os.environ, "PYTHONPATH": str(copy), "NUMBA_CACHE_DIR": str(tmp_path / "numba")}


def _run_hold_check(copy: Path, tmp_path: Path):
    import subprocess
    import sys

    work = tmp_path / "work"
    work.mkdir(exist_ok=True)
    return subprocess.run(
        [sys.executable, "-c", HOLD_CHECK, str(tmp_path / "hold.rrd")], cwd=work, env=_hold_env(copy, tmp_path), capture_output=True, text=True, timeout=900
    )


def test_adding_a_controller_is_its_modules_and_its_entry(tmp_path):
    """A copy of the package with the new controller's modules (its compiled law; its table [hold]) and
    one registry entry, nothing else changed: the new controller runs alone, in a batch, in a sweep,
    recorded and from the command line with its table's voltage on the motors, and the plan hash of a
    sweep that does not run it stays as it was."""
    import subprocess
    import sys

    from hover_twin.sweep import SweepRequest
    from hover_twin.sweep.plan import plan_hash

    copy = _package_with_hold(tmp_path)
    proc = _run_hold_check(copy, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"paper plan {plan_hash(SweepRequest(RunConfig()))}" in proc.stdout
    assert f"lqr plan {plan_hash(SweepRequest(RunConfig(), controllers=('lqr',)))}" in proc.stdout
    from test_rerun import Recording

    r = Recording(tmp_path / "hold.rrd")
    np.testing.assert_array_equal(r.values(controller_entity("hold"), "Scalars:scalars", 1)[:, 0], 7.5)
    assert r.static_field(recording.META_PARAMETERS, "hold_V") == 7.5
    assert "[hold]\nvoltage_V = 7.5" in r.static_value(recording.META_CONFIG, "TextDocument:text")
    # a KIND that another compiled controller has is refused at import, naming both
    hold = copy / "hover_twin" / "controllers" / "hold.py"
    hold.write_text(HOLD_MODULE.replace("KIND = 7", "KIND = 2"))
    clash = subprocess.run(
        [sys.executable, "-c", "import hover_twin.controllers.dispatch"], cwd=tmp_path, env=_hold_env(copy, tmp_path), capture_output=True, text=True, timeout=300
    )
    assert clash.returncode != 0 and "share a KIND" in clash.stderr and "hold 2" in clash.stderr and "external 2" in clash.stderr


def test_a_config_table_is_a_registered_controllers():
    """RunConfig's controller tables are the registry's, in the order of the config text plan hashes
    pin; a table claimed twice, or placed after a table that is not shared, is refused."""
    assert list(config_module.TABLES) == list(params_module.TABLE_TYPES)
    for e in controllers.REGISTRY:
        for table, cls in e.table_types.items():
            assert config_module.TABLES[table] is cls and isinstance(getattr(RunConfig(), table), cls)
    order = list(controllers.config_tables(params_module.SHARED_TABLES))
    assert order == ["plant", "estimates", "gains", "actuator", "sensor", "rates", "scenario", "controller", "lqr", "disturbance", "faults", "policy"]
    with pytest.raises(ValueError, match="belongs to one controller"):
        controllers.config_tables({**params_module.SHARED_TABLES, "lqr": object})
    with pytest.raises(ValueError, match="is not a shared table"):
        controllers.config_tables({"plant": object})

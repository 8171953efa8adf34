"""The package's errors: one root (hover_twin.HoverTwinError) under every exception class it defines,
library messages that name the Python argument or config key (never a command-line flag), and the
command line that prints the same one line with its flag."""

from __future__ import annotations

import ast
import importlib
import inspect
import os
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import pytest
from scipy.io import savemat

import hover_twin
from hover_twin import HoverTwinError
from hover_twin.cli import main
from hover_twin.cli.common import one_line

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "hover_twin"

# exception classes of the package that are not errors of the twin, and why
NOT_UNDER_THE_ROOT = {
    # SIGTERM as an interrupt: a KeyboardInterrupt by design, so that `except Exception` (and the root) never catches it
    "hover_twin.signals.Terminate",
    # private control flow of the serve output process (leave the outputs unpublished); never leaves its main
    "hover_twin.realtime.output_process._Abandon",
}

# the built-in each error keeps deriving from, so that a caller's `except ValueError` (etc.) still catches it
BUILTIN_BASES = {
    "hover_twin.config.ConfigError": ValueError,
    "hover_twin.param_checks.ParameterError": ValueError,
    "hover_twin.logs.flight.LogError": ValueError,
    "hover_twin.identify.parameters.FitKeyError": ValueError,
    "hover_twin.fit_table.FitTableError": ValueError,
    "hover_twin.band.BandError": ValueError,
    "hover_twin.recording.transport.RecordingError": ValueError,
    "hover_twin.realtime.output_process.OutputRefused": ValueError,
    "hover_twin.realtime.packets.AddressError": ValueError,
    "hover_twin.files.OutputError": OSError,
    "hover_twin.files.WriteFailed": OSError,
    "hover_twin.realtime.client.ServerSilent": TimeoutError,
    "hover_twin.plant.ModelError": RuntimeError,
    "hover_twin.identify.fitting.FitError": RuntimeError,
}


def package_exception_classes() -> dict[str, type]:
    """Every exception class defined in a module of the package, by its qualified name."""
    found = {}
    for info in pkgutil.walk_packages(hover_twin.__path__, "hover_twin."):
        if info.name.endswith("__main__"):  # importing it runs the command
            continue
        module = importlib.import_module(info.name)
        for name, value in vars(module).items():
            if inspect.isclass(value) and issubclass(value, BaseException) and value.__module__ == info.name:
                found[f"{info.name}.{name}"] = value
    return found


def test_every_exception_class_of_the_package_derives_from_the_root():
    classes = package_exception_classes()
    assert len(classes) >= 20, sorted(classes)  # the walk found them (20 error classes when this was written)
    assert NOT_UNDER_THE_ROOT <= set(classes), "a stated exception is gone: drop it from the list"
    outside = sorted(name for name, cls in classes.items() if not issubclass(cls, HoverTwinError) and name not in NOT_UNDER_THE_ROOT)
    assert outside == [], f"exception classes without hover_twin.HoverTwinError as a base: {outside}"
    for name, builtin in BUILTIN_BASES.items():
        assert issubclass(classes[name], builtin), f"{name} no longer derives from {builtin.__name__}: a caller's except breaks"
    assert hover_twin.HoverTwinError is hover_twin.errors.HoverTwinError and "HoverTwinError" in hover_twin.__all__


def test_the_root_loads_nothing_heavy():
    code = "import sys, hover_twin.errors; print(' '.join(m for m in ('numpy', 'numba', 'mujoco', 'scipy') if m in sys.modules))"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60, check=True).stdout
    assert out.strip() == ""


# ------------------------------------------------------------------ no command-line wording outside cli/

FLAG = re.compile(r"(?<![\w-])--[a-z][\w-]*")
# A flag may stand in a whole command line for the user to type, named by its program (a recipe such
# as "write one with hover-twin identify --out FITTED.toml", or Rerun's own "rerun --web-viewer"):
# that is not the call's argument said as a flag.
COMMAND_LINE = re.compile(r"\b(hover-twin|rerun) ")
STATED = {
    # identify's printed report (not an error) says which command prints the same figures
    ("hover_twin/controllers/paper_params.py", "the paper's gain condition (43) with the identified plant (as check-gains --no-sweep):"),
}


def flag_strings(path: Path) -> list[tuple[int, str]]:
    """(line, text) of every string constant of a module (f-strings' parts too; docstrings aside) that names a flag."""
    tree = ast.parse(path.read_text())
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                docstrings.add(id(first.value))
    found = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Constant) and isinstance(node.value, str)) or id(node) in docstrings:
            continue
        for match in FLAG.finditer(node.value):
            if not COMMAND_LINE.search(node.value[: match.start()]):
                found.append((node.lineno, node.value))
                break
    return found


def test_no_library_message_names_a_command_line_flag():
    """Outside hover_twin/cli/ a message (a raise's text, a label given to an output, a label's
    default) names the argument or config key a Python caller wrote; the command line adds its flag.
    Every string constant is scanned (not only those in a raise: a message is often built first)."""
    offending = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        if rel.startswith("hover_twin/cli/"):
            continue
        offending += [f"{rel}:{line}: {text!r}" for line, text in flag_strings(path) if (rel, text) not in STATED]
    assert offending == [], "\n".join(offending)
    for rel, text in STATED:  # each stated exception still exists (else drop it)
        assert text in (ROOT / rel).read_text(), (rel, text)


def test_the_scan_sees_a_flag_in_a_raise_and_in_a_label(tmp_path):
    module = tmp_path / "m.py"
    module.write_text(
        'def f(path, flag: str = "--csv"):\n'
        '    """Docstrings may say --csv."""\n'
        '    raise ValueError(f"--config: no such file: {path}")\n'
        'HINT = "write one with hover-twin identify --out FITTED.toml"\n'
    )
    assert [line for line, _ in flag_strings(module)] == [1, 3]


# ---------------------------------------------------------------------- a Python caller catches the root

BAD_XML = "<mujoco><worldbody><body name='a'><geom type='sphere' size='x'/></body></worldbody></mujoco>"


def test_a_python_caller_catches_a_bad_config_model_log_and_keys(tmp_path):
    from hover_twin.plant import build_plant

    bad = tmp_path / "bad.toml"
    bad.write_text("[plant]\ninertia = [1, 2]\n")
    with pytest.raises(HoverTwinError, match=r"^plant\.inertia: ") as err:
        hover_twin.load_config(bad)
    assert isinstance(err.value, ValueError) and "--" not in str(err.value)

    with pytest.raises(HoverTwinError, match="^config: no such file: ") as err:
        hover_twin.load_config(tmp_path / "none.toml")
    assert err.value.argument == "config"

    model = tmp_path / "bad.xml"
    model.write_text(BAD_XML)
    cfg = hover_twin.RunConfig()
    with pytest.raises(HoverTwinError) as err:
        build_plant(cfg.plant, cfg.rates, model)
    text = str(err.value)
    assert isinstance(err.value, RuntimeError) and err.value.argument == "model"
    # MuJoCo's own message, every line of it on one line, and chained for a caller that wants it
    assert text.startswith(f"model: cannot parse {model}: XML Error: bad format in attribute 'size'; Element 'geom', line 1"), text
    assert "\n" not in text and isinstance(err.value.__cause__, ValueError) and "Element 'geom'" in str(err.value.__cause__)

    log = tmp_path / "rig"
    log.mkdir()
    savemat(log / "sample_data_roll.mat", {"data": [[0.0, 1.0]]})
    with pytest.raises(HoverTwinError) as err:
        hover_twin.read_log(log)
    assert isinstance(err.value, ValueError) and "--" not in str(err.value)

    with pytest.raises(HoverTwinError, match="^fit keys: unknown or unfittable key 'mass'") as err:
        hover_twin.identify.parse_keys("mass")
    assert isinstance(err.value, ValueError)

    from hover_twin.realtime.packets import parse_address

    with pytest.raises(HoverTwinError, match="^server: expected a port 0..65535") as err:
        parse_address("localhost:99999", "server")
    assert isinstance(err.value, ValueError)

    with pytest.raises(HoverTwinError, match=r"^out: expected a \.parquet or \.csv path") as err:
        hover_twin.run_sweep(cfg, hover_twin.SweepSettings(), angles=(5,), out=tmp_path / "s.txt")
    assert isinstance(err.value, OSError)


def test_the_command_line_says_the_flag(tmp_path):
    from hover_twin.identify.parameters import FitKeyError

    assert one_line(FitKeyError("fit keys: a key is listed twice: x,x")) == "--fit: a key is listed twice: x,x"
    assert one_line("out /tmp/s.csv.part: No space left on device", "out") == "--out /tmp/s.csv.part: No space left on device"
    # a config key is not an argument: "fit: ..." of a [fit] table stays as it is
    from hover_twin.config import ConfigError

    assert one_line(ConfigError("fit: expected a table [fit]")) == "fit: expected a table [fit]"


@pytest.mark.parametrize(
    "args,line",
    [
        (["run", "--model", "BAD"], "--model: cannot parse BAD: XML Error: bad format in attribute 'size'; Element 'geom', line 1"),
        (["run", "--config", "NONE"], "--config: no such file: NONE"),
        (["sweep", "--angles", "a:b"], "--angles: expected START:STOP:STEP"),
        (["sweep", "--vary", "plant.nope=1,2"], "--vary: unknown key plant.nope"),
        (["sweep", "--vary", "plant.thrust_coef=[true]"], "--vary plant.thrust_coef: expected a number, got a boolean"),
        (["sweep", "--scenario", "custom"], '--scenario: custom needs scenario.name = "custom"'),
        (["sweep", "--out", "S.txt"], "--out: expected a .parquet or .csv path"),
    ],
    ids=lambda a: " ".join(a) if isinstance(a, list) else None,
)
def test_the_command_line_prints_the_library_error_with_its_flag(args, line, tmp_path, capsys):
    paths = {"BAD": tmp_path / "bad.xml", "NONE": tmp_path / "none.toml", "S.txt": tmp_path / "s.txt"}
    paths["BAD"].write_text(BAD_XML)
    args = [str(paths.get(a, a)) for a in args]
    line = line.replace("BAD", str(paths["BAD"])).replace("NONE", str(paths["NONE"]))
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"hover-twin: error: {line}"), err

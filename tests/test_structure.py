"""The package's layout rules that no other test would notice breaking."""

import ast
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "hover_twin"


def test_every_module_with_cached_compiled_code_sets_the_cache_folder_first():
    """numba reads its cache folder when a function is decorated: a module that defines a cached
    function imports hover_twin._jit before its first definition (else its machine code could
    land in, or be loaded from, a cache that does not match the sources)."""
    for path in sorted(PACKAGE.rglob("*.py")):
        text = path.read_text()
        if "cache=True" not in text or path.name == "_jit.py":
            continue
        first_cached = next(i for i, line in enumerate(text.splitlines(), start=1) if "cache=True" in line)
        imports = [n.lineno for n in ast.parse(text).body if isinstance(n, ast.ImportFrom) and any(a.name == "_jit" for a in n.names)]
        assert imports, f"{path.relative_to(ROOT)} defines cached compiled functions without importing hover_twin._jit"
        assert imports[0] < first_cached, path


def test_the_entry_point_module_is_light():
    """The console script imports hover_twin.cli before it can install its signal handling:
    that import must not load the heavy libraries (their import is where a signal used to end in
    a traceback)."""
    code = "import sys, hover_twin.cli; print(' '.join(m for m in ('numpy', 'numba', 'mujoco', 'scipy') if m in sys.modules))"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60, check=True).stdout
    assert out.strip() == ""


DRIVERS = ("stepping", "sweep", "env", "cli", "recording", "realtime", "identify", "compare")


def test_the_core_imports_no_driver():
    """The drivers sit on the core and beside each other: nothing in hover_twin/core or
    hover_twin/controllers (nor the plant or the parameters) imports a driver, at module level or
    inside a function (the B-scale sweep of check-gains is the sweep's, not the paper's module)."""
    below = [*sorted((PACKAGE / "core").glob("*.py")), *sorted((PACKAGE / "controllers").glob("*.py")),
             PACKAGE / "plant.py", PACKAGE / "params.py", PACKAGE / "config.py"]  # fmt: skip
    for path in below:
        level = 2 if path.parent.name in ("core", "controllers") else 1
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == level and node.module:
                assert node.module.split(".")[0] not in DRIVERS, f"{path.relative_to(ROOT)}:{node.lineno} imports {node.module}"


def test_run_bookkeeping_is_written_once():
    """Status, messages and events of a run (core.status: RunLog, outcome, interrupted): no driver
    words them itself, so they cannot drift apart."""
    phrases = ("a motor reached V_max = {", "interrupted at t = {", "MuJoCo: {", "{status.value}: {message}", "time_fault(")
    for path in sorted(PACKAGE.rglob("*.py")):
        if path == PACKAGE / "core" / "status.py":
            continue
        text = path.read_text()
        for phrase in phrases[:4]:
            assert phrase not in text, f"{path.relative_to(ROOT)} words {phrase!r} itself (core.status.RunLog does)"
        if path != PACKAGE / "stepping" / "lanes.py":  # the env checks MuJoCo's clock every C periods, through Lanes.clock_fault
            assert phrases[4] not in text, f"{path.relative_to(ROOT)} checks MuJoCo's clock itself (core.status.outcome does)"


def test_the_paper_family_is_written_once():
    """The paper's initial angles and scenarios live in hover_twin.params; the sweep, check-gains
    and the command's defaults are those."""
    import inspect

    from hover_twin import params
    from hover_twin.cli import build_parser
    from hover_twin.controllers import paper_gains as gains
    from hover_twin.sweep.scale import scale_sweep
    from hover_twin.sweep import SweepRequest, parse_angles

    for path in sorted(PACKAGE.rglob("*.py")):
        if path != PACKAGE / "params.py":
            assert "(5.0, 10.0, 15.0, 20.0, 25.0)" not in path.read_text(), path
    args = build_parser().parse_args(["sweep"])
    assert parse_angles(args.angles) == params.PAPER_ANGLES
    for function in (scale_sweep, SweepRequest):
        defaults = inspect.signature(function).parameters
        assert defaults["angles"].default is params.PAPER_ANGLES and defaults["scenarios"].default is params.PAPER_SCENARIOS
    assert inspect.signature(gains.analyse).parameters["worst_initial_deg"].default == (max(params.PAPER_ANGLES),) * 3


def test_the_observation_and_reward_live_in_the_stepping_layer():
    """The observation layout, observe and reward are hover_twin.stepping's (stepping/observation.py,
    stepped by stepping/period.py), the layer the env and the real-time server stand on, not the
    core's; and the package has one vector module (the vector env)."""
    words = ("def observe", "def reward", "O_OBS", "O_REWARD", "W_ERROR", "N_OBS")
    for path in sorted((PACKAGE / "core").glob("*.py")):
        text = path.read_text()
        for word in words:
            assert word not in text, f"{path.relative_to(ROOT)} holds {word!r} (the observation and reward live in hover_twin/stepping)"
    assert [p.relative_to(ROOT) for p in PACKAGE.rglob("vector*.py")] == [Path("hover_twin/env/vector_env.py")]
    from hover_twin.stepping import observation, period

    assert period.observe is observation.observe and period.reward is observation.reward
    assert observation.N_OBS == 12 and observation.N_OUT == observation.O_REWARD + 1


def test_the_compiled_env_side_imports_without_gymnasium():
    """serve steps the twin through the env's compiled side without the ``env`` extra: with gymnasium
    not importable, hover_twin.stepping (period, observation, lanes) and the real-time server import,
    and naming a Gymnasium class says how to install the extra."""
    code = """
import sys
sys.modules["gymnasium"] = None  # import gymnasium raises ImportError
import hover_twin.stepping.lanes, hover_twin.stepping.observation, hover_twin.stepping.period, hover_twin.realtime.server
import hover_twin.env
for name in ("HoverEnv", "HoverVectorEnv"):
    try:
        getattr(hover_twin.env, name)
    except ImportError as exc:
        print(exc)
print(sorted(m for m in sys.modules if m.startswith("gymnasium")))
"""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120, check=True).stdout
    message = "hover_twin.env needs gymnasium >= 1.0: pip install 'hover-twin[env]'"
    assert out.splitlines() == [message, message, "['gymnasium']"]  # the blocked entry only


# A function-level import is for what a plain run never loads (an optional extra, rerun, pyarrow, a
# command's own machinery); these places import lazily for another reason, said here.
LAZY_BY_DESIGN = {
    "cli": "every subcommand's parser is built for any command: a subcommand imports its machinery when it runs",
    "signals.py": "installed before the heavy imports",
    "params.py": "the schema stays light (no numpy) for the command line and the public API",
    "config.py": "as params.py",
    "inertia.py": "as params.py: PlantParams checks its inertia with it",
    "controllers/paper_params.py": "a controller's tables stay light (no numpy, no numba): reading a config imports them",
    "controllers/policy_params.py": "as paper_params.py",
}
LAZY_CYCLES = {
    ("controllers/base.py", "hover_twin.controllers.dispatch"): "dispatch imports every controller module, each of which imports base",
}
LAZY_PLATFORM = {"fcntl"}  # Linux only; the code runs without it


def _function_level_imports(path: Path):
    """(line, absolute module) of every import inside a function of ``path``."""
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts)
    if path.name == "__init__.py":
        package = package.rsplit(".", 1)[0] + ".__init__"
    for fn in ast.walk(ast.parse(path.read_text())):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for node in ast.walk(fn):
            if isinstance(node, ast.Import):
                yield from ((node.lineno, a.name) for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level == 0:
                    yield node.lineno, node.module
                    continue
                base = package.split(".")[: -node.level]
                module = ".".join(base + ([node.module] if node.module else []))
                for a in node.names:  # `from . import sub` imports the submodule
                    sub = f"{module}.{a.name}"
                    yield node.lineno, sub if (ROOT / Path(*sub.split("."))).with_suffix(".py").exists() else module


def test_a_function_level_import_is_of_what_a_plain_run_never_loads():
    """Imports sit at the top of a module, except for what a plain `hover-twin run` never loads
    (there a lazy import keeps the run's start-up short) and the reasons listed above."""
    code = "import sys; from hover_twin.cli import main; main(['run', '--duration', '1']); print('MODULES', *sorted(sys.modules))"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600, check=True).stdout
    loaded = set(out.split("MODULES")[-1].split())
    assert {"hover_twin.core.simulation", "numba", "mujoco"} <= loaded
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).as_posix()
        if rel.split("/")[0] in LAZY_BY_DESIGN or rel in LAZY_BY_DESIGN:
            continue
        for line, module in _function_level_imports(path):
            if module in loaded and (rel, module) not in LAZY_CYCLES and module not in LAZY_PLATFORM:
                found.append(f"{rel}:{line} imports {module} inside a function")
    assert found == []


def test_no_module_but_the_command_line_imports_the_command_line():
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.relative_to(PACKAGE).parts[0] in ("cli", "__main__.py"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and "cli" in node.module.split(".") and node.level > 0:
                raise AssertionError(f"{path.relative_to(ROOT)}:{node.lineno} imports {node.module}")


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_a_function_level_import_is_of_what_importing_its_module_does_not_load():
    """A module that, once imported, has already loaded M gains nothing by importing M inside a
    function: such an import goes to the top (the command line included)."""
    import concurrent.futures

    files = [p for p in sorted(PACKAGE.rglob("*.py")) if list(_function_level_imports(p))]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}

    def loaded_by(path: Path) -> set[str]:
        code = f"import sys, {_module_name(path)}; print(*sorted(sys.modules))"
        return set(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300, check=True).stdout.split())

    with concurrent.futures.ThreadPoolExecutor(4) as pool:
        loaded = dict(zip(files, pool.map(loaded_by, files)))
    found = [
        f"{path.relative_to(PACKAGE).as_posix()}:{line} imports {module} inside a function"
        for path in files
        for line, module in _function_level_imports(path)
        if module in loaded[path] and (path.relative_to(PACKAGE).as_posix(), module) not in LAZY_CYCLES and module not in LAZY_PLATFORM
    ]
    assert found == []

"""The public API (hover_twin.__all__): every name resolves, the package import stays light, the
documentation's "Python API" page (docs/python-api.md) lists exactly these names."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import gymnasium  # noqa: F401  (HoverEnv and HoverVectorEnv are in __all__: the test extra has gymnasium)
import pytest

import hover_twin

ROOT = Path(__file__).resolve().parent.parent
HEAVY = ("gymnasium", "dask", "distributed", "matplotlib", "numba", "mujoco", "rerun", "scipy", "llvmlite")


def modules_after(code: str) -> list[str]:
    """The modules loaded in a fresh interpreter by ``code``."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    script = f"{code}\nimport json, sys; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120, check=True)
    return json.loads(out.stdout.splitlines()[-1])


def top_level(modules: list[str]) -> set[str]:
    return {m.split(".")[0] for m in modules}


def test_every_public_name_resolves():
    assert len(set(hover_twin.__all__)) == len(hover_twin.__all__)
    for name in hover_twin.__all__:
        assert getattr(hover_twin, name) is not None, name
    assert set(hover_twin.__all__) <= set(dir(hover_twin))
    namespace: dict = {}
    exec("from hover_twin import *", namespace)
    assert set(hover_twin.__all__) <= set(namespace)
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        hover_twin.no_such_name  # noqa: B018


def test_the_names_are_the_objects_of_their_modules():
    from hover_twin.config import load_config
    from hover_twin.core.simulation import simulate
    from hover_twin.params import RunConfig
    from hover_twin.sweep import run_sweep

    from hover_twin.compare import compare_log
    from hover_twin.identify import identify_plant

    assert hover_twin.simulate is simulate and hover_twin.RunConfig is RunConfig
    assert hover_twin.load_config is load_config and hover_twin.run_sweep is run_sweep
    assert hover_twin.identify_plant is identify_plant and hover_twin.compare_log is compare_log
    assert hover_twin.metrics.__name__ == "hover_twin.metrics" and hover_twin.realtime.hil.__name__ == "hover_twin.realtime.hil"


def test_import_hover_twin_loads_nothing_heavy():
    loaded = modules_after("import hover_twin")
    assert not top_level(loaded) & set(HEAVY), sorted(top_level(loaded) & set(HEAVY))
    assert [m for m in loaded if m.startswith("hover_twin")] == ["hover_twin", "hover_twin._lazy"]
    assert "numpy" not in top_level(loaded)


def test_a_name_loads_only_what_it_needs():
    config = top_level(modules_after("from hover_twin import RunConfig, load_config, ParameterError, ConfigError"))
    assert not config & {*HEAVY, "numpy"}
    run = modules_after("import hover_twin; hover_twin.simulate, hover_twin.SimResult, hover_twin.metrics, hover_twin.run_batch")
    assert not top_level(run) & {"gymnasium", "dask", "distributed", "matplotlib", "rerun"}
    assert not [m for m in run if m.startswith(("hover_twin.identify", "hover_twin.compare", "hover_twin.env", "hover_twin.sweep", "hover_twin.recording"))]


def test_a_subpackage_is_the_module_whatever_was_imported_first():
    """``hover_twin.identify`` and ``hover_twin.compare`` are the subpackages, as ordinary Python has
    them: ``import hover_twin.identify as m`` gives the module, and its names stay reachable through
    the package after any order of imports."""
    code = """
import types
import hover_twin.identify as m
assert isinstance(m, types.ModuleType) and m.__name__ == "hover_twin.identify", m
import hover_twin.compare as hc
assert isinstance(hc, types.ModuleType) and hc.__name__ == "hover_twin.compare", hc
import hover_twin
assert hover_twin.identify is m and hover_twin.compare is hc
assert hover_twin.identify.fit is m.fit and callable(hover_twin.identify.identify_plant)
from hover_twin.identify import fit
import hover_twin.compare.markdown
assert hover_twin.compare.markdown.__name__ == "hover_twin.compare.markdown"
from hover_twin import simulate, identify_plant, compare_log
assert isinstance(simulate, types.FunctionType) and simulate.__module__ == "hover_twin.core.simulation"
assert identify_plant is m.identify_plant and compare_log is hc.compare_log
assert type(hover_twin) is types.ModuleType  # no module class of its own
"""
    modules_after(code)


def readme_api_names() -> list[str]:
    """The names the documentation's Python API page lists (docs/python-api.md)."""
    text = (ROOT / "docs" / "python-api.md").read_text()
    return re.findall(r"^\| `(\w+)` \|", text, flags=re.M)


def test_the_readme_lists_exactly_the_public_names():
    listed = readme_api_names()
    assert len(listed) == len(set(listed)), "a name listed twice"
    assert set(listed) == set(hover_twin.__all__), (sorted(set(listed) - set(hover_twin.__all__)), sorted(set(hover_twin.__all__) - set(listed)))


def test_the_readme_examples_of_the_configuration_run():
    """The table's examples that only build configuration are evaluated (the others run whole
    simulations, fits or viewers, which their own tests cover)."""
    section = (ROOT / "docs" / "python-api.md").read_text()
    examples = re.findall(r"^\| `\w+` \| .* \| `(ht\.(?:\w+Params(?:\.preset)?|Gains|SweepSettings|build_config|to_toml)\(.*\))` \|$", section, flags=re.M)
    assert len(examples) >= 12, examples
    for example in examples:
        eval(example, {"ht": hover_twin, "cfg": hover_twin.RunConfig()})

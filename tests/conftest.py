import functools
import sys
from pathlib import Path

import pytest
from hypothesis import settings

# Speed is measured by scripts/bench.py, never by a test: a property's first example may compile or load
# numba's cache, and the machine is shared, so no example has a deadline.
settings.register_profile("no_deadline", deadline=None)
settings.load_profile("no_deadline")

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from hover_twin.params import RunConfig, ScenarioParams  # noqa: E402
from hover_twin.core.simulation import simulate  # noqa: E402


@functools.lru_cache(maxsize=64)
def paper_run(scenario: str, initial_deg: float, seed: int = 0):
    """One cached run of a paper scenario from roll = pitch = yaw = initial_deg, paper noise."""
    config = RunConfig(scenario=ScenarioParams.preset(scenario, initial_euler_deg=(initial_deg,) * 3))
    if seed:
        import dataclasses

        config = dataclasses.replace(config, sensor=dataclasses.replace(config.sensor, seed=seed))
    return simulate(config)


@pytest.fixture(scope="session")
def default_run():
    return simulate(RunConfig())

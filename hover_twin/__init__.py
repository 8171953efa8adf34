"""hover_twin: a MuJoCo digital twin of the Quanser 3 DOF Hover with the paper's attitude controller.

The names a user imports (``__all__``; the documentation's "Python API" page lists the same)::

    import hover_twin as ht

    result = ht.simulate(ht.RunConfig(scenario=ht.ScenarioParams.preset("roll")))
    print(result.status, ht.metrics.compute(result).max_error_deg)

Every name is resolved on first use (PEP 562, :mod:`hover_twin._lazy`), so ``import hover_twin`` loads
this module and that one only: the ``hover-twin`` command imports the package before it installs its signal handling,
and a name's heavy dependencies (numba and the compiled core, MuJoCo, Rerun, SciPy's optimisers,
gymnasium, Dask, matplotlib) load only with the name that needs them. ``HoverEnv`` and
``HoverVectorEnv`` need the optional extra ``env`` (gymnasium).

``identify`` and ``compare`` are the subpackages of those commands (``ht.identify.fit``,
``ht.compare.predict``); their main functions are also here as :func:`identify_plant` and
:func:`compare_log`.
"""

from __future__ import annotations

from ._lazy import attach

__version__ = "0.1.0"

# name -> (module, attribute; None: the module itself)
_API: dict[str, tuple[str, str | None]] = {
    # a run
    "simulate": ("hover_twin.core.simulation", "simulate"),
    "run_batch": ("hover_twin.core.batch", "run_batch"),
    "SimResult": ("hover_twin.result", "SimResult"),
    "ExitStatus": ("hover_twin.result", "ExitStatus"),
    "metrics": ("hover_twin.metrics", None),
    # its configuration
    "RunConfig": ("hover_twin.params", "RunConfig"),
    "PlantParams": ("hover_twin.params", "PlantParams"),
    "ActuatorParams": ("hover_twin.params", "ActuatorParams"),
    "SensorParams": ("hover_twin.params", "SensorParams"),
    "RateParams": ("hover_twin.params", "RateParams"),
    "ScenarioParams": ("hover_twin.params", "ScenarioParams"),
    "ControllerParams": ("hover_twin.params", "ControllerParams"),
    "controllers": ("hover_twin.controllers", None),
    "EstimateParams": ("hover_twin.controllers.paper_params", "EstimateParams"),
    "Gains": ("hover_twin.controllers.paper_params", "Gains"),
    "LqrParams": ("hover_twin.controllers.lqr_params", "LqrParams"),
    "PolicyParams": ("hover_twin.controllers.policy_params", "PolicyParams"),
    "DisturbanceParams": ("hover_twin.params", "DisturbanceParams"),
    "FaultParams": ("hover_twin.params", "FaultParams"),
    "HoverTwinError": ("hover_twin.errors", "HoverTwinError"),
    "ParameterError": ("hover_twin.param_checks", "ParameterError"),
    "load_config": ("hover_twin.config", "load_config"),
    "build_config": ("hover_twin.config", "build_config"),
    "to_toml": ("hover_twin.config", "to_toml"),
    "ConfigError": ("hover_twin.config", "ConfigError"),
    # many runs
    "run_sweep": ("hover_twin.sweep", "run_sweep"),
    "SweepSettings": ("hover_twin.sweep", "SweepSettings"),
    "SweepRequest": ("hover_twin.sweep.plan", "SweepRequest"),
    # recordings
    "record_run": ("hover_twin.recording.transport", "record_run"),
    "view": ("hover_twin.recording.transport", "view"),
    # the Gymnasium environments (extra ``env``)
    "HoverEnv": ("hover_twin.env", "HoverEnv"),
    "HoverVectorEnv": ("hover_twin.env", "HoverVectorEnv"),
    # logs of a rig, identification, comparison
    "FlightLog": ("hover_twin.logs", "FlightLog"),
    "read_log": ("hover_twin.logs", "read_log"),
    "read_quarc": ("hover_twin.logs", "read_quarc"),
    "identify": ("hover_twin.identify", None),
    "identify_plant": ("hover_twin.identify", "identify_plant"),
    "compare": ("hover_twin.compare", None),
    "compare_log": ("hover_twin.compare", "compare_log"),
    # your controller against the twin in real time
    "hil": ("hover_twin.realtime.hil", None),
}

__all__ = list(_API)

__getattr__, __dir__ = attach(__name__, _API)

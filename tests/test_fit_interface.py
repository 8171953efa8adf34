"""The two fits of identify (open loop, closed loop) answer through one interface (PlantFit), the overlay
reads either the same way, and a closed-loop fit runs the model it is given. Every log here is the twin's own."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from hover_twin.config import build_config
from hover_twin.identify import ClosedLoopFit, FitResult, PlantFit, identify_plant
from hover_twin.identify.overlay import write_overlay
from hover_twin.logs import FlightLog, write_quarc
from hover_twin.plant import DEFAULT_MODEL, ModelError
from hover_twin.core.simulation import simulate
from hover_twin.params import RunConfig, ScenarioParams, SensorParams
from hover_twin.run_csv import write_csv

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = {"name": "square", "duration": 4.0, "square_period_s": [4.0, 3.0, 6.0], "square_phase_s": [2.0, 1.5, 3.0]}


def rig_config():
    return build_config({"scenario": SCENARIO, "controller": {"name": "lqr"}, "sensor": {"noise": 0.0}})


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """A QUARC folder of the twin whose thrust coefficient is 20 % below the base config's."""
    folder = tmp_path_factory.mktemp("rig") / "quarc"
    base = rig_config()
    truth = dataclasses.replace(base, plant=dataclasses.replace(base.plant, thrust_coef=0.8 * base.plant.thrust_coef))
    r = simulate(truth)
    write_quarc(folder, FlightLog(folder, r.time_s, r.voltage_V, r.euler_meas_deg, r.euler_des_deg, "quarc"))
    return folder


@pytest.fixture(scope="module")
def closed(rig):
    return identify_plant(rig, rig_config(), ("thrust_coef",), method="closed-loop")


@pytest.fixture(scope="module")
def open_(tmp_path_factory):
    """A CSV of the twin whose thrust coefficient is 10 % above the base config's."""
    path = tmp_path_factory.mktemp("csv") / "log.csv"
    base = RunConfig(sensor=SensorParams(noise=0.0), scenario=ScenarioParams.preset("roll", duration=6.0))
    truth = dataclasses.replace(base, plant=dataclasses.replace(base.plant, thrust_coef=1.1 * base.plant.thrust_coef))
    write_csv(simulate(truth), path)
    return identify_plant(path, base, ("thrust_coef",), method="open-loop")


def test_both_fits_answer_the_same_names_as_the_same_kind_of_member(closed, open_):
    for ident, kind in ((closed, ClosedLoopFit), (open_, FitResult)):
        r = ident.result
        assert isinstance(r, PlantFit) and isinstance(r, kind)
        assert r.names == ("thrust_coef",)
        first, end = r.replay_periods
        replayed = r.replayed_deg()  # a method on both
        assert replayed.shape == (end - first, 3) and np.isfinite(replayed).all()
        replayed[:] = 0.0  # a new array each call: the fit is not changed through it
        assert np.abs(r.replayed_deg()).max() > 1.0
        starts = r.replay_starts
        assert starts[0] == first and (np.diff(starts) > 0).all() and starts[-1] < end
        cov = r.covariance()
        np.testing.assert_allclose(np.sqrt(np.diag(cov)), r.std_error)
        lo, hi = r.interval
        np.testing.assert_allclose(hi - lo, 2 * r.half_width, rtol=1e-12)
        assert 0 < r.fit_s <= ident.log.duration_s
    assert closed.result.replay_periods[0] == 0 and closed.result.replay_starts.tolist() == [0]
    assert open_.result.replay_starts.size == open_.result.windows.count > 1
    assert open_.result.fit_s == open_.log.duration_s  # what identify --json has said for an open-loop fit


def test_the_closed_loop_replay_is_the_fitted_twin_on_the_logs_references(closed, rig):
    """replayed_deg of a closed-loop fit: the fitted plant's own run, period for period."""
    from hover_twin.compare.comparison import replay_config

    r = closed.result
    twin = simulate(dataclasses.replace(replay_config(closed.base, closed.log), plant=r.plant))
    np.testing.assert_allclose(r.replayed_deg(), twin.euler_deg[: r.replay_periods[1]], atol=1e-9)


@pytest.mark.parametrize("which", ["closed", "open_"])
def test_the_overlay_draws_either_fit_through_the_interface(which, request, tmp_path):
    ident = request.getfixturevalue(which)
    path = tmp_path / "fit.rrd"
    write_overlay(ident, path, report="report")
    entities: dict[str, list] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        entities.setdefault(chunk.entity_path.lstrip("/"), []).append(chunk.to_record_batch())
    values = [b.column("Scalars:scalars") for b in entities["identify/pitch"] if "Scalars:scalars" in b.schema.names]
    pitch = np.array(pa.concat_arrays([v.combine_chunks() if hasattr(v, "combine_chunks") else v for v in values]).to_pylist())
    first, end = ident.result.replay_periods
    np.testing.assert_allclose(pitch[:, 0], ident.log.angles_deg[first:end, 1])
    np.testing.assert_allclose(pitch[:, 1], ident.result.replayed_deg()[:, 1])
    starts = [b for b in entities["identify/window_start"] if "Scalars:scalars" in b.schema.names]
    assert sum(b.num_rows for b in starts) == ident.result.replay_starts.size


def test_a_closed_loop_fit_runs_the_model_it_is_given(rig, closed, tmp_path):
    """Before, model_path was silently ignored in closed loop: a missing file fitted the default model."""
    with pytest.raises(ModelError, match="model file not found"):
        identify_plant(rig, rig_config(), ("thrust_coef",), method="closed-loop", model_path=tmp_path / "none.xml")
    same = identify_plant(rig, rig_config(), ("thrust_coef",), method="closed-loop", model_path=DEFAULT_MODEL)
    np.testing.assert_array_equal(same.result.estimate, closed.result.estimate)
    np.testing.assert_array_equal(same.result.replayed_deg(), closed.result.replayed_deg())
    # another model: an armature on the pivot adds inertia the [plant] table does not know of
    text = (ROOT / "models" / "hover.xml").read_text()
    heavier = tmp_path / "heavier.xml"
    pivot = '<joint name="pivot" type="ball" damping="0"/>'
    heavier.write_text(text.replace(pivot, pivot.replace("/>", ' armature="0.03"/>')))
    assert heavier.read_text() != text
    other = identify_plant(rig, rig_config(), ("thrust_coef",), method="closed-loop", model_path=heavier)
    assert other.result.rms_base_deg != closed.result.rms_base_deg
    assert not np.array_equal(other.result.replayed_deg(), closed.result.replayed_deg())

"""The estimator base: no-data, stale and error handling shared by every estimator."""

from __future__ import annotations

import numpy as np
import pytest

from appliance.clock import SimClock
from appliance.errors import EstimatorError
from appliance.estimator import ESTIMATORS, EstimatorContext, Status, estimator_class
from appliance.estimators.scene_stats import SceneStats, SceneStatsParams
from drivers.samples import Frame


def make(stale_after: float = 2.0) -> SceneStats:
    estimator = SceneStats(SceneStatsParams(), EstimatorContext("s", None, SimClock(), 10.0))
    estimator.stale_after_s = stale_after
    return estimator


def frame(sequence: int, level: int = 100) -> Frame:
    image = np.zeros((8, 8, 3), np.uint8)
    image[..., 0], image[..., 1], image[..., 2] = level, level + 10, level + 20
    return Frame(image, timestamp=500.0 + sequence / 10, sequence=sequence)


def test_values_and_data_time():
    estimator = make()
    result = estimator.step({"camera": frame(1)}, 0.0)
    assert result.status == Status.VALID
    assert result.values["mean_b"] == 100 and result.values["mean_r"] == 120
    assert result.data_time == 500.1
    estimator.step({"camera": frame(11)}, 1.0)
    rate = estimator.step({"camera": frame(21)}, 2.0).values["frame_rate"]
    assert rate == pytest.approx(10.0)


def test_no_data_once_then_silence():
    estimator = make()
    assert estimator.step({"camera": None}, 0.0).status == Status.NO_DATA
    assert estimator.step({"camera": None}, 0.1) is None


def test_unchanged_input_goes_stale_after_the_limit():
    estimator = make(stale_after=1.0)
    estimator.step({"camera": frame(1)}, 0.0)
    assert estimator.step({"camera": frame(1)}, 0.5) is None  # nothing new to publish
    stale = estimator.step({"camera": frame(1)}, 1.5)
    assert stale.status == Status.STALE and stale.values["mean_b"] == 100
    assert estimator.step({"camera": frame(1)}, 2.0) is None
    assert estimator.step({"camera": frame(2)}, 2.1).status == Status.VALID


def test_dark_scene_is_not_visible():
    black = Frame(np.full((8, 8, 3), 3, np.uint8), timestamp=1.0, sequence=1)
    assert make().step({"camera": black}, 0.0).status == Status.NOT_VISIBLE


def test_undeclared_or_non_finite_outputs_are_errors():
    estimator = make()
    from appliance.estimator import Result

    estimator._estimate = lambda inputs, now: Result({"bogus": 1.0})
    with pytest.raises(EstimatorError, match="undeclared outputs"):
        estimator.step({"camera": frame(1)}, 0.0)
    estimator._estimate = lambda inputs, now: Result({"mean_r": float("nan")})
    with pytest.raises(EstimatorError, match="mean_r is nan"):
        estimator.step({"camera": frame(2)}, 0.1)


def test_registry_and_declarations_are_consistent():
    for name in ESTIMATORS:
        cls = estimator_class(name)
        assert cls.type_name == name
        assert cls.outputs and len({o.name for o in cls.outputs}) == len(cls.outputs)


def test_a_gesture_model_files_labels_are_declared_from_the_class(tmp_path):
    """The register map of a config (no estimator built) and the running estimator agree."""
    import json

    from appliance.clock import RealClock
    from appliance.estimators.gesture.estimator import BUILTIN_MODEL, GestureEstimator, GestureParams

    raw = json.loads(BUILTIN_MODEL.read_text())
    for index, cls in enumerate(raw["classes"]):
        cls["label"] = f"sign_{index}"
    path = tmp_path / "model.json"
    path.write_text(json.dumps(raw))
    params = GestureParams(model=str(path))
    declared = GestureEstimator.declared_outputs(params)
    built = GestureEstimator(params, EstimatorContext("g", None, RealClock(), 30.0))
    gesture = next(o for o in declared if o.name == "gesture")
    assert gesture.labels == built.labels == ("none", "unknown", *(c["label"] for c in raw["classes"]))
    assert "outputs" not in vars(built)  # the class declares them; no instance overwrites them

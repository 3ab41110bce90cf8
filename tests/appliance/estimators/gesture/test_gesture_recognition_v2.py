"""Model version 2: DTW time alignment, position features, shrinkage, dense comparison, calibrated
confidence and unknown, and loading version 1 files."""

import json

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from appliance.errors import FieldsenseError
from appliance.estimators.gesture.align import align_class, warp_onto
from appliance.estimators.gesture.angles import arm_features, arm_positions
from appliance.estimators.gesture.model import (
    V1_PARAMS,
    GestureModel,
    ModelParams,
    fit,
    fit_temperature,
    select_features,
    train_resampled,
)
from appliance.harness.gesture_training import simulated_groups, simulated_instances, simulated_training_set


def _warp(trajectory: np.ndarray, power: float) -> np.ndarray:
    """The same path with another speed profile: sampled at t**power."""
    grid = np.linspace(0.0, 1.0, len(trajectory))
    return CubicSpline(grid, trajectory, axis=0)(grid**power)


def _curve(n: int = 50) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)
    return np.stack([60 * np.sin(np.pi * t), 40 * np.sin(2 * np.pi * t)], axis=1)


def test_warping_onto_the_reference_undoes_a_speed_change():
    reference = _curve()
    warped = _warp(reference, 1.6)
    back = warp_onto(reference, warped, np.ones(2), window=10)
    assert np.abs(back - reference).mean() < 0.3 * np.abs(warped - reference).mean()


def test_aligning_a_class_tightens_its_per_t_spread():
    reference = _curve()
    instances = np.array([_warp(reference, p) for p in (0.7, 0.85, 1.0, 1.2, 1.4)])
    aligned = align_class(instances, np.ones(2), window=10)
    assert aligned.std(axis=0).mean() < 0.5 * instances.std(axis=0).mean()


def test_positions_are_shoulder_relative_in_percent_of_arm_length():
    pose = np.array([[[0, 0, -20.0], [10, 5, 0], [10, 5, 30], [10, 25, 30]]])  # torso, shoulder, elbow, wrist
    assert arm_positions(pose)[0] == pytest.approx([0, 0, 60, 0, 40, 60])
    bigger = pose * 1.3 + np.array([5.0, -2.0, 1.0])
    assert arm_positions(bigger) == pytest.approx(arm_positions(pose))
    assert arm_features(pose).shape == (1, 10)
    assert select_features(arm_features(pose), "positions") == pytest.approx(arm_positions(pose))


@pytest.fixture(scope="module")
def training():
    data = simulated_training_set(persons=3, reps=3)
    return data, simulated_groups(data, reps=3)


def test_alignment_makes_recognition_robust_to_a_new_speed_profile(training):
    data, _ = training
    aligned = train_resampled(data, ModelParams(), select=False)
    linear = train_resampled(data, ModelParams(align=False), select=False)
    test = simulated_instances(7, 1)
    for gesture, xs in test.items():
        slow_start = _warp(xs[0], 1.5)
        result = aligned.classify(slow_start)
        assert result.label == gesture
        assert result.distance < linear.classify(slow_start).distances[gesture]


def test_full_shrinkage_gives_every_class_the_pooled_covariance(training):
    data, _ = training
    model = train_resampled(data, ModelParams(shrink=1.0, floor_deg=0.0), select=False)
    first = model.classes[0]._inv
    assert all(np.allclose(c._inv, first) for c in model.classes)


def test_primitives_or_every_sample(training):
    data, _ = training
    test = simulated_instances(6, 1)
    for at in ("primitives", "all"):
        model = train_resampled(data, ModelParams(at=at, primitives=5))
        assert all(len(c.primitives) == 5 for c in model.classes)
        assert all(len(c._idx) == (5 if at == "primitives" else 50) for c in model.classes)
        right = sum(model.classify(x).label == g for g, xs in test.items() for x in xs)
        assert right >= len(test) - 1


def test_temperature_fit_recovers_the_generating_temperature():
    rng = np.random.default_rng(3)
    held = []
    for _ in range(1500):
        d = rng.uniform(0.0, 30.0, 4)
        p = np.exp(-d / 6.0)
        held.append((str(rng.choice(4, p=p / p.sum())), {str(k): float(v) for k, v in enumerate(d)}))
    assert fit_temperature(held) == pytest.approx(3.0, rel=0.2)


def test_fit_calibrates_temperature_and_unknown(training):
    data, groups = training
    model = fit(data, groups)
    assert model.params.temperature != 1.0
    assert np.isfinite(model.classes[0].reject) and len({c.reject for c in model.classes}) == 1
    result = model.classify(simulated_instances(8, 1)["stop"][0])
    assert result.label == "stop" and 0.5 < result.confidence <= 1.0


def test_version_2_round_trip(tmp_path, training):
    data, groups = training
    model = fit(data, groups)
    model.save(tmp_path / "m.json")
    loaded = GestureModel.load(tmp_path / "m.json")
    x = simulated_instances(4, 1)["move_left"][0]
    assert loaded.params == model.params
    assert loaded.classify(x).distances == pytest.approx(model.classify(x).distances, rel=1e-3)


def test_version_1_files_still_load_and_decide_as_before(tmp_path, training):
    data, _ = training
    v1 = train_resampled(data, ModelParams(**V1_PARAMS, floor_deg=4.0))
    raw = v1.to_dict()
    raw["version"] = 1
    del raw["scale"]
    for key in ("features", "align", "window", "shrink", "at", "temperature", "reject_quantile"):
        del raw["params"][key]
    (tmp_path / "v1.json").write_text(json.dumps(raw))
    loaded = GestureModel.load(tmp_path / "v1.json")
    assert loaded.params.features == "angles" and not loaded.params.align
    x = simulated_instances(5, 1)["point_right"][0]  # 10 feature columns: the angles are used
    assert loaded.classify(x).label == v1.classify(x).label
    assert loaded.classify(x).distance == pytest.approx(v1.classify(x).distance, rel=1e-3)
    raw["version"] = 5
    (tmp_path / "v5.json").write_text(json.dumps(raw))
    with pytest.raises(FieldsenseError, match=r"version 5 is not supported \(1, 2, 3 or 4\)"):
        GestureModel.load(tmp_path / "v5.json")

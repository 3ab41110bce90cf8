"""Model version 4: nearest exemplars by DTW on size- and extent-free positions and arm angles with
their velocity, the novelty score, the calibrated threshold, the file round trip and version 3 files."""

import json

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from appliance.errors import FieldsenseError
from appliance.estimators.gesture.exemplars import (
    Exemplars,
    ExemplarSettings,
    LeftOut,
    conformal_threshold,
    exemplar_features,
    fit_exemplars,
    known_threshold,
    nearest_mean,
    novelty,
    open_set_rejection,
    position_features,
    tangent_features,
)
from appliance.estimators.gesture.model import UNKNOWN, GestureModel, ModelParams, fit_exemplar_model
from appliance.harness.gesture_training import simulated_groups, simulated_instances, simulated_training_set


def _warp(trajectory: np.ndarray, power: float) -> np.ndarray:
    grid = np.linspace(0.0, 1.0, len(trajectory))
    return CubicSpline(grid, trajectory, axis=0)(grid**power)


def test_features_ignore_where_and_how_large_the_movement_is():
    t = np.linspace(0.0, 1.0, 50)[:, None]
    path = np.concatenate([10 * np.sin(np.pi * t), 5 * t, 0 * t, 30 * np.sin(2 * np.pi * t), 20 * t, 5 * t],
                          axis=1)
    bigger_and_higher = 1.6 * path + np.array([3.0, -20.0, 8.0, 1.0, 2.0, -40.0])
    assert position_features(bigger_and_higher, 2.0) == pytest.approx(position_features(path, 2.0), rel=0.02)
    assert position_features(path, 2.0).shape == (50, 12)
    reversed_path = position_features(path[::-1], 2.0)
    assert not np.allclose(reversed_path[:, 6:], position_features(path, 2.0)[:, 6:], atol=1.0)  # velocity


def test_features_need_all_ten_columns():
    with pytest.raises(FieldsenseError, match="10 feature columns"):
        exemplar_features(np.zeros((50, 4)), 2.0)


def test_novelty_is_the_nearest_distance_sharpened_by_its_margin():
    d = np.array([0.2, 0.8, 0.4])
    assert novelty(d, 0.0) == pytest.approx(0.2)
    assert novelty(d, 1.0) == pytest.approx(0.2 * 0.2 / 0.4)
    assert novelty(d, 1.0, reference=3) == pytest.approx(0.2 * 0.2 / 0.8)  # against the third class
    assert novelty(np.array([0.2, 0.4]), 1.0, reference=3) == pytest.approx(0.2 * 0.2 / 0.4)  # only two
    assert novelty(np.array([[0.5, 0.5]]), 0.5) == pytest.approx([0.5])


def test_novelty_on_other_distances_is_taken_at_the_decisions_nearest_class():
    decision = np.array([[0.2, 0.3, 0.9]])
    scored = np.array([[0.5, 0.4, 1.0]])  # the novelty's distances may rank the classes otherwise
    assert novelty(decision, 0.0, 3, scored) == pytest.approx([0.5])
    assert novelty(decision, 1.0, 3, scored) == pytest.approx([0.5 * 0.5 / 1.0])
    assert novelty(decision, 1.0, 3, decision) == pytest.approx(novelty(decision, 1.0, 3))


def _drawn(shape: str, n: int = 50, phase: float = 0.0) -> np.ndarray:
    """A (n, 10) gesture whose wrist draws a ccw circle or triangle in the body's side-up plane at
    an even speed (angles and elbow fixed)."""
    s = (np.linspace(0.0, 1.0, n) + phase) % 1.0
    if shape == "circle":
        y, z = np.cos(2 * np.pi * s), np.sin(2 * np.pi * s)
    else:
        corners = np.array([[1.0, 0.0], [-0.5, 0.87], [-0.5, -0.87], [1.0, 0.0]])
        k = np.minimum((s * 3).astype(int), 2)
        f = (s * 3 - k)[:, None]
        y, z = ((1 - f) * corners[k] + f * corners[k + 1]).T
    out = np.zeros((n, 10))
    out[:, 3], out[:, 4], out[:, 6] = 60.0, 40.0, 30.0  # elbow bent, elbow forward of the shoulder
    out[:, 7], out[:, 8] = 20.0 * y, -60.0 + 20.0 * z
    return out


def test_tangents_are_unit_directions_free_of_size_and_position():
    circle = _drawn("circle")
    moved = circle.copy()
    moved[:, 4:] = 1.7 * circle[:, 4:] + 5.0
    t = tangent_features(circle)
    assert t.shape == (50, 6)
    assert np.linalg.norm(t[:, 3:], axis=1) == pytest.approx(np.ones(50), abs=1e-2)  # the wrist moves
    assert np.linalg.norm(t[:, :3], axis=1) == pytest.approx(np.zeros(50))  # the elbow does not
    assert tangent_features(moved) == pytest.approx(t, abs=1e-9)


def test_the_direction_of_travel_puts_a_triangle_further_from_circles():
    library = np.array([_drawn("circle", phase=p) for p in (0.0, 0.01, 0.02)]
                       + [_drawn("circle")[::-1] for _ in range(3)])  # a cw circle class beside it
    labels = ["ccw", "ccw", "ccw", "cw", "cw", "cw"]

    new_circle = _warp(_drawn("circle", phase=0.005), 1.3)  # another person's rhythm

    def ratio(tangent: float) -> float:  # novelty of a triangle over that of a new circle
        model = Exemplars(library, labels, ExemplarSettings(velocity=1.0, contrast=0.0, tangent=tangent))
        return model.recognise(_drawn("triangle"))[1] / model.recognise(new_circle)[1]
    assert ratio(1.0) > 1.4 * ratio(0.0)  # the corners count: about 3.5 against 2.2
    assert Exemplars(library, labels, ExemplarSettings(tangent=1.0)).distances(_drawn("triangle")) == \
        pytest.approx(Exemplars(library, labels, ExemplarSettings()).distances(_drawn("triangle")))


def test_the_posture_tells_apart_the_same_movement_made_higher_up_but_not_whether_it_is_known():
    t = np.linspace(0.0, 1.0, 50)[:, None]
    low = np.concatenate([-60 + 20 * np.sin(2 * np.pi * t), 0 * t, 0 * t, 30 + 0 * t,
                          20 * np.sin(2 * np.pi * t), 0 * t, 40 + 0 * t, 10 * t, 0 * t, 90 + 0 * t], axis=1)
    high = low.copy()
    high[:, 0] += 100.0  # the same swing with the arm raised: centred, the shapes are one
    library, labels = np.array([low, low + 0.5, high, high + 0.5]), ["low", "low", "high", "high"]
    shape_only = Exemplars(library, labels, ExemplarSettings(nearest=1, posture=0.0))
    with_posture = Exemplars(library, labels, ExemplarSettings(nearest=1, posture=0.5))
    assert shape_only.distances(high)["high"] == pytest.approx(shape_only.distances(high)["low"], abs=0.02)
    assert with_posture.distances(high)["high"] < with_posture.distances(high)["low"] - 0.1
    # the novelty is scored on the shape alone: the posture does not move it
    assert with_posture.recognise(high)[1] == pytest.approx(shape_only.recognise(high)[1], abs=0.02)


def test_a_class_distance_is_the_mean_of_its_nearest_exemplars():
    d = np.array([[0.9, 0.1, np.inf, 0.3, 0.5], [np.inf, np.inf, np.inf, 0.4, np.inf], [np.inf] * 5])
    assert nearest_mean(d, 3) == pytest.approx([0.3, 0.4, np.inf])
    assert nearest_mean(d, 1) == pytest.approx([0.1, 0.4, np.inf])


def test_the_angles_tell_apart_what_the_positions_do_not():
    t = np.linspace(0.0, 1.0, 50)[:, None]
    gesture = np.concatenate([-90 + 0 * t, 0 * t, 60 * np.sin(2 * np.pi * t), 30 + 0 * t,
                              0 * t, 0 * t, 40 + 0 * t, 10 * t, 0 * t, 90 + 0 * t], axis=1)
    twisted = gesture.copy()
    twisted[:, 2] = -60 * np.sin(2 * np.pi * t[:, 0])  # the same path, the forearm turned the other way
    labels = ["a", "a", "b", "b"]
    library = np.array([gesture, gesture + 0.5, twisted, twisted + 0.5])
    positions_only = Exemplars(library, labels, ExemplarSettings(angles=0.0, nearest=1, posture=0.0))
    both = Exemplars(library, labels, ExemplarSettings(angles=0.5, nearest=1, posture=0.0))
    assert positions_only.distances(gesture)["a"] == pytest.approx(positions_only.distances(gesture)["b"])
    assert both.distances(gesture)["a"] < 0.1 < both.distances(gesture)["b"]
    assert exemplar_features(gesture, 2.0)[1].shape == (50, 8)


def test_conformal_threshold_is_the_rank_that_bounds_the_false_rejection():
    scores = np.arange(1.0, 100.0)  # 99 scores: rank ceil(100 x 0.98) = 98
    assert conformal_threshold(scores, 0.02) == 98.0
    assert conformal_threshold(np.append(scores, np.inf), 0.02) == 98.0  # infinite scores ignored
    assert conformal_threshold(scores[:20], 0.02) == float("inf")  # too few for 2 %: reject nothing
    # exchangeable new scores from the same law are rejected at about the target rate, never much more
    rng = np.random.default_rng(3)
    rates = [np.mean(rng.gamma(2.0, size=2000) > conformal_threshold(rng.gamma(2.0, size=200), 0.05))
             for _ in range(200)]
    assert 0.04 < np.mean(rates) <= 0.05 + 0.005


def test_threshold_rejects_the_target_share_of_all_left_out_known_gestures():
    rng = np.random.default_rng(1)
    classes = ("a", "b", "c", "d")
    labels = np.array([classes[k % 4] for k in range(400)])
    distances = rng.uniform(0.5, 1.0, (400, 4))
    distances[np.arange(400), np.arange(400) % 4] = rng.uniform(0.05, 0.4, 400)
    held = LeftOut(distances, labels, classes)
    threshold = known_threshold(held, 0.05)
    best = distances.min(axis=1)
    assert np.mean(best > threshold) == pytest.approx(0.05, abs=0.01)
    # the left-out pairs lie beyond the known distances: nearly all of them are rejected
    assert open_set_rejection(held, 0.0, 0.05) > 0.9


@pytest.fixture(scope="module")
def training():
    data = simulated_training_set(persons=3, reps=3)
    return data, simulated_groups(data, reps=3)


def _arrays(data, groups, keep=None):
    keep = keep or sorted(data)
    resampled = np.concatenate([data[g] for g in keep])
    labels = [g for g in keep for _ in data[g]]
    persons = [p for g in keep for p in groups[g]]
    return resampled, labels, persons


def test_a_new_person_with_another_rhythm_is_recognised(training):
    data, groups = training
    model = fit_exemplar_model(data, groups, ModelParams())
    assert model.version == 4 and model.exemplars.settings.window in (5, 10)
    for gesture, xs in simulated_instances(7, 1).items():
        result = model.classify(xs[0])
        assert result.label == gesture and 0.5 < result.confidence <= 1.0
        # a rhythm none of the training persons had: still nearest to its class (the threshold,
        # set on the training persons' rhythms, may call it unknown)
        slow_start = model.classify(_warp(xs[0], 1.5))
        assert min(slow_start.distances, key=slow_start.distances.get) == gesture


def test_gestures_of_a_class_left_out_of_training_come_out_unknown(training):
    data, groups = training
    known = [g for g in sorted(data) if g not in ("stop", "raise_hand")]
    exemplars, held = fit_exemplars(*_arrays(data, groups, known))
    assert held.accuracy() == 1.0 and np.isfinite(exemplars.threshold)
    test = simulated_instances(8, 2)
    novel = [exemplars.recognise(x)[1] > exemplars.threshold for g in ("stop", "raise_hand") for x in test[g]]
    kept = [exemplars.recognise(x)[1] <= exemplars.threshold for g in known for x in test[g]]
    assert np.mean(novel) >= 0.75 and np.mean(kept) >= 0.75


def test_fixed_settings_are_kept_and_a_single_class_is_refused(training):
    data, groups = training
    settings = ExemplarSettings(velocity=1.0, window=5, contrast=1.0, false_reject=0.1)
    exemplars, _ = fit_exemplars(*_arrays(data, groups), settings, grid=(), contrasts=(), tangents=())
    assert exemplars.settings == settings
    with pytest.raises(FieldsenseError, match="at least two classes"):
        fit_exemplars(*_arrays(data, groups, ["stop"]))
    with pytest.raises(ValueError, match="window 0"):
        ExemplarSettings(window=0)


def test_version_4_round_trip(tmp_path, training):
    data, groups = training
    model = fit_exemplar_model(data, groups, ModelParams())
    model.save(tmp_path / "m.json")
    loaded = GestureModel.load(tmp_path / "m.json")
    assert loaded.version == 4 and loaded.exemplars.settings == model.exemplars.settings
    assert loaded.exemplars.threshold == model.exemplars.threshold
    raw = json.loads((tmp_path / "m.json").read_text())
    del raw["exemplars"]["settings"]["posture"]  # a file written before the posture weight
    (tmp_path / "old.json").write_text(json.dumps(raw))
    assert GestureModel.load(tmp_path / "old.json").exemplars.settings.posture == 0.0
    calibration = loaded.exemplars.calibration
    assert calibration.persons == 3 and len(calibration.scores) == 8 * 9  # every gesture, left out
    assert calibration.threshold == pytest.approx(model.exemplars.threshold, rel=1e-4)
    # another rate from the stored scores, without retraining: a higher rate, a lower threshold
    loaded.exemplars.set_false_reject(0.2)
    assert loaded.exemplars.threshold < model.exemplars.threshold
    assert loaded.exemplars.threshold == calibration.threshold_at(0.2)
    for x in simulated_instances(4, 1).values():
        a, b = loaded.classify(x[0]), model.classify(x[0])
        assert a.label == b.label != UNKNOWN
        assert a.distances == pytest.approx(b.distances, rel=1e-3, abs=1e-3)
    assert [c.primitives for c in loaded.classes] == [c.primitives for c in model.classes]


def test_the_tangent_is_chosen_in_training_kept_in_the_file_and_absent_means_none(tmp_path, training):
    import json

    data, groups = training
    model = fit_exemplar_model(data, groups, ModelParams(), tangents=(0.0, 1.0))
    assert model.exemplars.settings.tangent in (0.0, 1.0)
    forced = fit_exemplar_model(data, groups, ModelParams(), tangents=(1.0,))
    forced.save(tmp_path / "t.json")
    loaded = GestureModel.load(tmp_path / "t.json")
    x = simulated_instances(6, 1)["stop"][0]
    assert loaded.exemplars.settings.tangent == 1.0
    assert loaded.exemplars.recognise(x)[1] == pytest.approx(forced.exemplars.recognise(x)[1], rel=1e-3)
    raw = json.loads((tmp_path / "t.json").read_text())
    del raw["exemplars"]["settings"]["tangent"]  # a file from before the tangent: scored without it
    del raw["exemplars"]["settings"]["posture"]  # (and before the posture)
    (tmp_path / "old.json").write_text(json.dumps(raw))
    old = GestureModel.load(tmp_path / "old.json").exemplars
    distances, score = old.recognise(x)
    assert old.settings.tangent == 0.0
    assert score == pytest.approx(float(novelty(np.array(list(distances.values())), old.settings.contrast,
                                                old.settings.reference)))


def test_a_damaged_version_4_file_is_refused_by_name(tmp_path, training):
    import json

    data, groups = training
    raw = fit_exemplar_model(data, groups, ModelParams()).to_dict()
    labels = raw["exemplars"]["labels"]
    raw["exemplars"]["labels"] = labels[:3]
    (tmp_path / "m.json").write_text(json.dumps(raw))
    with pytest.raises(FieldsenseError, match=r"m\.json: not a gesture model \(exemplars: expected"):
        GestureModel.load(tmp_path / "m.json")
    raw["exemplars"]["labels"] = labels
    raw["exemplars"]["positions"] = raw["exemplars"]["positions"][:3]
    (tmp_path / "m.json").write_text(json.dumps(raw))
    with pytest.raises(FieldsenseError, match=r"angles \(\d+, 50, 4\) do not match positions \(3, 50, 6\)"):
        GestureModel.load(tmp_path / "m.json")


def test_a_version_3_file_still_loads_and_decides_by_positions_alone(tmp_path, training):
    import json

    data, groups = training
    v3 = fit_exemplar_model(data, groups, ModelParams(), ExemplarSettings(angles=0.0, nearest=1, reference=2,
                                                                     posture=0.0),
                            grid=({"velocity": 2.0, "window": 10},), tangents=(0.0,))
    raw = v3.to_dict()
    raw["version"] = 3
    del raw["exemplars"]["angles"]
    for key in ("angles", "nearest", "reference", "tangent", "posture"):
        del raw["exemplars"]["settings"][key]
    (tmp_path / "v3.json").write_text(json.dumps(raw))
    loaded = GestureModel.load(tmp_path / "v3.json")
    assert loaded.exemplars.settings == v3.exemplars.settings
    for x in simulated_instances(5, 1).values():
        a, b = loaded.classify(x[0]), v3.classify(x[0])
        assert a.label == b.label and a.distances == pytest.approx(b.distances, rel=1e-3, abs=1e-3)


@pytest.mark.parametrize("contrast", [0.0, 1.0])
def test_the_novelty_is_the_direction_of_travel_added_at_the_nearest_class(training, contrast):
    from appliance.estimators.gesture.exemplars import _query_distances, shape_distances

    data, groups = training
    settings = ExemplarSettings(contrast=contrast, tangent=1.0)
    exemplars, _ = fit_exemplars(*_arrays(data, groups), settings, grid=(), contrasts=(), tangents=())
    s, lib = exemplars.settings, exemplars.resampled
    rows = [np.flatnonzero(exemplars.labels == c) for c in exemplars.classes]
    x = simulated_instances(5, 1)["stop"][0]
    shape = shape_distances(np.concatenate([x[None], lib]), s)[0, 1:]  # the query's row, exhaustive
    travel = _query_distances(np.ascontiguousarray(tangent_features(x)),
                              np.ascontiguousarray(tangent_features(lib)), s.window)
    distances, score = exemplars.recognise(x)
    d = np.array(list(distances.values()))
    e = np.array([nearest_mean((shape + travel)[r], s.nearest) for r in rows])
    assert score == pytest.approx(float(novelty(d, s.contrast, s.reference, e)), rel=1e-6)

"""The objects estimator: config, declared outputs, statuses, counts and line crossings, fed
by a real shadow estimator on a simulated scene."""

import numpy as np
import pytest

from appliance import config as config_module
from appliance.clock import RealClock
from appliance.errors import ConfigError, InputError
from appliance.estimator import EstimatorContext, Result, Status, estimator_class
from appliance.estimators.objects.geometry import GroundPlane, crossing
from appliance.estimators.shadow.estimator import ObjectLabels
from drivers.samples import Frame
from simulator.scenario import load_scenario, scene_class

CONFIG = """
[site]
name = "test"
[loop]
rate_hz = 10
[devices.cam]
url = "sim://surveillance?seed=1"
[estimators.shadow]
camera = "cam"
[estimators.objects]
camera = "cam"
shadow = "shadow"
nearest = 2
lines = {lines}
"""


def test_config_wires_the_shadow_result_and_declares_lines_and_nearest_tracks():
    config = config_module.loads(CONFIG.format(lines="[[0.5, 0.0, 0.5, 1.0]]"))
    est = config.estimators["objects"]
    assert est.results == {"shadow": "shadow"}
    cls = estimator_class("objects")
    names = [spec.name for spec in cls.declared_outputs(est.params)]
    assert "line1_ab" in names and "line2_ab" not in names
    assert "near2_ground_speed" in names and "near3_id" not in names
    assert names[:5] == ["tracks", "count_person", "count_vehicle", "count_cyclist", "count_other"]
    with pytest.raises(ConfigError, match="lines"):
        config_module.loads(CONFIG.format(lines="[[0.5, 0.0, 1.5, 1.0]]"))


def _objects(**params):
    cls = estimator_class("objects")
    return cls(cls.Params(**params), EstimatorContext("objects", None, RealClock(), 10.0))


def _shadow(labels, data_time):
    """A shadow result as the shadow estimator gives it."""
    return Result({}, Status.VALID, 1.0, data_time, "", {"object_labels": ObjectLabels(labels, 1.0)})


def test_nothing_to_track_is_valid_with_zero_counts_and_no_shadow_result_is_calibrating():
    estimator = _objects(lines=((0.5, 0.0, 0.5, 1.0),))
    frame = Frame(np.zeros((60, 80, 3), np.uint8), 1000.0, 1)
    assert estimator.step({"camera": frame, "shadow": None}, 0.0).status == Status.CALIBRATING
    empty = _shadow(np.zeros((60, 80), np.uint8), 1000.0)
    result = estimator.step({"camera": Frame(frame.image, 1000.0, 2), "shadow": empty}, 0.1)
    assert result.status == Status.VALID
    assert result.values["tracks"] == 0 and result.values["count_person"] == 0
    assert result.values["line1_ab"] == 0 and result.values["near1_id"] == 0


def test_a_walker_is_counted_once_crossing_a_line_with_ground_speed_from_the_pose():
    # a box-shaped walker: named by the size rule (the silhouette model wants a person's outline)
    estimator = _objects(lines=((0.5, 0.0, 0.5, 1.0),), camera_height_m=5.0, camera_pitch_deg=30.0,
                         focal_px=100.0, nearest=1, classifier="size")
    for k in range(30):
        labels = np.zeros((60, 80), np.uint8)
        labels[30:52, 10 + 2 * k:17 + 2 * k] = 255
        image = np.full((60, 80, 3), 90, np.uint8)
        image[labels == 255] = 200  # the walker is seen in the frame (its outline an edge)
        frame = Frame(image, 1000.0 + k / 10, k + 1)
        shadow = _shadow(labels, frame.timestamp)
        result = estimator.step({"camera": frame, "shadow": shadow}, k / 10)
    values = result.values
    assert values["tracks"] == 1 and values["count_person"] == 1
    assert values["line1_ab"] + values["line1_ba"] == 1
    assert values["near1_speed"] == pytest.approx(20.0, rel=0.2)  # 2 px a frame at 10 Hz
    assert values["near1_ground_speed"] > 0 and values["near1_ground_y"] > 0
    assert abs(values["near1_heading"]) < 15  # moving right
    plane = estimator._tracker.ground  # the pose reaches the tracker at the mask's size
    assert plane is not None and plane.height_m == 5.0 and plane.focal_px == pytest.approx(100.0)


def test_line_crossing_directions_and_the_ground_plane():
    down = (0.5, 0.0, 0.5, 1.0)  # a vertical line drawn downwards
    assert crossing(down, (100, 100), (60, 50), (40, 50)) == 1  # right to left: ab
    assert crossing(down, (100, 100), (40, 50), (60, 50)) == -1
    assert crossing((0.5, 0.0, 0.5, 0.3), (100, 100), (40, 50), (60, 50)) == 0  # below its end
    ground = GroundPlane(10.0, 45.0, 100.0, 50.0, 50.0)
    x, y = ground.locate(50.0, 50.0)
    assert x == pytest.approx(0.0) and y == pytest.approx(10.0)  # 45 deg down from 10 m
    assert ground.locate(50.0, -60.0) is None  # above the horizon


def test_live_on_the_shadow_estimator_over_a_simulated_scene():
    scenario = load_scenario("surveillance")
    scene = scene_class(scenario.scene)(scenario, 5, width=160, height=120, fps=10.0)
    shadow_cls = estimator_class("shadow")
    shadow = shadow_cls(shadow_cls.Params(preset="enhanced", warmup_frames=20),
                        EstimatorContext("shadow", None, RealClock(), 10.0))
    objects = _objects()
    statuses, counts = [], []
    for index in range(1, 81):
        t = (index - 1) / scene.fps
        frame = Frame(scene.render(t, index), 1000.0 + t, index)
        labels = shadow.step({"camera": frame}, t)
        result = objects.step({"camera": frame, "shadow": labels}, t)
        statuses.append(result.status)
        counts.append(result.values.get("tracks", 0))
    assert statuses[0] == Status.CALIBRATING and statuses[-1] == Status.VALID
    truth = len(scene.object_truth(t))
    assert truth >= 1 and max(counts[-10:]) >= 1


def test_the_built_in_site_tracks_objects_on_its_shadow_estimator_with_registers():
    from firmware_bridge.regmap import map_for_config

    config = config_module.load(check_devices=False)
    est = config.estimators["objects"]
    assert est.results == {"shadow": "shadow"} and est.devices == {"camera": "outdoor"}
    assert est.declared_rate_hz == 15.0 and est.params.lines
    names = {f.name for f in map_for_config(config).fields()}
    assert {"objects.tracks", "objects.line1_ab", "objects.near1_id", "objects.near3_age"} <= names


def test_tracks_are_named_by_the_shipped_silhouette_model_unless_the_size_rule_is_asked_for():
    from appliance.estimators.objects.classes import SizeAspectClassifier
    from appliance.estimators.objects.shapes.classifier import SilhouetteClassifier

    assert isinstance(_objects()._tracker.classifier, SilhouetteClassifier)
    assert isinstance(_objects(classifier="size")._tracker.classifier, SizeAspectClassifier)
    with pytest.raises(InputError, match="not a silhouette model"):
        _objects(shape_model=__file__)

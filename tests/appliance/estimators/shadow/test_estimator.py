import numpy as np
import pytest

from appliance import config as config_module
from appliance.clock import RealClock
from appliance.errors import ConfigError
from appliance.estimator import EstimatorContext, Result, Status, estimator_class
from appliance.estimators.shadow.estimator import summarise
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
preset = "{preset}"
warmup_frames = 5
"""


def test_config_builds_the_shadow_estimator_and_rejects_a_bad_preset():
    config = config_module.loads(CONFIG.format(preset="enhanced"))
    assert config.estimators["shadow"].params.preset == "enhanced"
    with pytest.raises(ConfigError):
        config_module.loads(CONFIG.format(preset="nonsense"))


def test_estimator_counts_objects_and_publishes_labels():
    scenario = load_scenario("surveillance")
    scene = scene_class(scenario.scene)(scenario, 5, width=160, height=120, fps=10.0)
    cls = estimator_class("shadow")
    params = cls.Params(preset="enhanced", warmup_frames=20, label_every=5)
    estimator = cls(params, EstimatorContext("shadow", None, RealClock(), 10.0))
    results = []
    for index in range(1, 71):
        t = (index - 1) / scene.fps
        frame = Frame(scene.render(t, index), 1000.0 + t, index)
        results.append(estimator.step({"camera": frame}, t))
    assert results[0].status == Status.CALIBRATING
    last = results[-1]
    assert last.status == Status.VALID
    assert last.values["objects"] >= 1
    assert 0 < last.values["object_fraction"] < 0.5
    labelled = [r for r in results if "labels" in r.extra]
    assert len(labelled) == 14 and labelled[-1].extra["labels"].shape == (120, 160)


def test_summary_boxes_with_and_without_shadow():
    labels = np.zeros((40, 60), np.uint8)
    labels[5:25, 10:20] = 255
    labels[25:30, 10:40] = 50  # its shadow, attached
    labels[30:35, 50:55] = 255  # a small second object
    values = summarise(labels, min_object_px=10)
    assert values["objects"] == 2
    assert (values["obj1_x"], values["obj1_y"], values["obj1_w"], values["obj1_h"]) == (10, 5, 10, 20)
    assert (values["objsh1_x"], values["objsh1_y"], values["objsh1_w"], values["objsh1_h"]) == (10, 5, 30, 25)
    assert values["obj2_w"] == 5 and values["obj3_w"] == 0
    assert values["shadow_fraction"] == pytest.approx(150 / 2400)


def test_estimator_reads_the_light_of_a_valid_illumination_result():
    scenario = load_scenario("surveillance")
    scene = scene_class(scenario.scene)(scenario, 5, width=160, height=120, fps=10.0)
    cls = estimator_class("shadow")
    assert cls.result_inputs == {"light": "illumination"}
    estimator = cls(cls.Params(camera_heading_deg=0.0), EstimatorContext("shadow", None, RealClock(), 10.0))
    truth = scene.light_truth(5.0)
    light = estimator._light(Result(truth))
    assert light is not None and light.ratio[0] > light.ratio[2]  # bluer in shadow
    assert light.direction_deg == pytest.approx(float(scene.params["shadow_direction_deg"]))
    assert estimator._light(Result(truth, Status.NOT_VISIBLE)) is None
    assert estimator._light(None) is None
    frame = Frame(scene.render(5.0, 1), 1000.0, 1)
    assert estimator.step({"camera": frame, "light": Result(truth)}, 0.0).status == Status.CALIBRATING


def test_a_wide_frame_is_segmented_at_the_work_width_and_reported_in_frame_pixels():
    scenario = load_scenario("surveillance")
    scene = scene_class(scenario.scene)(scenario, 5, width=640, height=480, fps=10.0)
    cls = estimator_class("shadow")
    estimator = cls(cls.Params(preset="enhanced", warmup_frames=20, label_every=1, work_width=320),
                    EstimatorContext("shadow", None, RealClock(), 10.0))
    for index in range(1, 61):
        t = (index - 1) / scene.fps
        result = estimator.step({"camera": Frame(scene.render(t, index), 1000.0 + t, index)}, t)
    assert result.extra["labels"].shape == (480, 640)
    assert result.values["objects"] >= 1
    truth = scene.labels(t) == 255
    x, w = result.values["obj1_x"], result.values["obj1_w"]
    assert x >= 0 and x + w <= 640 and w > 4
    # the largest object's box overlaps a true object
    assert truth[result.values["obj1_y"]:result.values["obj1_y"] + result.values["obj1_h"], x:x + w].any()

import numpy as np

from simulator.eye import EyeScene
from simulator.scenario import load_scenario


def test_eye_scene_renders_grey_frames_with_truth():
    scene = EyeScene(load_scenario("eye"), seed=2)
    image = scene.render(0.5, 15)
    assert image.shape == (120, 160) and image.dtype == np.uint8
    truth = scene.truth(0.5)
    cx, cy = round(truth["cx"]), round(truth["cy"])
    assert image[cy, cx] < 60  # dark pupil at the true centre
    assert truth["axis1"] >= truth["axis2"] > 0


def test_blinks_hide_the_pupil():
    scene = EyeScene(load_scenario("eye"), seed=0)
    t_blink = float(scene.schedule.blinks[0])
    assert scene.truth(t_blink)["found"] == 0
    assert scene.truth(t_blink - 0.5)["found"] == 1

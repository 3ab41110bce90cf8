"""The road scenes: vehicles with attached shadows, CDnet labels, the light they are lit by."""

import numpy as np
import pytest

from simulator.road_shadows import UNKNOWN, RoadScene
from simulator.surveillance import OBJECT, SHADOW, open_scene


@pytest.fixture(scope="module")
def scene() -> RoadScene:
    road = open_scene("road-evening", 3, width=160, height=120)
    assert isinstance(road, RoadScene)
    return road


def test_labels_hold_objects_attached_shadows_and_an_unknown_rim(scene: RoadScene) -> None:
    labels = scene.labels(8.0)
    assert set(np.unique(labels)) <= {0, SHADOW, UNKNOWN, OBJECT}
    assert (labels == OBJECT).sum() > 50 and (labels == SHADOW).sum() > 50
    import cv2
    grown = cv2.dilate((labels == OBJECT).astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    assert (grown & (labels == SHADOW)).any()  # shadows touch their vehicles' outline


def test_shadow_pixels_are_darker_by_about_the_lights_ratio(scene: RoadScene) -> None:
    t = 8.0
    labels, frame = scene.labels(t), scene.render(t, 1).astype(float)
    empty = RoadScene.__new__(RoadScene)
    empty.__dict__.update(scene.__dict__)
    empty._vehicles = []
    empty._cached = None
    lit = empty.render(t, 1).astype(float)
    shadow = labels == SHADOW
    ratio = np.median((frame[shadow] + 1) / (lit[shadow] + 1), axis=0)
    assert np.all(ratio < 0.85) and np.all(ratio > 0.2)
    assert ratio[0] > ratio[2]  # the sky lights shadows: bluer than the road (B, G, R)


def test_the_same_seed_gives_the_same_frames() -> None:
    a, b = (open_scene("road-noon", 5, width=96, height=72) for _ in range(2))
    assert np.array_equal(a.render(5.0, 7), b.render(5.0, 7))
    assert np.array_equal(a.labels(5.0), b.labels(5.0))


def test_a_written_clip_is_scored_like_a_cdnet_video(tmp_path, capsys) -> None:
    import argparse
    import json

    from appliance.estimators.shadow.cli import evaluate_main
    from simulator.surveillance import write_clip

    clip = write_clip(tmp_path / "road", frames=6, seed=2, scenario="road-evening", width=96, height=72)
    first, last = (int(v) for v in (clip / "temporalROI.txt").read_text().split())
    assert (clip / "input" / "in000006.png").exists() and (clip / "light.csv").exists()
    # the ground truth scored against itself: everything right
    args = argparse.Namespace(pred=clip / "groundtruth", gt=clip / "groundtruth", roi=None,
                              range=[1, last], json=True, format=None)
    evaluate_main(args)
    scores = json.loads(capsys.readouterr().out)
    assert scores["F"] == 1.0 and scores["eta"] == 1.0 and scores["xi"] == 1.0
    assert first <= last


def _gradient(image: np.ndarray) -> np.ndarray:
    import cv2
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(np.float32)
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, scale=0.125)
    return np.hypot(gx, cv2.Sobel(grey, cv2.CV_32F, 0, 1, scale=0.125))


def test_highway_vehicles_carry_edges_inside_and_tree_shade_is_background() -> None:
    """The overpass scene: vehicles with windows, trim and lamps (edges inside the object, as a
    real car's), and swaying tree shade on the ground that no moving object casts."""
    import cv2
    scene = open_scene("road-highway", 4)
    plain = open_scene("road-highway", 4)
    plain.params["vehicle_detail"] = False
    plain.params["tree_shadows"] = None
    plain._trees = None
    t = 6.0
    labels = scene.labels(t)
    inner = cv2.erode((labels == OBJECT).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    assert inner.sum() > 200
    detailed, flat = _gradient(scene.render(t, 1)), _gradient(plain.render(t, 1))
    assert (detailed[inner] > 6).mean() > 2 * (flat[inner] > 6).mean()
    shade_now, shade_later = scene._tree_shade(t), scene._tree_shade(t + 0.6)
    shaded = shade_now > 0.5
    assert shaded.sum() > 100 and (labels[shaded] != SHADOW).all()  # no sun there to cast one
    assert (np.abs(shade_now - shade_later) > 0.5).sum() > 20  # it sways

"""The face-camera path on a drawn face (``sim://face-eye``) on which OpenCV's Haar face and
eye cascades really fire: eye regions found, tracked as the face drifts, pupil found inside."""

import math

import pytest

from appliance import config as config_module
from appliance.daemon import Appliance
from appliance.estimator import Status
from appliance.estimators.eye.tracker import make_tracker
from simulator.face_eye import FaceEyeScene
from simulator.scenario import load_scenario

region = pytest.importorskip("appliance.estimators.eye.region")


def _tracker(side: str):
    try:
        return region.EyeRegionTracker(side=side)
    except Exception as exc:  # cascades not installed on this machine
        pytest.skip(str(exc))


def _contains(box, point, slack=0.0):
    x, y, w, h = box
    return x - slack <= point[0] <= x + w + slack and y - slack <= point[1] <= y + h + slack


@pytest.mark.parametrize("side", ["left", "right"])
def test_haar_finds_and_tracks_the_eye_and_the_pupil_inside_it(side):
    scene = FaceEyeScene(load_scenario("face-eye"), seed=1)
    regions, pupils = _tracker(side), make_tracker("dt", sequence=True)
    centres, truths = [], []
    for index in range(0, 40, 4):  # 2.7 s: the face drifts about 40 px sideways
        t = index / scene.fps
        image, truth = scene.render(t, index), scene.truth(t)
        box = regions.find(image)
        assert box is not None, f"no eye region at frame {index}"
        eye_x, eye_y, eye_w, eye_h = truth[f"{side}_box"]
        assert _contains(box, (eye_x + eye_w / 2, eye_y + eye_h / 2)), (index, box, truth[f"{side}_box"])
        x, y, w, h = box
        centres.append(x + w / 2)
        truths.append(eye_x + eye_w / 2)
        d = pupils.track(image[y:y + h, x:x + w])
        assert d.found and d.ellipse is not None, f"no pupil at frame {index}"
        error = math.hypot(d.ellipse.cx + x - truth[f"{side}_cx"], d.ellipse.cy + y - truth[f"{side}_cy"])
        assert error < 2.0, (index, error)
    # the box followed the face: its centre moved with the true eye (smoothed, so within a few px)
    assert max(truths) - min(truths) > 25
    assert max(abs(c - e) for c, e in zip(centres, truths, strict=True)) < 12


def test_live_eye_estimator_on_a_face_camera():
    _tracker("left")
    config = config_module.loads("""
[site]
name = "test"
[loop]
rate_hz = 5
[devices.facecam]
url = "sim://face-eye?seed=2&fps=5"
[estimators.eye]
camera = "facecam"
camera_type = "face"
eye_side = "left"
""", source="test")
    seen = []
    with Appliance(config, tick_hooks=[lambda snap: seen.extend(snap.published.values())]) as app:
        app.devices["facecam"].read(timeout=10.0)
        app.run(duration=1.5)
    valid = [r for r in seen if r.status == Status.VALID]
    assert valid, [r.message for r in seen]
    scene = FaceEyeScene(load_scenario("face-eye"), seed=2)
    for r in valid:  # the pupil lies in the left eye box of some moment of the drift
        point = (r.values["pupil_x"], r.values["pupil_y"])
        boxes = [scene.truth(k / 50)["left_box"] for k in range(0, 500)]
        assert any(_contains(b, point) for b in boxes), point
        assert point[0] < 160  # the left eye of the image, not the right one

import json

import numpy as np
import pytest

from appliance import config as config_module
from appliance.daemon import Appliance
from appliance.errors import ConfigError
from appliance.estimator import Status
from appliance.estimators.eye.gaze import GazeMap

CONFIG = """
[site]
name = "test"
[loop]
rate_hz = 10
[devices.eyecam]
url = "sim://eye?seed=4&fps=10{size}"
[estimators.eye]
camera = "eyecam"
{extra}
"""


def run_eye(extra: str = "", seconds: float = 1.2, size: str = ""):
    config = config_module.loads(CONFIG.format(extra=extra, size=size), source="test")
    seen = []
    with Appliance(config, tick_hooks=[lambda snap: seen.extend(snap.published.values())]) as app:
        app.devices["eyecam"].read(timeout=10.0)
        app.run(duration=seconds)
    return seen


def test_live_eye_estimator_reports_the_pupil():
    results = run_eye()
    valid = [r for r in results if r.status == Status.VALID]
    assert valid, [r.message for r in results]
    values = valid[-1].values
    assert values["found"] == 1
    assert 0.5 <= values["confidence"] <= 1.0
    assert 20 < values["pupil_x"] < 140 and 10 < values["pupil_y"] < 110
    assert values["axis_major"] >= values["axis_minor"] > 5
    assert "gaze_x" not in values


def test_live_eye_estimator_at_640x480_reports_frame_pixels():
    """Full resolution (work_px 0): the same simulated eye four times larger gives the pupil in
    640x480 pixels."""
    valid = [r for r in run_eye(size="&width=640&height=480") if r.status == Status.VALID]
    assert valid
    values = valid[-1].values
    assert values["found"] == 1 and values["confidence"] >= 0.5
    assert 80 < values["pupil_x"] < 560 and 40 < values["pupil_y"] < 440
    assert values["axis_major"] >= values["axis_minor"] > 20


def test_live_eye_estimator_maps_gaze_when_calibrated(tmp_path):
    pupil = np.array([[x, y] for x in (60, 80, 100) for y in (45, 60, 75)], float)
    GazeMap.fit(pupil, pupil * 10.0).save(tmp_path / "gaze.json")
    results = run_eye(f'gaze_file = "{tmp_path / "gaze.json"}"')
    valid = [r for r in results if r.status == Status.VALID]
    values = valid[-1].values
    assert values["gaze_x"] == pytest.approx(10 * values["pupil_x"], abs=1e-2)


def test_gaze_map_round_trip_and_bad_file(tmp_path):
    rng = np.random.default_rng(0)
    pupil = rng.uniform(30, 90, (12, 2))
    screen = np.stack([3 * pupil[:, 0] + 0.01 * pupil[:, 0] ** 2, 2 * pupil[:, 1] - 5], axis=1)
    gaze = GazeMap.fit(pupil, screen)
    assert gaze.rms < 1e-6
    gaze.save(tmp_path / "g.json")
    again = GazeMap.load(tmp_path / "g.json")
    assert again.apply(50, 60) == pytest.approx((150 + 25, 115), abs=1e-6)
    (tmp_path / "bad.json").write_text(json.dumps({"model": "gp"}))
    with pytest.raises(ConfigError, match=r"bad\.json"):
        GazeMap.load(tmp_path / "bad.json")


def test_haar_region_finder_sees_no_eye_on_a_blank_frame():
    region = pytest.importorskip("appliance.estimators.eye.region")
    try:
        tracker = region.EyeRegionTracker()
    except Exception as exc:  # cascades not installed on this machine
        pytest.skip(str(exc))
    assert tracker.find(np.full((240, 320), 128, np.uint8)) is None

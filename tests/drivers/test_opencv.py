"""cv:// through OpenCV VideoCapture: a video file stands in for a camera node; a missing
camera is reported and retried, and the end of a capture counts as the camera vanishing."""

from __future__ import annotations

from importlib import metadata

import cv2
import numpy as np
import pytest

from drivers import DeviceState, Supervision, open_device
from tests.helpers import wait_for


def test_frames_from_a_capture_source(tmp_path):
    path = tmp_path / "camera.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (64, 48))
    for i in range(30):
        writer.write(np.full((48, 64, 3), 8 * i, np.uint8))
    writer.release()
    camera = open_device(f"cv://{path}")
    camera._open()
    try:
        frames = [camera._read() for _ in range(3)]
    finally:
        camera._close()
    assert [f.sequence for f in frames] == [1, 2, 3]
    assert frames[0].image.shape == (48, 64, 3)


def test_missing_camera_is_failed_not_fatal():
    supervision = Supervision(retry_initial_s=0.05, retry_max_s=0.1)
    with open_device("cv:///dev/video-none-here", supervision=supervision) as camera:
        assert wait_for(lambda: camera.status().state == DeviceState.FAILED)
        assert "cannot open camera" in camera.status().last_error
        assert camera.sample_for("loop") is None


def test_only_the_headless_opencv_is_installed():
    assert metadata.distribution("opencv-python-headless")
    for name in ("opencv-python", "opencv-contrib-python"):
        with pytest.raises(metadata.PackageNotFoundError):
            metadata.distribution(name)

"""The OAK driver's message half through real host-only depthai pipelines (no device)."""

from __future__ import annotations

import time
from datetime import timedelta

import depthai as dai
import numpy as np
import pytest

from appliance.clock import RealClock
from drivers import open_device
from drivers.oak import (
    LEFT,
    RIGHT,
    StereoPairer,
    frame_from_message,
    intrinsics_from_calibration,
    stereo_calibration_from_handler,
)
from drivers.samples import Intrinsics
from simulator.oak import calibration_handler, make_message


class Sender(dai.node.ThreadedHostNode):
    """Sends a fixed list of images as ImgFrames, like a camera node would."""

    def __init__(self) -> None:
        super().__init__()
        self.out = self.createOutput()
        self.images: list[np.ndarray] = []

    def run(self) -> None:
        for i, image in enumerate(self.images):
            if not self.isRunning():
                return
            self.out.send(make_message(image, 100 + i, dai.CameraBoardSocket.CAM_A))


def test_imgframes_from_a_host_pipeline_become_frames():
    images = [np.full((40, 60, 3), (i, 2 * i, 3 * i), np.uint8) for i in range(1, 4)]
    images.append(np.full((40, 60), 77, np.uint8))
    pipeline = dai.Pipeline(False)
    sender = pipeline.create(Sender)
    sender.images = images
    queue = sender.out.createOutputQueue(maxSize=8, blocking=True)
    k = Intrinsics(50.0, 50.0, 30.0, 20.0, 60, 40)
    pipeline.start()
    try:
        frames = []
        for _ in images:
            message = queue.get(timedelta(seconds=10))
            frames.append(frame_from_message(message, k, RealClock(), "test"))
    finally:
        pipeline.stop()
        pipeline.wait()
    assert [f.sequence for f in frames] == [100, 101, 102, 103]
    for frame, image in zip(frames, images, strict=True):
        assert np.array_equal(frame.image, image)
        assert abs(frame.timestamp - time.time()) < 60
        assert frame.intrinsics == k


def test_calibration_handler_gives_intrinsics_and_baseline():
    k = Intrinsics(450.0, 451.0, 320.0, 200.0, 640, 400)
    handler = calibration_handler(k, baseline_m=0.075)
    half = intrinsics_from_calibration(handler, RIGHT, 320, 200)
    assert (half.fx, half.fy, half.cx, half.cy) == pytest.approx((225.0, 225.5, 160.0, 100.0))
    stereo = stereo_calibration_from_handler(handler, 640, 400)
    assert stereo.baseline_m == pytest.approx(0.075)
    _p0, p1 = stereo.projection_matrices()
    assert p1[0, 3] == pytest.approx(-450.0 * 0.075)


def test_pairer_matches_by_sequence_and_drops_orphans():
    pairer = StereoPairer(depth=2)
    image = np.zeros((4, 4), np.uint8)
    assert pairer.add("left", make_message(image, 1, LEFT)) is None
    assert pairer.add("left", make_message(image, 2, LEFT)) is None
    pair = pairer.add("right", make_message(image, 2, RIGHT))
    assert pair is not None and pair[0].getSequenceNum() == 2 == pair[1].getSequenceNum()
    assert pair[0].getInstanceNum() == LEFT.value
    assert pairer.add("right", make_message(image, 1, RIGHT)) is None  # 1 was dropped


def test_simulated_oak_camera_through_depthai():
    with open_device("sim://testcard?fps=30&transport=depthai&seed=4") as camera:
        first = camera.read(timeout=15.0)
        second = camera.read(timeout=15.0, after=first.sequence)
    assert first is not None and second is not None
    assert first.image.shape == (480, 640, 3) and first.intrinsics.fx == 600.0
    assert second.sequence > first.sequence


def test_simulated_oak_stereo_through_depthai():
    with open_device("sim://testcard-stereo?fps=30&transport=depthai") as rig:
        pair = rig.read(timeout=15.0)
    assert pair is not None
    assert pair.left.shape == pair.right.shape == (400, 640)
    assert pair.calibration.baseline_m == pytest.approx(0.075)
    # rectified: rows line up, the right image is the left shifted by the disparity
    d = round(450.0 * 0.075 / 2.0)
    left, right = pair.left.astype(float), pair.right.astype(float)
    assert np.corrcoef(left[:, d + 50:500].ravel(), right[:, 50:500 - d].ravel())[0, 1] > 0.95

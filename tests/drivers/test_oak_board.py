"""One OAK shared by its oak:// URLs, and the reconnect policy, through host-only depthai
pipelines: the real OakCamera/OakStereo and Board, with a link that feeds ImgFrames from host
nodes instead of a device."""

from __future__ import annotations

import threading
import time
from datetime import timedelta

import depthai as dai
import numpy as np
import pytest

from appliance.errors import DeviceOpenError, DeviceReadError
from drivers.base import Supervision
from drivers.oak import OakCamera, OakStereo, intrinsics_from_message
from drivers.oak_board import (
    LEFT,
    RIGHT,
    StreamSpec,
    board_for,
    pair_queues,
    rectified_pair,
    stop_pipeline,
)
from drivers.samples import Intrinsics
from drivers.url import DeviceUrl
from simulator.oak import calibration_handler
from tests.helpers import wait_for

SENSOR = Intrinsics(1000.0, 1001.0, 640.0, 480.0, 1280, 960)  # full-resolution source calibration
DISTORTION = [0.01 * (i + 1) for i in range(14)]
FAST = Supervision(stall_timeout_s=2.0, reconnect_after_s=10.0, retry_initial_s=0.05, retry_max_s=0.2)


class Feed(dai.node.ThreadedHostNode):
    """Sends frames as a camera node would: each with the sensor calibration scaled to its size."""

    def __init__(self) -> None:
        super().__init__()
        self.out = self.createOutput()
        self.out_right = self.createOutput()
        self.spec: StreamSpec | None = None
        self.first = 0

    def _message(self, image: np.ndarray, sequence: int, x_cm: float = 0.0) -> dai.ImgFrame:
        message = dai.ImgFrame()
        kind = dai.ImgFrame.Type.GRAY8 if image.ndim == 2 else dai.ImgFrame.Type.BGR888i
        message.setCvFrame(image, kind)
        message.setSequenceNum(sequence)
        message.setTimestamp(timedelta(seconds=time.monotonic()))
        transformation = dai.ImgTransformation(SENSOR.width, SENSOR.height, SENSOR.matrix().tolist(),
                                               dai.CameraModel.Perspective, DISTORTION)
        transformation.addScale(image.shape[1] / SENSOR.width, image.shape[0] / SENSOR.height)
        # where the camera sits relative to the right one (the pair's rectification needs it)
        transformation.setExtrinsics(dai.Extrinsics([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]],
                                                    dai.Point3f(x_cm, 0, 0), RIGHT))
        message.setTransformation(transformation)
        return message

    def run(self) -> None:
        spec = self.spec
        assert spec is not None
        sequence = self.first
        while self.isRunning():
            sequence += 1
            if spec.stream == "color":
                self.out.send(self._message(np.full((spec.height, spec.width, 3), 90, np.uint8), sequence))
            else:
                image = np.full((spec.height, spec.width), 60, np.uint8)
                self.out.send(self._message(image, sequence, -7.5))
                self.out_right.send(self._message(image, sequence))
            time.sleep(0.02)


class FeedLink:
    """A host-only link: one Feed per stream; ``lose()`` stops it as depthai does when the
    device is lost with its reconnection off."""

    def __init__(self, number: int) -> None:
        self.pipeline = dai.Pipeline(False)
        self.calibration = calibration_handler(SENSOR, baseline_m=0.075)
        self.number = number
        self.streams: list[str] = []
        self.closed = False

    def add_stream(self, spec: StreamSpec) -> dict[str, dai.MessageQueue]:
        feed = self.pipeline.create(Feed)
        feed.spec, feed.first = spec, 1000 * self.number
        self.streams.append(spec.stream)
        if spec.stream == "color":
            return {"color": feed.out.createOutputQueue(maxSize=2, blocking=False)}
        return {"left": feed.out.createOutputQueue(maxSize=4, blocking=False),
                "right": feed.out_right.createOutputQueue(maxSize=4, blocking=False)}

    def lose(self) -> None:
        self.pipeline.stop()

    def close(self) -> None:
        self.closed = True
        stop_pipeline(self.pipeline)


class Links:
    """The connector: counts the links made; ``hold`` keeps the next open waiting (a USB boot)."""

    def __init__(self) -> None:
        self.made: list[FeedLink] = []
        self.hold = threading.Event()
        self.hold.set()

    def __call__(self, target: str) -> FeedLink:
        assert target == "DEV1"
        self.hold.wait(10.0)
        link = FeedLink(len(self.made) + 1)
        self.made.append(link)
        return link

    def open_links(self) -> list[FeedLink]:
        return [link for link in self.made if not link.closed]


@pytest.fixture
def links():
    return Links()


@pytest.fixture
def devices(links):
    """Builds OAK streams on device DEV1 whose board uses ``links``; closes them all after."""
    made = []

    class HostCamera(OakCamera):
        def _connector(self):
            return links

    class HostStereo(OakStereo):
        def _connector(self):
            return links

    def build(stream: str):
        cls = HostCamera if stream == "color" else HostStereo
        device = cls(DeviceUrl.parse(f"oak://DEV1?stream={stream}"), name=stream, supervision=FAST)
        made.append(device)
        return device

    yield build
    for device in made:
        device.close()


def start_together(links: Links, *devices):
    """Start devices while the device is still booting, as the daemon does: one link for all."""
    links.hold.clear()
    for device in devices:
        device.start()
    links.hold.set()


def test_colour_and_stereo_of_one_device_share_one_link(links, devices):
    camera, rig = devices("color"), devices("stereo")
    start_together(links, camera, rig)
    frame, pair = camera.read(timeout=15.0), rig.read(timeout=15.0)
    assert frame is not None and pair is not None
    assert len(links.made) == 1 and sorted(links.made[0].streams) == ["color", "stereo"]
    assert frame.image.shape == (480, 640, 3) and pair.left.shape == (400, 640)  # the defaults


def test_intrinsics_come_from_each_frame(links, devices):
    camera, rig = devices("color"), devices("stereo")
    start_together(links, camera, rig)
    frame, pair = camera.read(timeout=15.0), rig.read(timeout=15.0)
    assert frame is not None and pair is not None
    k = frame.intrinsics
    assert (k.fx, k.fy, k.cx, k.cy) == pytest.approx((500.0, 500.5, 320.0, 240.0))
    assert (k.width, k.height) == (640, 480)
    assert k.distortion == pytest.approx(DISTORTION)  # all 14 terms
    rectified = pair.calibration.intrinsics  # 1280x960 scaled to 640x400: x by 1/2, y by 5/12
    assert (rectified.fx, rectified.fy, rectified.cy) == pytest.approx((500.0, 1001.0 * 400 / 960, 200.0))
    assert pair.calibration.baseline_m == pytest.approx(0.075)  # from the device calibration


def test_closing_one_stream_keeps_the_other_and_the_last_closes_the_device(links, devices):
    camera, rig = devices("color"), devices("stereo")
    start_together(links, camera, rig)
    assert camera.read(timeout=15.0) is not None and rig.read(timeout=15.0) is not None
    camera.close()
    last = rig.read(timeout=15.0)
    assert rig.read(timeout=15.0, after=last.sequence) is not None  # still streaming
    assert links.open_links() == links.made
    rig.close()
    assert links.open_links() == [] and len(links.made) == 1


def test_device_loss_reopens_every_stream_on_a_new_link(links, devices):
    camera, rig = devices("color"), devices("stereo")
    start_together(links, camera, rig)
    assert camera.read(timeout=15.0) is not None and rig.read(timeout=15.0) is not None
    links.made[0].lose()
    assert camera.read(timeout=15.0, after=2000) is not None  # sequences of the second link
    assert rig.read(timeout=15.0, after=2000) is not None
    assert len(links.made) == 2 and links.open_links() == [links.made[1]]
    assert wait_for(lambda: camera.status().reconnects == 1 and rig.status().reconnects == 1)
    assert "closed" in camera.status().last_error or "not running" in camera.status().last_error


def test_a_stream_started_later_rebuilds_the_link_with_both(links, devices):
    camera = devices("color")
    camera.start()
    assert camera.read(timeout=15.0) is not None
    rig = devices("stereo")
    rig.start()
    assert rig.read(timeout=15.0) is not None
    assert camera.read(timeout=15.0, after=2000) is not None  # the camera moved to the new link
    assert len(links.made) == 2 and links.made[0].closed
    assert sorted(links.made[1].streams) == ["color", "stereo"]


def test_a_closed_queue_is_a_read_error_and_an_unregistered_stream_cannot_attach(links):
    board = board_for("DEV1", links)
    board.register("a", StreamSpec("color", 64, 48, 30.0))
    attachment = board.attach("a")
    try:
        assert attachment.queues["color"].get(timedelta(seconds=10)) is not None
        links.made[0].lose()
        with pytest.raises(dai.MessageQueue.QueueException):
            while True:
                attachment.queues["color"].get(timedelta(seconds=10))
        with pytest.raises(DeviceOpenError, match="not registered"):
            board.attach("b")
    finally:
        board.detach("a", attachment.generation)
    assert links.made[0].closed and not board.is_open


def test_frames_without_a_transformation_have_no_intrinsics_and_other_models_are_refused():
    message = dai.ImgFrame()
    message.setCvFrame(np.zeros((4, 4), np.uint8), dai.ImgFrame.Type.GRAY8)
    assert intrinsics_from_message(message) is None
    message.setTransformation(dai.ImgTransformation(4, 4, np.eye(3).tolist(), dai.CameraModel.Fisheye,
                                                    [0.0] * 4))
    with pytest.raises(DeviceReadError, match="Fisheye"):
        intrinsics_from_message(message)


def test_the_rvc4_pair_goes_through_a_rectification_node_host_only():
    """The RVC4 shape as depthai builds it, with the Rectification node run on the host."""
    pipeline = dai.Pipeline(False)
    feed = pipeline.create(Feed)
    feed.spec = StreamSpec("stereo", 320, 200, 30.0)
    left, right = rectified_pair(pipeline, feed.out, feed.out_right, (320, 200), dai.Platform.RVC4,
                                 on_host=True)
    rectifiers = [n for n in pipeline.getAllNodes() if isinstance(n, dai.node.Rectification)]
    assert len(rectifiers) == 1 and (left, right) == (rectifiers[0].output1, rectifiers[0].output2)
    queues = pair_queues(left, right)
    pipeline.start()
    try:
        pair = [queues[side].get() for side in ("left", "right")]
    finally:
        stop_pipeline(pipeline)
    assert [(m.getWidth(), m.getHeight()) for m in pair] == [(320, 200), (320, 200)]
    assert pair[0].getSequenceNum() == pair[1].getSequenceNum()


class NodeRecorder:
    """Stands in for a device pipeline: depthai builds no device node (Camera, StereoDepth)
    without a device, so the RVC2 choice is checked on what is asked of the pipeline."""

    def __init__(self) -> None:
        self.created: list[type] = []

    def create(self, node_type: type):  # type: ignore[no-untyped-def]
        self.created.append(node_type)
        recorder = self

        class Built:
            rectifiedLeft, rectifiedRight = "rectifiedLeft", "rectifiedRight"

            def build(self, *outputs):  # type: ignore[no-untyped-def]
                recorder.inputs = outputs
                return self

        return Built()


@pytest.mark.parametrize("platform", [dai.Platform.RVC2, dai.Platform.RVC3])
def test_off_rvc4_the_pair_is_stereo_depths_rectified_outputs(platform):
    recorder = NodeRecorder()
    pair = rectified_pair(recorder, "mono left", "mono right", (640, 400), platform)  # type: ignore[arg-type]
    assert recorder.created == [dai.node.StereoDepth]  # no Rectification node (RVC4 only)
    assert recorder.inputs == ("mono left", "mono right")
    assert pair == ("rectifiedLeft", "rectifiedRight")
    assert (LEFT, RIGHT) == (dai.CameraBoardSocket.CAM_B, dai.CameraBoardSocket.CAM_C)

"""``oak://`` Luxonis OAK devices through depthai 3: the colour camera or the rectified mono pair.

    oak://?stream=color&width=640&height=480&fps=30
    oak://14442C10D13EABCE00?stream=stereo&width=640&height=400

Two halves. The message half (``frame_from_message``, ``StereoPairer``, the calibration
readers) turns ``dai.ImgFrame`` messages and a ``dai.CalibrationHandler`` into our samples; it
is tested through host-only pipelines and is what the simulated OAK uses too. The device half
(``_build_pipeline`` of ``OakCamera``/``OakStereo``) is written against the depthai 3 API and is
untested without hardware.
"""

from __future__ import annotations

import os
import time
from collections import OrderedDict
from datetime import timedelta
from typing import Any

# depthai warns on import when no USB stack is reachable (containers, CI); keep its log to
# errors unless the operator asked for more with DEPTHAI_LEVEL.
os.environ.setdefault("DEPTHAI_LEVEL", "error")
import depthai as dai
import numpy as np

from appliance.clock import Clock
from appliance.errors import DeviceOpenError, DeviceReadError, DeviceUrlError
from drivers.base import Camera, Device, StereoCamera
from drivers.samples import Frame, Intrinsics, StereoCalibration, StereoFrame
from drivers.url import DeviceUrl, Option, choice, non_negative_int, positive_float

LEFT = dai.CameraBoardSocket.CAM_B
RIGHT = dai.CameraBoardSocket.CAM_C
COLOR = dai.CameraBoardSocket.CAM_A
POLL = timedelta(milliseconds=200)

OAK_OPTIONS = {
    "stream": Option(choice("color", "stereo"), "color", "colour camera or rectified mono pair"),
    "width": Option(non_negative_int, 640, "output width in pixels"),
    "height": Option(non_negative_int, 480, "output height in pixels"),
    "fps": Option(positive_float, 30.0, "frames per second"),
}


# -- the message half ---------------------------------------------------------------------------
def stamp_to_wall(stamp: timedelta, clock: Clock) -> float:
    """depthai stamps messages on the host's steady clock; convert to epoch seconds."""
    return clock.wall() - (time.monotonic() - stamp.total_seconds())


def image_from_message(message: dai.ImgFrame) -> np.ndarray:
    """BGR uint8 for colour types, grey uint8 for mono ones."""
    image = message.getCvFrame()
    if image.dtype != np.uint8:
        raise DeviceReadError(f"ImgFrame {message.getSequenceNum()}: unsupported dtype {image.dtype}")
    return np.ascontiguousarray(image)


def frame_from_message(
    message: dai.ImgFrame, intrinsics: Intrinsics | None, clock: Clock, source: str = "oak"
) -> Frame:
    return Frame(
        image=image_from_message(message),
        timestamp=stamp_to_wall(message.getTimestamp(), clock),
        sequence=int(message.getSequenceNum()),
        intrinsics=intrinsics,
        source=source,
    )


def intrinsics_from_calibration(
    handler: dai.CalibrationHandler, socket: dai.CameraBoardSocket, width: int, height: int
) -> Intrinsics:
    try:
        k = np.asarray(handler.getCameraIntrinsics(socket, width, height), dtype=float)
        distortion = tuple(float(d) for d in handler.getDistortionCoefficients(socket)[:5])
    except RuntimeError as exc:
        raise DeviceOpenError(f"calibration has no intrinsics for {socket}: {exc}") from exc
    return Intrinsics(
        fx=k[0, 0], fy=k[1, 1], cx=k[0, 2], cy=k[1, 2], width=width, height=height,
        distortion=distortion + (0.0,) * (5 - len(distortion)),
    )


def stereo_calibration_from_handler(
    handler: dai.CalibrationHandler, width: int, height: int
) -> StereoCalibration:
    """Rectified pair calibration: depthai rectifies both images to the right camera's
    intrinsics; the baseline is the calibrated left-right distance (cm in depthai, m here)."""
    intrinsics = intrinsics_from_calibration(handler, RIGHT, width, height)
    baseline_cm = handler.getBaselineDistance(RIGHT, LEFT, useSpecTranslation=False)
    if not baseline_cm > 0:
        raise DeviceOpenError(f"calibration gives a baseline of {baseline_cm} cm")
    rectified = Intrinsics(intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy,
                           width, height)
    return StereoCalibration(intrinsics=rectified, baseline_m=baseline_cm / 100.0)


class StereoPairer:
    """Pairs left and right messages by sequence number; unmatched ones are dropped when old."""

    def __init__(self, depth: int = 8) -> None:
        self._pending: dict[str, OrderedDict[int, dai.ImgFrame]] = {
            "left": OrderedDict(), "right": OrderedDict()
        }
        self._depth = depth

    def add(self, side: str, message: dai.ImgFrame) -> tuple[dai.ImgFrame, dai.ImgFrame] | None:
        other = "right" if side == "left" else "left"
        sequence = int(message.getSequenceNum())
        match = self._pending[other].pop(sequence, None)
        if match is not None:
            for older in [s for s in self._pending[other] if s < sequence]:
                del self._pending[other][older]
            return (message, match) if side == "left" else (match, message)
        pending = self._pending[side]
        pending[sequence] = message
        while len(pending) > self._depth:
            pending.popitem(last=False)
        return None


# -- devices ------------------------------------------------------------------------------------
class _OakDevice(Device):
    """Shared pipeline handling; subclasses say which queues to build and how to read them."""

    OPTIONS = OAK_OPTIONS

    def __init__(self, url: DeviceUrl, **kwargs: Any) -> None:
        super().__init__(url, **kwargs)
        self._pipeline: dai.Pipeline | None = None
        self._queues: dict[str, dai.MessageQueue] = {}
        self._handler: dai.CalibrationHandler | None = None

    def _open(self) -> None:
        try:
            self._pipeline, self._queues, self._handler = self._build_pipeline()
            self._pipeline.start()
        except RuntimeError as exc:
            self._close()
            raise DeviceOpenError(f"depthai: {exc}") from exc
        self._opened()

    def _close(self) -> None:
        pipeline, self._pipeline = self._pipeline, None
        self._queues = {}
        if pipeline is not None:
            try:
                pipeline.stop()
                pipeline.wait()
            except RuntimeError as exc:
                self.log.warning("depthai pipeline stop: %s", exc)

    def _opened(self) -> None:
        """Called after the pipeline started (read calibration)."""

    def _get(self, name: str, timeout: timedelta = POLL) -> dai.ImgFrame | None:
        if self._pipeline is None or not self._pipeline.isRunning():
            raise DeviceReadError("depthai pipeline is not running (device gone?)")
        try:
            message = self._queues[name].get(timeout)
        except RuntimeError as exc:
            raise DeviceReadError(f"depthai queue {name}: {exc}") from exc
        if message is not None and not isinstance(message, dai.ImgFrame):
            raise DeviceReadError(f"depthai queue {name}: unexpected {type(message).__name__}")
        return message

    def _device_pipeline(self) -> dai.Pipeline:
        """Open the named device (or the first one) and make a pipeline on it. Untested."""
        target = self.url.target.strip("/")
        try:
            device = dai.Device(dai.DeviceInfo(target)) if target else dai.Device()
        except RuntimeError as exc:
            raise DeviceOpenError(f"no OAK device {target or '(any)'}: {exc}") from exc
        return dai.Pipeline(device)

    def _build_pipeline(self) -> tuple[dai.Pipeline, dict[str, dai.MessageQueue], Any]:
        raise NotImplementedError


class OakCamera(_OakDevice, Camera):
    """The OAK colour camera, BGR frames with the factory calibration's intrinsics."""

    def __init__(self, url: DeviceUrl, **kwargs: Any) -> None:
        super().__init__(url, **kwargs)
        self._intrinsics: Intrinsics | None = None

    def _build_pipeline(self):  # type: ignore[no-untyped-def]
        pipeline = self._device_pipeline()
        size = (self.options["width"], self.options["height"])
        camera = pipeline.create(dai.node.Camera).build(COLOR)
        output = camera.requestOutput(size, dai.ImgFrame.Type.BGR888i, fps=self.options["fps"])
        queue = output.createOutputQueue(maxSize=2, blocking=False)
        return pipeline, {"color": queue}, pipeline.getDefaultDevice().readCalibration()

    def _opened(self) -> None:
        if self._handler is not None:
            self._intrinsics = intrinsics_from_calibration(
                self._handler, COLOR, self.options["width"], self.options["height"]
            )

    def _read(self) -> Frame | None:
        message = self._get("color")
        if message is None:
            return None
        return frame_from_message(message, self._intrinsics, self.clock, self.url.text)


class OakStereo(_OakDevice, StereoCamera):
    """The rectified mono pair (StereoDepth's rectified outputs), paired by sequence number."""

    def __init__(self, url: DeviceUrl, **kwargs: Any) -> None:
        super().__init__(url, **kwargs)
        self._pairer = StereoPairer()
        self._calibration: StereoCalibration | None = None

    def _build_pipeline(self):  # type: ignore[no-untyped-def]
        pipeline = self._device_pipeline()
        size = (self.options["width"], self.options["height"])
        fps = self.options["fps"]
        left = pipeline.create(dai.node.Camera).build(LEFT)
        right = pipeline.create(dai.node.Camera).build(RIGHT)
        stereo = pipeline.create(dai.node.StereoDepth)
        left.requestOutput(size, dai.ImgFrame.Type.GRAY8, fps=fps).link(stereo.left)
        right.requestOutput(size, dai.ImgFrame.Type.GRAY8, fps=fps).link(stereo.right)
        queues = {
            "left": stereo.rectifiedLeft.createOutputQueue(maxSize=4, blocking=False),
            "right": stereo.rectifiedRight.createOutputQueue(maxSize=4, blocking=False),
        }
        return pipeline, queues, pipeline.getDefaultDevice().readCalibration()

    def _opened(self) -> None:
        self._pairer = StereoPairer()
        if self._handler is None:
            raise DeviceOpenError("stereo needs a calibration")
        self._calibration = stereo_calibration_from_handler(
            self._handler, self.options["width"], self.options["height"]
        )

    def _read(self) -> StereoFrame | None:
        for side in ("left", "right"):
            message = self._get(side, timeout=timedelta(milliseconds=100))
            if message is None:
                continue
            pair = self._pairer.add(side, message)
            if pair is not None:
                return self._pair_to_frame(*pair)
        return None

    def _pair_to_frame(self, left: dai.ImgFrame, right: dai.ImgFrame) -> StereoFrame:
        assert self._calibration is not None
        return StereoFrame(
            left=image_from_message(left),
            right=image_from_message(right),
            timestamp=stamp_to_wall(left.getTimestamp(), self.clock),
            sequence=int(left.getSequenceNum()),
            calibration=self._calibration,
            source=self.url.text,
        )


def open_oak(url: DeviceUrl, **kwargs: Any) -> Device:
    stream = url.query.get("stream", "color")
    if stream == "color":
        return OakCamera(url, **kwargs)
    if stream == "stereo":
        return OakStereo(url, **kwargs)
    raise DeviceUrlError(f"device URL {url.text!r}: stream must be color or stereo, not {stream!r}")

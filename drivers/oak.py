"""``oak://`` Luxonis OAK devices through depthai 3: the colour camera or the rectified mono pair.

    oak://?stream=color&width=640&height=480&fps=30
    oak://14442C10D13EABCE00?stream=stereo&width=640&height=400

Every URL naming one device id is a stream of one shared ``dai.Device`` and pipeline
(``drivers.oak_board``): colour and stereo of one OAK-D open together. Two halves here. The
message half (``frame_from_message``, ``intrinsics_from_message``, ``StereoPairer``) turns
``dai.ImgFrame`` messages into our samples, intrinsics from each frame's transformation (exact
under the ISP's crop and scaling); it is tested through host-only pipelines and is what the
simulated OAK uses too. The device half (``OakCamera``/``OakStereo``) attaches to its board;
only ``DeviceLink`` (the nodes built on a real device) is untested without hardware.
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
from drivers.oak_board import (
    COLOR,
    LEFT,
    RIGHT,
    Attachment,
    Board,
    Connector,
    DeviceLink,
    StreamSpec,
    board_for,
)
from drivers.samples import Frame, Intrinsics, StereoCalibration, StereoFrame
from drivers.url import DeviceUrl, Option, choice, non_negative_int, positive_float

__all__ = ["COLOR", "LEFT", "RIGHT", "OakCamera", "OakStereo", "StereoPairer", "open_oak"]

POLL = timedelta(milliseconds=200)
DISTORTION_TERMS = 14  # OpenCV's rational model with thin prism and tilt: k1 k2 p1 p2 k3 k4..k6 s1..s4 tx ty


def _options(width: int, height: int) -> dict[str, Option]:
    return {
        "stream": Option(choice("color", "stereo"), "color", "colour camera or rectified mono pair"),
        "width": Option(non_negative_int, width, "output width in pixels"),
        "height": Option(non_negative_int, height, "output height in pixels"),
        "fps": Option(positive_float, 30.0, "frames per second"),
    }


COLOR_OPTIONS = _options(640, 480)
STEREO_OPTIONS = _options(640, 400)  # the mono sensors' 16:10 aspect (1280x800 OV9282)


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


def _distortion(coefficients: Any) -> tuple[float, ...]:
    values = tuple(float(d) for d in coefficients)[:DISTORTION_TERMS]
    return values + (0.0,) * (DISTORTION_TERMS - len(values))


def intrinsics_from_message(message: dai.ImgFrame) -> Intrinsics | None:
    """The frame's own intrinsics (source calibration times every crop and scale the device
    applied) with all 14 distortion terms; None when the frame carries no transformation."""
    transformation = message.getTransformation()
    if not transformation.isValid():
        return None
    model = transformation.getDistortionModel()
    if model != dai.CameraModel.Perspective:
        raise DeviceReadError(f"ImgFrame {message.getSequenceNum()}: camera model {model.name} "
                              "is not the pinhole (Perspective) model the estimators use")
    k = np.asarray(transformation.getIntrinsicMatrix(), dtype=float)
    width, height = transformation.getSize()
    return Intrinsics(fx=k[0, 0], fy=k[1, 1], cx=k[0, 2], cy=k[1, 2], width=int(width),
                      height=int(height), distortion=_distortion(transformation.getDistortionCoefficients()))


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
    """The EEPROM calibration scaled to ``width`` x ``height`` (for frames with no transformation)."""
    try:
        k = np.asarray(handler.getCameraIntrinsics(socket, width, height), dtype=float)
        distortion = _distortion(handler.getDistortionCoefficients(socket))
    except RuntimeError as exc:
        raise DeviceOpenError(f"calibration has no intrinsics for {socket}: {exc}") from exc
    return Intrinsics(fx=k[0, 0], fy=k[1, 1], cx=k[0, 2], cy=k[1, 2], width=width, height=height,
                      distortion=distortion)


def baseline_from_calibration(handler: dai.CalibrationHandler) -> float:
    """The calibrated left-right distance in metres (depthai gives cm)."""
    baseline_cm = handler.getBaselineDistance(RIGHT, LEFT, useSpecTranslation=False)
    if not baseline_cm > 0:
        raise DeviceOpenError(f"calibration gives a baseline of {baseline_cm} cm")
    return baseline_cm / 100.0


def stereo_calibration_from_handler(
    handler: dai.CalibrationHandler, width: int, height: int
) -> StereoCalibration:
    """Pair calibration from the EEPROM alone (the right camera's intrinsics, scaled)."""
    k = intrinsics_from_calibration(handler, RIGHT, width, height)
    rectified = Intrinsics(k.fx, k.fy, k.cx, k.cy, width, height)
    return StereoCalibration(intrinsics=rectified, baseline_m=baseline_from_calibration(handler))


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
    """A stream of a shared OAK: registered with its board on start, attached on open,
    detached on close (the board closes the device when no stream holds it)."""

    OPTIONS = COLOR_OPTIONS

    def __init__(self, url: DeviceUrl, **kwargs: Any) -> None:
        super().__init__(url, **kwargs)
        self._board: Board | None = None
        self._attachment: Attachment | None = None
        self._stream_id = f"{self.name}#{id(self):x}"

    def _connector(self) -> Connector:
        """How the board makes a link: a real device here, host-only pipelines in the simulator."""
        return DeviceLink.open

    def _spec(self) -> StreamSpec:
        o = self.options
        return StreamSpec(o["stream"], o["width"], o["height"], o["fps"])

    def _prepare(self) -> None:
        self._board = board_for(self.url.target.strip("/"), self._connector())
        self._board.register(self._stream_id, self._spec())

    def _release(self) -> None:
        if self._board is not None:
            self._board.unregister(self._stream_id)

    def _open(self) -> None:
        if self._board is None:
            self._prepare()
        assert self._board is not None
        self._attachment = self._board.attach(self._stream_id)
        self._opened()

    def _close(self) -> None:
        attachment, self._attachment = self._attachment, None
        if attachment is not None and self._board is not None:
            self._board.detach(self._stream_id, attachment.generation)

    def _opened(self) -> None:
        """Called after attaching (read calibration)."""

    def _get(self, name: str, timeout: timedelta = POLL) -> dai.ImgFrame | None:
        attachment = self._attachment
        if attachment is None or not attachment.pipeline.isRunning():
            raise DeviceReadError("depthai pipeline is not running (device lost?)")
        try:
            message = attachment.queues[name].get(timeout)
        except dai.MessageQueue.QueueException as exc:
            raise DeviceReadError(f"depthai queue {name} closed (device lost?): {exc}") from exc
        except RuntimeError as exc:
            raise DeviceReadError(f"depthai queue {name}: {exc}") from exc
        if message is not None and not isinstance(message, dai.ImgFrame):
            raise DeviceReadError(f"depthai queue {name}: unexpected {type(message).__name__}")
        return message


class OakCamera(_OakDevice, Camera):
    """The OAK colour camera: BGR frames, intrinsics from each frame."""

    def __init__(self, url: DeviceUrl, **kwargs: Any) -> None:
        super().__init__(url, **kwargs)
        self._fallback: Intrinsics | None = None  # from the EEPROM, for frames without a transformation

    def _opened(self) -> None:
        handler = self._attachment.calibration if self._attachment else None
        self._fallback = None if handler is None else intrinsics_from_calibration(
            handler, COLOR, self.options["width"], self.options["height"])

    def _read(self) -> Frame | None:
        message = self._get("color")
        if message is None:
            return None
        intrinsics = intrinsics_from_message(message) or self._fallback
        return frame_from_message(message, intrinsics, self.clock, self.url.text)


class OakStereo(_OakDevice, StereoCamera):
    """The rectified mono pair, paired by sequence number; intrinsics from the rectified left
    frame, baseline from the device calibration."""

    OPTIONS = STEREO_OPTIONS

    def __init__(self, url: DeviceUrl, **kwargs: Any) -> None:
        super().__init__(url, **kwargs)
        self._pairer = StereoPairer()
        self._baseline_m = 0.0
        self._calibration: StereoCalibration | None = None

    def _opened(self) -> None:
        self._pairer = StereoPairer()
        handler = self._attachment.calibration if self._attachment else None
        if handler is None:
            raise DeviceOpenError("stereo needs the device calibration (baseline)")
        self._baseline_m = baseline_from_calibration(handler)
        self._calibration = stereo_calibration_from_handler(
            handler, self.options["width"], self.options["height"])

    def _read(self) -> StereoFrame | None:
        for side in ("left", "right"):
            message = self._get(side, timeout=timedelta(milliseconds=100))
            if message is None:
                continue
            pair = self._pairer.add(side, message)
            if pair is not None:
                return self._pair_to_frame(*pair)
        return None

    def _pair_calibration(self, left: dai.ImgFrame) -> StereoCalibration:
        assert self._calibration is not None
        k = intrinsics_from_message(left)
        if k is None:
            return self._calibration
        rectified = Intrinsics(k.fx, k.fy, k.cx, k.cy, k.width, k.height)  # rectified: no distortion
        if rectified != self._calibration.intrinsics:
            self._calibration = StereoCalibration(rectified, self._baseline_m)
        return self._calibration

    def _pair_to_frame(self, left: dai.ImgFrame, right: dai.ImgFrame) -> StereoFrame:
        return StereoFrame(
            left=image_from_message(left),
            right=image_from_message(right),
            timestamp=stamp_to_wall(left.getTimestamp(), self.clock),
            sequence=int(left.getSequenceNum()),
            calibration=self._pair_calibration(left),
            source=self.url.text,
        )


def open_oak(url: DeviceUrl, **kwargs: Any) -> Device:
    stream = url.query.get("stream", "color")
    if stream == "color":
        return OakCamera(url, **kwargs)
    if stream == "stereo":
        return OakStereo(url, **kwargs)
    raise DeviceUrlError(f"device URL {url.text!r}: stream must be color or stereo, not {stream!r}")

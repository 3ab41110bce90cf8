"""A simulated OAK: scene frames sent as ``dai.ImgFrame`` messages through a host-only depthai
pipeline, read back by the real OAK driver's message half."""

from __future__ import annotations

import os
import threading
import time
from datetime import timedelta
from typing import Any

os.environ.setdefault("DEPTHAI_LEVEL", "error")  # as in drivers.oak, which may come second
import depthai as dai
import numpy as np

from appliance.errors import DeviceReadError
from drivers.oak import COLOR, LEFT, RIGHT, OakCamera, OakStereo, StereoPairer, _OakDevice
from drivers.oak_board import Connector, StreamSpec, stop_pipeline
from simulator.devices import SimulatedDevice


def make_message(image: np.ndarray, sequence: int, socket: dai.CameraBoardSocket,
                 intrinsics: Any = None) -> dai.ImgFrame:
    """An ImgFrame as a device would send it, stamped on the host's steady clock; with
    ``intrinsics`` it carries the transformation a device attaches (pinhole, 14 terms)."""
    message = dai.ImgFrame()
    kind = dai.ImgFrame.Type.GRAY8 if image.ndim == 2 else dai.ImgFrame.Type.BGR888i
    message.setCvFrame(image, kind)
    message.setSequenceNum(sequence)
    message.setTimestamp(timedelta(seconds=time.monotonic()))
    message.setInstanceNum(socket)
    if intrinsics is not None:
        distortion = [float(d) for d in intrinsics.distortion]
        message.setTransformation(dai.ImgTransformation(
            intrinsics.width, intrinsics.height, intrinsics.matrix().tolist(),
            dai.CameraModel.Perspective, distortion + [0.0] * (14 - len(distortion))))
    return message


def calibration_handler(intrinsics: Any, baseline_m: float = 0.075) -> dai.CalibrationHandler:
    """A calibration as an OAK's EEPROM holds it: same intrinsics on all three sockets."""
    handler = dai.CalibrationHandler()
    k = intrinsics.matrix().tolist()
    for socket in (COLOR, LEFT, RIGHT):
        handler.setCameraIntrinsics(socket, k, intrinsics.width, intrinsics.height)
        handler.setDistortionCoefficients(socket, [0.0] * 14)
    cm = baseline_m * 100.0
    handler.setCameraExtrinsics(LEFT, RIGHT, np.eye(3).tolist(), [-cm, 0.0, 0.0], [-cm, 0.0, 0.0])
    return handler


class SceneSource(dai.node.ThreadedHostNode):
    """Host node that renders a simulated device's scene and sends frames on ``out`` (and
    ``out_right``), each with the scene's intrinsics as its transformation."""

    def __init__(self) -> None:
        super().__init__()
        self.out = self.createOutput()
        self.out_right = self.createOutput()
        self.device: Any = None
        self.halt = threading.Event()

    def run(self) -> None:
        device = self.device
        while self.isRunning() and not self.halt.is_set():
            if not device.pacer.ready(self.halt):
                continue
            if device.faults.active("stall"):
                continue
            device.frame_index += 1
            image = device.scene.render(device.scene_time(), device.frame_index)
            if isinstance(image, tuple):
                k = device.scene.calibration.intrinsics
                self.out.send(make_message(image[0], device.frame_index, LEFT, k))
                self.out_right.send(make_message(image[1], device.frame_index, RIGHT, k))
            else:
                self.out.send(make_message(image, device.frame_index, COLOR, device.scene.intrinsics))


class HostLink:
    """The host-only stand-in for an OAK: one pipeline with a SceneSource per stream, each
    rendering its own simulated device's scene. No calibration: the scenes know theirs."""

    calibration = None

    def __init__(self) -> None:
        self.pipeline = dai.Pipeline(False)
        self.sources: list[SceneSource] = []

    @classmethod
    def open(cls, target: str) -> HostLink:
        return cls()

    def add_stream(self, spec: StreamSpec) -> dict[str, dai.MessageQueue]:
        source = self.pipeline.create(SceneSource)
        source.device = spec.source
        self.sources.append(source)
        if spec.stream == "color":
            return {"color": source.out.createOutputQueue(maxSize=4, blocking=False)}
        return {"left": source.out.createOutputQueue(maxSize=4, blocking=False),
                "right": source.out_right.createOutputQueue(maxSize=4, blocking=False)}

    def close(self) -> None:
        for source in self.sources:
            source.halt.set()
        stop_pipeline(self.pipeline)


class _SimOak(SimulatedDevice):
    """A simulated OAK stream on a host-only board (one per scenario name, as one OAK per id)."""

    clock_paced = False  # frames arrive through depthai queues, read with real-time timeouts
    STREAM = "color"

    def _connector(self) -> Connector:
        return HostLink.open

    def _spec(self) -> StreamSpec:
        return StreamSpec(self.STREAM, 0, 0, self.scene.fps, source=self)

    def _prepare(self) -> None:
        SimulatedDevice._prepare(self)
        _OakDevice._prepare(self)  # type: ignore[arg-type]  # both bases' hooks, explicitly

    def _open(self) -> None:
        self._sim_open()
        _OakDevice._open(self)  # type: ignore[arg-type]  # as above

    def _read(self):
        if self.faults.active("disconnect"):
            raise DeviceReadError("simulated OAK unplugged")
        return super()._read()


class SimOakCamera(_SimOak, OakCamera):
    pass


class SimOakStereo(_SimOak, OakStereo):
    STREAM = "stereo"

    def _opened(self) -> None:
        self._pairer = StereoPairer()
        self._calibration = self.scene.calibration
        self._baseline_m = self._calibration.baseline_m

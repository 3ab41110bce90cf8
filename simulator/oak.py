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

from drivers.oak import COLOR, LEFT, RIGHT, OakCamera, OakStereo, _OakDevice
from simulator.devices import SimulatedDevice


def make_message(image: np.ndarray, sequence: int, socket: dai.CameraBoardSocket) -> dai.ImgFrame:
    """An ImgFrame as a device would send it, stamped on the host's steady clock."""
    message = dai.ImgFrame()
    kind = dai.ImgFrame.Type.GRAY8 if image.ndim == 2 else dai.ImgFrame.Type.BGR888i
    message.setCvFrame(image, kind)
    message.setSequenceNum(sequence)
    message.setTimestamp(timedelta(seconds=time.monotonic()))
    message.setInstanceNum(socket)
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
    """Host node that renders the scene and sends frames on ``out`` (and ``out_right``)."""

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
                self.out.send(make_message(image[0], device.frame_index, LEFT))
                self.out_right.send(make_message(image[1], device.frame_index, RIGHT))
            else:
                self.out.send(make_message(image, device.frame_index, COLOR))


class _SimOak(SimulatedDevice):
    clock_paced = False  # frames arrive through depthai queues, read with real-time timeouts

    def _host_pipeline(self, names: tuple[str, ...]):  # type: ignore[no-untyped-def]
        pipeline = dai.Pipeline(False)
        source = pipeline.create(SceneSource)
        source.device = self
        self._source = source
        outputs = {"color": source.out, "left": source.out, "right": source.out_right}
        queues = {n: outputs[n].createOutputQueue(maxSize=4, blocking=False) for n in names}
        baseline = getattr(getattr(self.scene, "calibration", None), "baseline_m", 0.075)
        intrinsics = getattr(self.scene, "intrinsics", None) or self.scene.calibration.intrinsics
        return pipeline, queues, calibration_handler(intrinsics, baseline)

    def _open(self) -> None:
        self._sim_open()
        _OakDevice._open(self)  # type: ignore[arg-type]

    def _close(self) -> None:
        source = getattr(self, "_source", None)
        if source is not None:
            source.halt.set()
        super()._close()  # type: ignore[misc]

    def _read(self):  # type: ignore[no-untyped-def]
        if self.faults.active("disconnect"):
            from appliance.errors import DeviceReadError

            raise DeviceReadError("simulated OAK unplugged")
        return super()._read()  # type: ignore[misc]


class SimOakCamera(_SimOak, OakCamera):
    def _build_pipeline(self):  # type: ignore[no-untyped-def]
        return self._host_pipeline(("color",))

    def _opened(self) -> None:
        self._intrinsics = self.scene.intrinsics


class SimOakStereo(_SimOak, OakStereo):
    def _build_pipeline(self):  # type: ignore[no-untyped-def]
        return self._host_pipeline(("left", "right"))

    def _opened(self) -> None:
        from drivers.oak import StereoPairer, stereo_calibration_from_handler

        self._pairer = StereoPairer()
        k = self.scene.calibration.intrinsics
        self._calibration = stereo_calibration_from_handler(self._handler, k.width, k.height)

"""One physical OAK shared by every ``oak://`` URL that names it.

A device runs one pipeline, so the colour camera and the stereo pair of one OAK-D are two
streams of one ``dai.Device``. ``Board`` (one per device id, kept in a module table like
python-can's virtual channels) builds a *link* (device + pipeline) with every registered
stream, hands each stream its queues, and closes the link when the last stream detaches.

Generations: a link that stopped (device lost: depthai's own reconnection is off, so the
pipeline stops) or that lacks a newly registered stream is closed and rebuilt by the next
stream to attach; the others then see their queues closed, fail a read and attach again.
One reconnect policy, the device supervisor's.

The link is made by a *connector* (``DeviceLink.open`` for hardware; the simulator and tests
pass one that builds host-only pipelines), so the sharing logic runs without a device.
"""

from __future__ import annotations

import logging
import os
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

os.environ.setdefault("DEPTHAI_LEVEL", "error")  # as in drivers.oak: quiet where no USB stack is
import depthai as dai

from appliance.errors import DeviceOpenError

log = logging.getLogger("fieldsense.oak")

COLOR = dai.CameraBoardSocket.CAM_A
LEFT = dai.CameraBoardSocket.CAM_B
RIGHT = dai.CameraBoardSocket.CAM_C


@dataclass(frozen=True, slots=True)
class StreamSpec:
    """What one ``oak://`` URL wants of its device: ``color`` or ``stereo``, size in px, rate in
    Hz; ``source`` is the host-side object that feeds a host-only link (None on hardware)."""

    stream: str
    width: int
    height: int
    fps: float
    source: Any = None


class Link(Protocol):
    """One opened device with its pipeline (not yet started when returned by a connector)."""

    pipeline: dai.Pipeline
    calibration: dai.CalibrationHandler | None

    def add_stream(self, spec: StreamSpec) -> dict[str, dai.MessageQueue]: ...

    def close(self) -> None: ...


Connector = Callable[[str], Link]


def rectified_pair(pipeline: dai.Pipeline, left: dai.Node.Output, right: dai.Node.Output,
                   size: tuple[int, int], platform: dai.Platform,
                   on_host: bool = False) -> tuple[dai.Node.Output, dai.Node.Output]:
    """The rectified (left, right) outputs made from the two mono outputs: a Rectification node on
    RVC4, the only platform depthai implements it on for a device; elsewhere (RVC2: the OAK-D
    family) a StereoDepth node's rectifiedLeft/rectifiedRight, its depth output left unread.
    ``on_host``: run the Rectification node on the host (host-only pipelines)."""
    if platform == dai.Platform.RVC4:
        rectify = pipeline.create(dai.node.Rectification).setOutputSize(size)
        if on_host:
            rectify.setRunOnHost(True)
        left.link(rectify.input1)
        right.link(rectify.input2)
        return rectify.output1, rectify.output2
    stereo = pipeline.create(dai.node.StereoDepth).build(left, right)
    return stereo.rectifiedLeft, stereo.rectifiedRight


def stop_pipeline(pipeline: dai.Pipeline) -> None:
    """Stop and wait for ``pipeline`` (a stopped one too), logging what depthai raises."""
    try:
        pipeline.stop()
        pipeline.wait()
    except (RuntimeError, dai.MessageQueue.QueueException) as exc:
        log.warning("depthai pipeline stop: %s", exc)


def pair_queues(left: dai.Node.Output, right: dai.Node.Output) -> dict[str, dai.MessageQueue]:
    return {"left": left.createOutputQueue(maxSize=4, blocking=False),
            "right": right.createOutputQueue(maxSize=4, blocking=False)}


class DeviceLink:
    """A real OAK: depthai's reconnection disabled and the pipeline stopped on device loss, so
    a lost device ends the generation and the supervisor reopens it. Untested without hardware."""

    def __init__(self, device: dai.Device) -> None:
        self.device = device
        self.pipeline = dai.Pipeline(device)
        self.pipeline.setStopOnDeviceLoss(True)
        self.calibration: dai.CalibrationHandler | None = device.readCalibration()
        self.platform = device.getPlatform()

    @classmethod
    def open(cls, target: str) -> DeviceLink:
        try:
            device = dai.Device(dai.DeviceInfo(target)) if target else dai.Device()
        except RuntimeError as exc:
            raise DeviceOpenError(f"no OAK device {target or '(any)'}: {exc}") from exc
        device.setMaxReconnectionAttempts(0)
        try:
            return cls(device)
        except RuntimeError as exc:
            device.close()
            raise DeviceOpenError(f"OAK {target or '(any)'}: {exc}") from exc

    def add_stream(self, spec: StreamSpec) -> dict[str, dai.MessageQueue]:
        size = (spec.width, spec.height)
        if spec.stream == "color":
            camera = self.pipeline.create(dai.node.Camera).build(COLOR)
            output = camera.requestOutput(size, dai.ImgFrame.Type.BGR888i, fps=spec.fps)
            return {"color": output.createOutputQueue(maxSize=2, blocking=False)}
        left, right = (self.pipeline.create(dai.node.Camera).build(socket).requestOutput(
            size, dai.ImgFrame.Type.GRAY8, fps=spec.fps) for socket in (LEFT, RIGHT))
        return pair_queues(*rectified_pair(self.pipeline, left, right, size, self.platform))

    def close(self) -> None:
        stop_pipeline(self.pipeline)
        try:
            self.device.close()
        except RuntimeError as exc:
            log.warning("depthai device close: %s", exc)


@dataclass(frozen=True, slots=True)
class Attachment:
    """What a stream gets from its board: its queues, the device calibration, the generation."""

    queues: dict[str, dai.MessageQueue]
    calibration: dai.CalibrationHandler | None
    generation: int
    pipeline: dai.Pipeline


class Board:
    """The streams of one device id and the link they share."""

    def __init__(self, target: str, connector: Connector) -> None:
        self.target = target
        self.connector = connector
        self._lock = threading.Lock()  # the link: held while a device opens (seconds)
        self._wanted_lock = threading.Lock()  # registrations: never waits on a device
        self._wanted: dict[str, StreamSpec] = {}  # stream id -> spec, from start to close
        self._link: Link | None = None
        self._queues: dict[str, dict[str, dai.MessageQueue]] = {}  # of the current link
        self._generation = 0
        self._attached: dict[str, int] = {}  # stream id -> generation it attached to

    def register(self, stream_id: str, spec: StreamSpec) -> None:
        with self._wanted_lock:
            self._wanted[stream_id] = spec

    def unregister(self, stream_id: str) -> None:
        with self._wanted_lock:
            self._wanted.pop(stream_id, None)

    def attach(self, stream_id: str) -> Attachment:
        """The stream's queues on a running link, building (or rebuilding) it when needed."""
        with self._lock:
            if stream_id not in self._wanted_now():
                raise DeviceOpenError(f"OAK {self.target or '(any)'}: stream {stream_id} not registered")
            if self._link is not None and (
                not self._link.pipeline.isRunning() or stream_id not in self._queues
            ):
                self._drop_link()
            if self._link is None:
                self._build_link()
            assert self._link is not None
            self._attached[stream_id] = self._generation
            return Attachment(self._queues[stream_id], self._link.calibration, self._generation,
                              self._link.pipeline)

    def detach(self, stream_id: str, generation: int) -> None:
        """The stream let go of ``generation``; the link closes when no stream holds it."""
        with self._lock:
            if self._attached.get(stream_id) == generation:
                del self._attached[stream_id]
            if generation == self._generation and not self._users():
                self._drop_link()

    @property
    def is_open(self) -> bool:
        return self._link is not None

    def _users(self) -> list[str]:
        return [s for s, g in self._attached.items() if g == self._generation]

    def _wanted_now(self) -> dict[str, StreamSpec]:
        with self._wanted_lock:
            return dict(self._wanted)

    def _build_link(self) -> None:
        link = self.connector(self.target)  # the slow part: streams registering meanwhile join
        wanted = self._wanted_now()
        try:
            queues = {sid: link.add_stream(spec) for sid, spec in wanted.items()}
            link.pipeline.start()
        except RuntimeError as exc:
            link.close()
            raise DeviceOpenError(f"OAK {self.target or '(any)'}: depthai: {exc}") from exc
        except BaseException:
            link.close()
            raise
        self._link, self._queues = link, queues
        self._generation += 1
        log.info("OAK %s: pipeline %d started with %s", self.target or "(any)", self._generation,
                 ", ".join(spec.stream for spec in wanted.values()))

    def _drop_link(self) -> None:
        link, self._link, self._queues = self._link, None, {}
        if link is not None:
            link.close()


_BOARDS: dict[tuple[Connector, str], Board] = {}
_BOARDS_LOCK = threading.Lock()


def board_for(target: str, connector: Connector) -> Board:
    """The one board for device ``target`` ("" = the first OAK found) made by ``connector``."""
    with _BOARDS_LOCK:
        key = (connector, target)
        board = _BOARDS.get(key)
        if board is None:
            board = _BOARDS[key] = Board(target, connector)
        return board

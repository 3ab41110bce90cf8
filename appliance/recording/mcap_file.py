"""One MCAP file of what devices gave: the topics and schemas (docs/recording.md is the contract),
a writer that keeps the file readable whatever happens, and a reader that reads what was written.

Images are ``foxglove.RawImage`` (or ``foxglove.CompressedImage``, PNG), calibrations
``foxglove.CameraCalibration``, a tracker line's bytes ``google.protobuf.BytesValue`` and its
decoded records JSON (``fieldsense.TrackerRecord``); every log time is the capture time in
nanoseconds since the epoch. The writer closes a chunk at ``chunk_bytes`` of data or
``chunk_seconds`` after its first message and flushes it to the file at once, so a killed
process or a full disk loses at most the chunk being written.
"""

from __future__ import annotations

import contextlib
import errno
import json
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from appliance.errors import FieldsenseError, InputError
from drivers.samples import Frame, Intrinsics, StereoFrame, TrackerRecord

METADATA_NAME = "fieldsense"  # the metadata record: config (TOML) and devices (JSON)
CHUNK_BYTES = 4 * 1024 * 1024
CHUNK_SECONDS = 1.0
SUMMARY_MARGIN = 1024 * 1024  # room --max-bytes keeps for the last chunk's overhead and summary
RECORD_SCHEMA = "fieldsense.TrackerRecord"
RECORD_JSON_SCHEMA = {
    "type": "object",
    "properties": {
        "station": {"type": "integer"}, "timestamp": {"type": "number", "description": "epoch s"},
        "position": {"type": "array", "items": {"type": "number"}, "description": "in units"},
        "quaternion": {"type": ["array", "null"], "items": {"type": "number"},
                       "description": "w, x, y, z"},
        "euler_deg": {"type": ["array", "null"], "items": {"type": "number"},
                      "description": "azimuth, elevation, roll"},
        "status": {"type": "string"}, "units": {"type": "string", "enum": ["cm", "in"]},
    },
}
ENCODINGS = {(2, 1): "mono8", (3, 1): "bgr8"}  # (ndim, bytes per channel) -> RawImage encoding


class RecordingError(FieldsenseError):
    """A recording cannot be written (a full disk, a closed file)."""


class DiskFull(RecordingError):
    """The file system holding the recording is full."""


def ns(seconds: float) -> int:
    return round(seconds * 1e9)


def distortion_model(terms: int) -> str:
    """The Foxglove/ROS model name for an OpenCV distortion vector of ``terms`` terms."""
    return {4: "plumb_bob", 5: "plumb_bob", 8: "rational_polynomial"}.get(terms, f"opencv_{terms}")


def calibration_message(intrinsics: Intrinsics, frame_id: str, stamp: float,
                        baseline_m: float = 0.0) -> Any:
    """``foxglove.CameraCalibration``; a right camera's ``P[3] = -fx * baseline_m`` (as ROS)."""
    from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration

    k = intrinsics
    message = CameraCalibration(frame_id=frame_id, width=k.width, height=k.height,
                                distortion_model=distortion_model(len(k.distortion)),
                                D=list(k.distortion), K=[k.fx, 0, k.cx, 0, k.fy, k.cy, 0, 0, 1],
                                R=[1, 0, 0, 0, 1, 0, 0, 0, 1],
                                P=[k.fx, 0, k.cx, -k.fx * baseline_m, 0, k.fy, k.cy, 0, 0, 0, 1, 0])
    message.timestamp.FromNanoseconds(ns(stamp))
    return message


def image_message(image: np.ndarray, frame_id: str, stamp: float, png: bool = False) -> Any:
    """``foxglove.RawImage`` (bgr8 or mono8), or with ``png`` a lossless ``CompressedImage``."""
    if png:
        import cv2
        from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

        ok, encoded = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        if not ok:
            raise RecordingError(f"{frame_id}: PNG encoding failed")
        message = CompressedImage(frame_id=frame_id, format="png", data=encoded.tobytes())
    else:
        from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

        if image.ndim == 3 and image.shape[2] == 1:
            image = image[:, :, 0]
        encoding = ENCODINGS[(image.ndim, image.itemsize)]
        message = RawImage(frame_id=frame_id, width=image.shape[1], height=image.shape[0],
                           encoding=encoding, step=image.strides[0],
                           data=np.ascontiguousarray(image).tobytes())
    message.timestamp.FromNanoseconds(ns(stamp))
    return message


def write_sample(writer: RecordingWriter, device: str, sample: Frame | StereoFrame,
                 calibration: bool, png: bool = False) -> int:
    """A frame's image on ``/<device>/image`` (a stereo pair's on ``/<device>/left/image`` and
    ``.../right/image``), after its calibration when ``calibration``; returns images written."""
    stamp = sample.timestamp
    if isinstance(sample, Frame):
        if calibration and sample.intrinsics is not None:
            writer.protobuf(f"/{device}/calibration",
                            calibration_message(sample.intrinsics, device, stamp), stamp)
        return int(writer.protobuf(f"/{device}/image",
                                   image_message(sample.image, device, stamp, png), stamp))
    written = 0
    for side, image, baseline in (("left", sample.left, 0.0),
                                  ("right", sample.right, sample.calibration.baseline_m)):
        frame_id = f"{device}/{side}"
        if calibration:
            writer.protobuf(f"/{frame_id}/calibration", calibration_message(
                sample.calibration.intrinsics, frame_id, stamp, baseline), stamp)
        written += writer.protobuf(f"/{frame_id}/image", image_message(image, frame_id, stamp, png),
                                   stamp)
    return written


TRUTH_SCHEMA = "fieldsense.Truth"
TRUTH_JSON_SCHEMA = {"type": "object", "description": "a simulated scene's ground truth at "
                     "time t (s from the scene's start); the other keys are the scene's own"}


def write_truth(writer: RecordingWriter, device: str, truth: Mapping[str, Any], stamp: float) -> None:
    """A simulated scene's ground truth on ``/truth/<device>`` (JSON)."""
    writer.json(f"/truth/{device}", TRUTH_SCHEMA, TRUTH_JSON_SCHEMA,
                json.dumps(dict(truth), default=float).encode(), stamp)


def record_json(record: TrackerRecord) -> bytes:
    return json.dumps({"station": record.station, "timestamp": record.timestamp,
                       "position": list(record.position),
                       "quaternion": None if record.quaternion is None else list(record.quaternion),
                       "euler_deg": None if record.euler_deg is None else list(record.euler_deg),
                       "status": record.status, "units": record.units}).encode()


class RecordingWriter:
    """Thread-safe MCAP writer. ``protobuf(topic, message, stamp)``, ``json(topic, schema_name,
    json_schema, payload, stamp)``; ``close()`` writes the summary. Raises DiskFull when the file
    system is full (what was flushed stays readable) and stops taking messages once
    ``max_bytes`` (0: no bound) would be passed (``full`` then says so)."""

    def __init__(self, path: str | Path, metadata: Mapping[str, str], compression: str = "lz4",
                 max_bytes: int = 0, chunk_bytes: int = CHUNK_BYTES,
                 chunk_seconds: float = CHUNK_SECONDS,
                 channel_metadata: Mapping[str, Mapping[str, str]] | None = None) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self.max_bytes, self.chunk_bytes, self.chunk_seconds = max_bytes, chunk_bytes, chunk_seconds
        self.channel_metadata = dict(channel_metadata or {})
        self.messages = 0
        self.chunks = 0
        self.full = False  # max_bytes reached
        self._lock = threading.Lock()
        self._pending = 0  # bytes of messages in the open chunk
        self._chunk_opened: float | None = None  # monotonic s of the open chunk's first message
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._broken = False
        try:
            self._stream: BinaryIO = open(self.path, "wb")  # noqa: SIM115  # closed in close()
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot create: {exc.strerror}") from exc
        kind = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD}[compression]
        # the library's own size bound is never reached: chunks are closed here (flush)
        self._mcap = Writer(self._stream, chunk_size=1 << 40, compression=kind)
        self._guard(lambda: self._begin(metadata))

    def _begin(self, metadata: Mapping[str, str]) -> None:
        """The header and the metadata record, on disk before the first chunk."""
        self._mcap.start(profile="", library="fieldsense")
        self._mcap.add_metadata(METADATA_NAME, dict(metadata))
        self._stream.flush()

    @property
    def bytes_written(self) -> int:
        return self._stream.tell() if not self._stream.closed else self.path.stat().st_size

    def protobuf(self, topic: str, message: Any, stamp: float) -> bool:
        from mcap_protobuf.schema import build_file_descriptor_set

        name = type(message).DESCRIPTOR.full_name
        return self._add(topic, name, "protobuf", "protobuf",
                         lambda: build_file_descriptor_set(type(message)).SerializeToString(),
                         message.SerializeToString(), stamp)

    def json(self, topic: str, schema_name: str, json_schema: Mapping[str, Any], payload: bytes,
             stamp: float) -> bool:
        return self._add(topic, schema_name, "jsonschema", "json",
                         lambda: json.dumps(json_schema).encode(), payload, stamp)

    def _add(self, topic: str, schema_name: str, schema_encoding: str, message_encoding: str,
             schema_data: Any, data: bytes, stamp: float) -> bool:
        """False when the message was not taken (max_bytes reached, or the writer broke)."""
        with self._lock:
            if self.full or self._broken or self._stream.closed:
                return False
            if self._pending and (self._pending + len(data) > self.chunk_bytes or
                                  time.monotonic() - (self._chunk_opened or 0.0) >= self.chunk_seconds):
                self._close_chunk()
                if self.full:
                    return False
            channel = self._channels.get(topic)
            if channel is None:
                schema = self._schemas.get(schema_name)
                if schema is None:
                    schema = self._schemas[schema_name] = self._mcap.register_schema(
                        schema_name, schema_encoding, schema_data())
                channel = self._channels[topic] = self._mcap.register_channel(
                    topic, message_encoding, schema, dict(self.channel_metadata.get(topic, {})))
            when = ns(stamp)
            self._mcap.add_message(channel, when, data, when, self.messages)
            self.messages += 1
            if not self._pending:
                self._chunk_opened = time.monotonic()
            self._pending += len(data)
            return True

    def flush_due(self) -> None:
        """Close the open chunk when it is ``chunk_seconds`` old (call it now and then, so a
        quiet channel's messages reach the file too)."""
        with self._lock:
            if self._pending and not self._broken and \
                    time.monotonic() - (self._chunk_opened or 0.0) >= self.chunk_seconds:
                self._close_chunk()

    def _close_chunk(self) -> None:
        self._guard(self._mcap.flush)
        self.chunks += 1
        self._pending = 0
        if self.max_bytes and self.bytes_written + self.chunk_bytes + SUMMARY_MARGIN > self.max_bytes:
            self.full = True

    def _guard(self, action: Any) -> None:
        try:
            action()
        except OSError as exc:
            self._broken = True
            if exc.errno in (errno.ENOSPC, errno.EDQUOT):
                raise DiskFull(f"{self.path}: the file system is full after "
                               f"{self._safe_size() / 1e6:.1f} MB; the recording stops here "
                               "(what was written before reads)") from exc
            raise RecordingError(f"{self.path}: write failed: {exc.strerror}") from exc

    def _safe_size(self) -> int:
        try:
            return self.path.stat().st_size
        except OSError:
            return 0

    def close(self) -> None:
        """Write the last chunk and the summary (not after a failed write: the file then ends
        at its last whole chunk, which readers accept)."""
        with self._lock:
            try:
                if not self._broken:
                    self._guard(self._mcap.finish)
            finally:
                # a full disk: the buffered tail is lost, the chunks before it are not
                with contextlib.suppress(OSError):
                    self._stream.close()


@dataclass(frozen=True, slots=True)
class Message:
    topic: str
    schema: str
    log_time_ns: int
    data: bytes
    channel_metadata: Mapping[str, str]


class Recording:
    """A recording opened for reading: ``metadata`` (the config TOML, the devices), and
    ``messages()`` in file order up to the last whole chunk (``truncated`` then tells whether
    the file ended early: a killed recorder or a full disk)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(f"{self.path}: no such recording")
        self.truncated = False
        self._origin: int | None = None
        self.metadata: dict[str, str] = {}
        for record in self._records():
            from mcap.records import Metadata

            if isinstance(record, Metadata) and record.name == METADATA_NAME:
                self.metadata = dict(record.metadata)
                break
        if "devices" not in self.metadata:
            raise InputError(f"{self.path}: not a fieldsense recording (no {METADATA_NAME!r} "
                             "metadata record)")
        self.devices: dict[str, dict[str, Any]] = json.loads(self.metadata["devices"])
        self.config_toml = self.metadata.get("config", "")

    def first_log_time_ns(self) -> int:
        """The first chunk's earliest log time: the recording's origin (0 when it has none)."""
        from mcap.records import Chunk

        if self._origin is None:
            self._origin = 0
            for record in self._records(emit_chunks=True):
                if isinstance(record, Chunk):
                    self._origin = record.message_start_time
                    break
        return self._origin

    def _records(self, emit_chunks: bool = False) -> Iterator[Any]:
        from mcap.records import Footer
        from mcap.stream_reader import StreamReader

        with open(self.path, "rb") as stream:
            reader = StreamReader(stream, skip_magic=False, emit_chunks=emit_chunks,
                                  validate_crcs=True)
            footer = False
            try:
                for record in reader.records:
                    footer = footer or isinstance(record, Footer)
                    yield record
                if not footer:  # cut short between two records
                    self.truncated = True
                    self.truncation = "no footer"
            # a file cut short (SIGKILL, full disk) ends in a partial record, which the reader,
            # lz4 or zstd reject each in its own way: everything before it has been read
            except Exception as exc:
                self.truncated = True
                self.truncation = f"{type(exc).__name__}: {exc}"

    def messages(self, topics: set[str] | None = None) -> Iterator[Message]:
        from mcap.records import Channel, Schema
        from mcap.records import Message as McapMessage

        schemas: dict[int, str] = {}
        channels: dict[int, tuple[str, str, dict[str, str]]] = {}
        for record in self._records():
            if isinstance(record, Schema):
                schemas[record.id] = record.name
            elif isinstance(record, Channel):
                channels[record.id] = (record.topic, schemas.get(record.schema_id, ""),
                                       dict(record.metadata))
            elif isinstance(record, McapMessage):
                topic, schema, meta = channels[record.channel_id]
                if topics is None or topic in topics:
                    yield Message(topic, schema, record.log_time, record.data, meta)


class JsonDecoderFactory:
    """An ``mcap`` decoder factory for the JSON channels (the tracker's records, ground truth),
    beside ``mcap_protobuf.decoder.DecoderFactory`` for the protobuf ones."""

    def decoder_for(self, message_encoding: str, schema: Any) -> Any:
        return json.loads if message_encoding == "json" else None


def decode_image(message: Message) -> np.ndarray:
    """The image of a RawImage or CompressedImage message (BGR or grey uint8)."""
    if message.schema == "foxglove.CompressedImage":
        import cv2
        from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

        compressed = CompressedImage.FromString(message.data)
        return cv2.imdecode(np.frombuffer(compressed.data, np.uint8), cv2.IMREAD_UNCHANGED)
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

    raw = RawImage.FromString(message.data)
    channels = {"mono8": 1, "bgr8": 3}.get(raw.encoding)
    if channels is None:
        raise InputError(f"{message.topic}: image encoding {raw.encoding!r} is not mono8 or bgr8")
    flat = np.frombuffer(raw.data, np.uint8).reshape(raw.height, raw.step)
    image = flat[:, :raw.width * channels]
    return image.reshape(raw.height, raw.width, channels) if channels == 3 else image


def decode_intrinsics(message: Message) -> tuple[Intrinsics, float]:
    """Intrinsics and baseline (m, from ``P[3] = -fx * B``) of a CameraCalibration message."""
    from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration

    cal = CameraCalibration.FromString(message.data)
    intrinsics = Intrinsics(cal.K[0], cal.K[4], cal.K[2], cal.K[5], cal.width, cal.height,
                            tuple(cal.D))
    baseline = -cal.P[3] / cal.P[0] if cal.P[0] else 0.0
    return intrinsics, baseline


def decode_record(message: Message) -> TrackerRecord:
    item = json.loads(message.data)
    return TrackerRecord(item["station"], tuple(item["position"]), item["timestamp"],
                         None if item["quaternion"] is None else tuple(item["quaternion"]),
                         None if item["euler_deg"] is None else tuple(item["euler_deg"]),
                         item["status"], item["units"])

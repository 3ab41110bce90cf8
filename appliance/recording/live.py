"""Recording from the running daemon (``[record]``, the ``record`` command): the devices' samples
and every published result with the inputs its step used, into the state directory.

The devices' reader threads (their ``sample_tap``, a FASTRAK's ``raw_tap``) and the loop's step
observer only offer items to one bounded queue (``put_nowait``: a full queue drops the item and
counts it; the loop never waits); one writer thread turns them into MCAP messages with the
topics of ``fieldsense record`` plus ``/results/<estimator>`` and, where a result belongs on an
image, ``/results/<estimator>/annotations`` (``foxglove.ImageAnnotations``). All recordings of
the folder stay under ``max_bytes``: the oldest are deleted first while a recording grows.
A camera that feeds the visitor (face) estimator is recorded only when ``[record] devices``
names it.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import queue
import threading
import time
from collections import deque
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from appliance.config import Config, RecordConfig, describe_config
from appliance.errors import FieldsenseError
from appliance.estimator import Result
from appliance.outputs.base import ApplianceInfo, Output
from appliance.recording.annotations import annotations_for
from appliance.recording.mcap_file import (
    CHUNK_BYTES,
    RECORD_JSON_SCHEMA,
    RECORD_SCHEMA,
    SUMMARY_MARGIN,
    RecordingError,
    RecordingWriter,
    record_json,
    write_sample,
)
from appliance.snapshot import Snapshot
from appliance.statedir import state_path
from drivers import Device, Frame, TrackerBatch

log = logging.getLogger("fieldsense.record")
FACE_ESTIMATORS = ("visitor",)  # estimator types whose camera shows faces (never recorded unasked)
RESULT_SCHEMA = "fieldsense.Result"
RESULT_JSON_SCHEMA = {
    "type": "object",
    "description": "one published result and the inputs its step used",
    "properties": {
        "estimator": {"type": "string"}, "type": {"type": "string"},
        "status": {"type": "string"}, "quality": {"type": "number"},
        "data_time": {"type": ["number", "null"], "description": "epoch s"},
        "message": {"type": "string"}, "values": {"type": "object"},
        "now": {"type": "number", "description": "loop clock s the step ran at"},
        "step": {"type": "integer", "description": "the estimator's results since start-up, "
                 "this one included (a gap: results the recording dropped)"},
        "inputs": {"type": "object", "description": "role -> {device, sequence, time} (a "
                   "tracker's also its records), or for a result input {estimator, index}"},
    },
}
RESULTS_QUEUE = 4096  # results (a few hundred bytes each) waiting for the writer, at most
RECENT_RESULTS = 16  # results of an estimator kept to name the one another step read


def face_cameras(config: Config) -> set[str]:
    """Devices read by an estimator that recognises faces."""
    return {device for spec in config.estimators.values() if spec.type in FACE_ESTIMATORS
            for device in spec.devices.values()}


def recorded_devices(config: Config) -> tuple[str, ...]:
    """``[record] devices``, or every device but the face cameras (said in the log)."""
    if config.record.devices:
        return config.record.devices
    faces = face_cameras(config)
    if faces:
        log.info("record: device(s) %s feed face recognition and are not recorded unless "
                 "[record] devices names them", ", ".join(sorted(faces)))
    return tuple(name for name in config.devices if name not in faces)


def _record_dict(record: Any) -> dict[str, Any]:
    return json.loads(record_json(record))


def describe_input(sample: Any, device: str) -> dict[str, Any]:
    """Which sample a step used: device, sequence, capture time (a tracker's batch: also its
    records, the latest per station and the records it missed)."""
    described: dict[str, Any] = {"device": device, "sequence": getattr(sample, "sequence", None),
                                 "time": getattr(sample, "timestamp", None)}
    if isinstance(sample, TrackerBatch):
        described["records"] = [_record_dict(r) for r in sample.records]
        described["latest"] = {str(k): _record_dict(r) for k, r in sample.latest.items()}
        described["dropped"] = sample.dropped
    return described


def _size(item: tuple[Any, ...]) -> int:
    """Bytes an item holds (its images), roughly."""
    sample = item[2]
    if isinstance(sample, Frame):
        return int(sample.image.nbytes)
    if hasattr(sample, "left"):
        return int(sample.left.nbytes + sample.right.nbytes)
    return 1024


def _number(value: Any) -> Any:
    return value if not isinstance(value, float) or math.isfinite(value) else None


class LiveRecorder(Output):
    """Started with ``command(seconds)`` (0 stops) on the loop thread, or ``[record] start_s``;
    ``counters()`` is its status in the published state."""

    def __init__(self, settings: RecordConfig, info: ApplianceInfo, devices: Mapping[str, Device],
                 clock: Any, runners: Any) -> None:
        super().__init__(settings, info)
        config: Config = info.config
        self.settings, self.clock = settings, clock
        self.folder = state_path(settings.folder)
        names = recorded_devices(config)
        self.devices = {name: devices[name] for name in names if name in devices}
        self.types = {r.name: config.estimators[r.name].type for r in runners}
        self.wiring = {r.name: (dict(r.wiring), dict(r.result_sources)) for r in runners}
        # bounded by hand: samples (images) at queue_size, results (small) at RESULTS_QUEUE
        self._queue: queue.SimpleQueue[tuple[Any, ...]] = queue.SimpleQueue()
        self._queued = [0, 0]  # samples, results waiting (under _lock)
        self._steps: dict[str, int] = {}  # estimator -> results observed (each one's thread)
        self._control: queue.SimpleQueue[tuple[str, str]] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self.active = False  # items are taken (loop thread sets it)
        self.deadline = 0.0  # loop clock s the recording ends
        self.dropped = 0
        self.recordings = 0  # files finished since start
        self.errors = 0
        self.path: Path | None = None  # the file being written
        self._writer: RecordingWriter | None = None
        self._bytes = 0
        self._closed = threading.Event()
        self.idle = threading.Event()  # set while no recording is asked for or being finished
        self.idle.set()
        self._thread: threading.Thread | None = None
        self._calibrations: dict[str, Any] = {}
        self._indices: dict[str, int] = {}
        self._recent: dict[str, deque[tuple[Result, int]]] = {}
        self._others: list[tuple[float, Path, int]] = []  # older recordings: (mtime, path, bytes)
        self._metadata = self._describe(config)
        self.ring_s = settings.fault_ring_s
        self._ring: deque[tuple[float, int, tuple[Any, ...]]] = deque()
        self._ring_bytes = 0
        self._faults = 0  # the latched faults last seen
        self._armed = False  # start-up over: a latch now saves the ring
        self._install()

    def _describe(self, config: Config) -> dict[str, str]:
        from appliance.recording.recorder import topics_of, tracker_framing

        described = {name: {"kind": str(dev.kind), "url": config.devices[name].url,
                            "topics": topics_of(name, dev.kind), **tracker_framing(dev)}
                     for name, dev in self.devices.items()}
        self._channel_meta = {f"/{name}/raw": {k: str(v) for k, v in info.items() if k != "topics"}
                              for name, info in described.items() if info["kind"] == "tracker"}
        return {"config": describe_config(config), "devices": json.dumps(described)}

    def _install(self) -> None:
        """The taps, before the devices start (a start-up recording has their first samples);
        they take nothing until a recording or the ring asks."""
        for name, device in self.devices.items():
            device.sample_tap = self._tap(name)
            if hasattr(device, "raw_tap"):  # a FASTRAK (or its replay): the line's bytes
                device.raw_tap = self._raw_tap(name)
        if self.settings.start_s:
            self.command(math.ceil(self.settings.start_s), reason="start")

    # ---- Output
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="record-writer", daemon=True)
        self._thread.start()

    def publish(self, snapshot: Snapshot) -> None:
        if self.active and self.clock.now() >= self.deadline:
            self._stop("its duration")
        if self.ring_s:
            self._watch_faults(snapshot)

    def close(self) -> None:
        if self._closed.is_set():
            return
        if self.active:
            self._stop("the appliance stops")
        self.ring_s = 0.0  # nothing more is taken
        self._closed.set()
        for device in self.devices.values():
            device.sample_tap = None
            if hasattr(device, "raw_tap"):
                device.raw_tap = None
        if self._thread is not None:
            self._thread.join(timeout=30.0)

    def counters(self) -> dict[str, int]:
        """Status in the published state (system counters): active, seconds left, bytes of
        the file being written, items dropped, recordings finished, failures."""
        left = max(0, math.ceil(self.deadline - self.clock.now())) if self.active else 0
        return {"record_active": int(self.active), "record_seconds_left": left,
                "record_bytes": self._bytes, "record_dropped": self.dropped,
                "record_files": self.recordings, "record_errors": self.errors}

    # ---- commands (loop thread)
    def command(self, seconds: int, reason: str = "command") -> None:
        """Record the next ``seconds`` (a running recording is extended or shortened to
        end then); 0 stops."""
        if seconds < 0 or seconds > self.settings.max_seconds:
            raise FieldsenseError(f"record: {seconds} s; [record] max_seconds allows "
                                  f"0..{self.settings.max_seconds}")
        if seconds == 0:
            if self.active:
                self._stop("the stop command")
            return
        if not self.devices and not self.types:
            raise FieldsenseError("record: nothing to record")
        self.deadline = self.clock.now() + seconds
        if not self.active:
            self.idle.clear()
            self._control.put(("start", reason))
            self.active = True
            log.info("record: recording %d s (%s) of %s into %s", seconds, reason,
                     ", ".join(self.devices) or "no device", self.folder)

    def _stop(self, why: str) -> None:
        self.active = False
        self._control.put(("stop", why))

    # ---- producers (reader threads, the loop or its workers): never block
    @property
    def taking(self) -> bool:
        """A recording or the fault ring wants items (otherwise taps and steps copy nothing)."""
        return bool(self.active or self.ring_s)

    def _offer(self, item: tuple[Any, ...]) -> None:
        if not self.taking:
            return
        kind = int(item[0] == "result")
        with self._lock:
            if self._queued[kind] >= (RESULTS_QUEUE if kind else self.settings.queue_size):
                self.dropped += 1
                return
            self._queued[kind] += 1
        self._queue.put_nowait(item)

    def _take(self, timeout: float | None) -> tuple[Any, ...]:
        """The next item (queue.Empty when none comes within ``timeout``; None: do not wait)."""
        item = self._queue.get(timeout=timeout) if timeout else self._queue.get_nowait()
        with self._lock:
            self._queued[int(item[0] == "result")] -= 1
        return item

    def _tap(self, name: str) -> Any:
        return lambda sample: self._offer(("sample", name, sample))

    def _raw_tap(self, name: str) -> Any:
        def tap(data: bytes, stamp: float) -> None:
            if self.taking:
                self._offer(("raw", name, bytes(data), stamp))
        return tap

    def observe_step(self, runner: Any, inputs: Mapping[str, Any], now: float,
                     result: Result) -> None:
        """The loop's step observer: one published result and what its step was handed."""
        step = self._steps[runner.name] = self._steps.get(runner.name, 0) + 1
        if self.taking:
            self._offer(("result", runner.name, dict(inputs), now, result, step))

    # ---- the writer thread
    def _run(self) -> None:
        while True:
            try:
                while True:
                    self._handle(*self._control.get_nowait())
            except queue.Empty:
                pass
            if self._closed.is_set() and self._writer is None and not any(self._queued):
                return
            try:
                item = self._take(0.1)
            except queue.Empty:
                if self._writer is not None:
                    self._guard(self._writer.flush_due)
                continue
            if self._writer is not None:
                self._guard(lambda item=item: self._write(item))
                self._bound()
            elif self.ring_s:
                self._keep(item)

    # ---- the fault ring (writer thread)
    def _keep(self, item: tuple[Any, ...]) -> None:
        """Into the ring; older than ``fault_ring_s`` or past ``fault_ring_mb``: out."""
        size = _size(item)
        now = time.monotonic()
        self._ring.append((now, size, item))
        self._ring_bytes += size
        while self._ring and (self._ring[0][0] < now - self.ring_s or
                              self._ring_bytes > self.settings.fault_ring_mb * 1_000_000):
            self._ring_bytes -= self._ring.popleft()[1]

    def _save_ring(self, why: str) -> None:
        ring, self._ring, self._ring_bytes = self._ring, deque(), 0
        if not ring:
            return
        self._open("fault")
        if self._writer is None:
            return
        log.warning("record: fault latched (%s): the last %.1f s saved into %s", why,
                    ring[-1][0] - ring[0][0], self.path)
        for _, _, item in ring:
            self._guard(lambda item=item: self._write(item))
            if self._writer is None:
                break
        self._bound()
        self._finish()

    def _watch_faults(self, snapshot: Snapshot) -> None:
        """Loop thread: a fault bit newly latched once every recorded device is up asks for
        the ring to be saved (unless a recording is under way, which holds it anyway)."""
        state = self.info.state
        faults = state.state.faults if state is not None else 0
        new, self._faults = faults & ~self._faults, faults
        if not self._armed:
            up = all(d.status().samples for d in self.devices.values())
            self._armed = up and snapshot.system.uptime_s >= self.ring_s
            return
        if new and not self.active:
            from appliance.outputs.state import fault_names

            self.idle.clear()
            self._control.put(("ring", fault_names(new)))

    def _guard(self, action: Any) -> None:
        try:
            action()
        except RecordingError as exc:  # a full disk: the file keeps what it has
            log.error("record: %s", exc)
            self.errors += 1
            self.active = False
            self._finish()
        except Exception as exc:  # a bad sample must not end the recording
            log.error("record: cannot write a message: %s: %s", type(exc).__name__, exc)
            self.errors += 1

    def _handle(self, what: str, why: str) -> None:
        if what == "start" and self._writer is None:
            self._open(why)
        elif what == "ring" and self._writer is None:
            self._save_ring(why)
            if self._control.empty() and not self.active:
                self.idle.set()
        elif what == "stop" and self._writer is not None:
            while True:  # what was offered before the stop is written
                try:
                    item = self._take(None)
                except queue.Empty:
                    break
                self._guard(lambda item=item: self._write(item))
            log.info("record: %s stops after %s", self.path, why)
            self._finish()

    def _open(self, reason: str) -> None:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            stamp = datetime.fromtimestamp(self.clock.wall(), UTC).strftime("%Y%m%dT%H%M%S.%fZ")
            path = self.folder / f"{self.info.site}-{stamp}-{reason}.mcap"
            self._others = sorted((p.stat().st_mtime, p, p.stat().st_size)
                                  for p in self.folder.glob("*.mcap") if p != path)
            self._bound(reserve=CHUNK_BYTES + SUMMARY_MARGIN)
            self._writer = RecordingWriter(path, {**self._metadata, "started_by": reason},
                                           self.settings.compression, self.settings.max_bytes,
                                           channel_metadata=self._channel_meta)
        except (OSError, RecordingError) as exc:
            log.error("record: cannot start a recording in %s: %s", self.folder, exc)
            self.errors += 1
            self.active = False
            self.idle.set()
            return
        self.path = path
        self._calibrations.clear()
        self._indices.clear()
        self._recent.clear()

    def _bound(self, reserve: int = 0) -> None:
        """Delete the oldest recordings while all of them would pass ``max_bytes``."""
        current = self._writer.bytes_written if self._writer is not None else 0
        self._bytes = current
        limit = self.settings.max_bytes - reserve - (CHUNK_BYTES + SUMMARY_MARGIN if current else 0)
        while self._others and sum(o[2] for o in self._others) + current > limit:
            _, oldest, size = self._others.pop(0)
            with contextlib.suppress(OSError):
                oldest.unlink()
                log.info("record: deleted %s (%d bytes) to stay under [record] max_bytes",
                         oldest, size)
        if self._writer is not None and self._writer.full:
            log.warning("record: %s reached [record] max_bytes; it stops", self.path)
            self.active = False
            self._finish()

    def _finish(self) -> None:
        writer, self._writer = self._writer, None
        if writer is None:
            return
        try:
            writer.close()
        except RecordingError as exc:
            log.error("record: %s", exc)
            self.errors += 1
        self.recordings += 1
        self._bytes = 0
        log.info("record: %s done: %d messages, %d bytes", writer.path, writer.messages,
                 writer.bytes_written)
        if not self.active and self._control.empty():
            self.idle.set()

    def _write(self, item: tuple[Any, ...]) -> None:
        writer = self._writer
        assert writer is not None
        kind, name = item[0], item[1]
        if kind == "sample":
            sample = item[2]
            if isinstance(sample, TrackerBatch):
                for record in sample.records:
                    writer.json(f"/{name}/records", RECORD_SCHEMA, RECORD_JSON_SCHEMA,
                                record_json(record), record.timestamp)
                return
            key = sample.intrinsics if isinstance(sample, Frame) else sample.calibration
            changed = self._calibrations.get(name) != key
            self._calibrations[name] = key
            write_sample(writer, name, sample, changed, self.settings.png)
        elif kind == "raw":
            from google.protobuf.wrappers_pb2 import BytesValue

            writer.protobuf(f"/{name}/raw", BytesValue(value=item[2]), item[3])
        else:
            self._write_result(writer, name, item[2], item[3], item[4], item[5])

    def _write_result(self, writer: RecordingWriter, name: str, inputs: Mapping[str, Any],
                      now: float, result: Result, step: int) -> None:
        devices, sources = self.wiring[name]
        described: dict[str, Any] = {}
        for role, value in inputs.items():
            if role in devices:
                described[role] = None if value is None else describe_input(value, devices[role])
            elif role in sources:
                described[role] = {"estimator": sources[role], "index": self._index_of(
                    sources[role], value), "data_time": getattr(value, "data_time", None)}
        stamp = result.data_time if result.data_time is not None else self.clock.wall()
        payload = {"estimator": name, "type": self.types[name], "status": result.status.name,
                   "quality": _number(float(result.quality)), "data_time": result.data_time,
                   "message": result.message,
                   "values": {k: _number(v) for k, v in result.values.items()},
                   "now": now, "step": step, "inputs": described}
        writer.json(f"/results/{name}", RESULT_SCHEMA, RESULT_JSON_SCHEMA,
                    json.dumps(payload).encode(), stamp)
        index = self._indices.get(name, 0)
        self._indices[name] = index + 1
        self._recent.setdefault(name, deque(maxlen=RECENT_RESULTS)).append((result, index))
        annotations = annotations_for(self.types[name], result, stamp)
        if annotations is not None:
            writer.protobuf(f"/results/{name}/annotations", annotations, stamp)

    def _index_of(self, estimator: str, result: Any) -> int | None:
        """The index in ``/results/<estimator>`` of ``result`` (None: before the recording)."""
        if result is None:
            return None
        return next((i for r, i in self._recent.get(estimator, ()) if r is result), None)


def wait_idle(recorder: LiveRecorder, timeout: float = 30.0) -> bool:
    """Wait until ``recorder`` has finished every recording asked for (tests, benches)."""
    return recorder.idle.wait(timeout)

"""Record a site's devices into one MCAP file (``fieldsense record``).

Each camera or stereo rig hands every frame its reader publishes to the device's
``sample_tap`` (a bounded queue that a thread of the recorder writes out), so no frame is
missed; a tracker's line bytes come from the FASTRAK driver's ``raw_tap`` (on its own reader
thread: no second reader opens the port) and its decoded records from its per-consumer record
buffer. Each device records for ``duration_s`` from its own first sample.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from appliance.config import Config, describe_config
from appliance.errors import ConfigError, DeviceOpenError
from appliance.recording.mcap_file import (
    RECORD_JSON_SCHEMA,
    RECORD_SCHEMA,
    RecordingWriter,
    record_json,
    write_sample,
)
from drivers import Device, DeviceKind, DeviceState, Frame, StereoFrame, TrackerBatch, open_device
from drivers.fastrak import FastrakTracker
from drivers.replay import ReplayTracker

log = logging.getLogger("fieldsense.record")
FIRST_SAMPLE_S = 60.0  # a device without a first sample this long (real s) stops the recording
RECORDS_POLL_S = 0.05
FRAME_QUEUE = 64  # frames a device may be ahead of its writer before frames are dropped (counted)


def topics_of(name: str, kind: DeviceKind) -> list[str]:
    """The topics a device of ``kind`` is recorded on."""
    if kind == DeviceKind.CAMERA:
        return [f"/{name}/image", f"/{name}/calibration"]
    if kind == DeviceKind.STEREO:
        return [f"/{name}/{side}/{what}" for side in ("left", "right")
                for what in ("image", "calibration")]
    return [f"/{name}/raw", f"/{name}/records"]


def tracker_framing(device: Device) -> dict[str, str]:
    """What a replay needs to frame a tracker's bytes again: format, units, output lists."""
    if not isinstance(device, FastrakTracker | ReplayTracker):
        return {}
    return {"format": device.framer.fmt, "units": device.framer.units,
            "stations": ",".join(str(s) for s in sorted(device.framer.lists)),
            "items": ",".join(str(i) for i in device.output_list.items)}


@dataclass
class DeviceProgress:
    """One device's recording: its first and last log time (epoch s) and messages written."""

    first: float | None = None
    last: float | None = None
    samples: int = 0
    done: bool = False
    calibration: Any = None  # the last calibration written (rewritten when it changes)
    skipped: int = 0  # samples the device delivered that were not recorded (a full queue)


class Recorder:
    """``run()`` records ``duration_s`` of every device in ``config`` (or those in ``only``)."""

    def __init__(self, config: Config, out: str | Path, duration_s: float,
                 only: tuple[str, ...] = (), max_bytes: int = 0, png: bool = False,
                 compression: str = "lz4", clock: Any = None) -> None:
        from appliance.clock import RealClock

        unknown = [name for name in only if name not in config.devices]
        if unknown:
            raise ConfigError(f"--devices: no device {', '.join(unknown)}; the config has "
                                  f"{', '.join(config.devices)}")
        self.config, self.duration_s, self.png = config, duration_s, png
        self.clock = clock or RealClock(config.site.clock_offset_s())
        names = only or tuple(config.devices)
        self.devices: dict[str, Device] = {}
        for name in names:
            spec = config.devices[name]
            if spec.unavailable:
                raise DeviceOpenError(f"device {name} ({spec.url}): {spec.unavailable}")
            self.devices[name] = open_device(spec.url, name=name, clock=self.clock,
                                             supervision=spec.supervision)
        self.progress = {name: DeviceProgress() for name in self.devices}
        described = {name: {"kind": str(dev.kind), "url": config.devices[name].url,
                            "topics": topics_of(name, dev.kind), **tracker_framing(dev)}
                     for name, dev in self.devices.items()}
        channel_meta = {f"/{name}/raw": {k: str(v) for k, v in info.items() if k != "topics"}
                        for name, info in described.items() if info["kind"] == "tracker"}
        self.writer = RecordingWriter(out, {"config": describe_config(config),
                                            "devices": json.dumps(described)},
                                      compression=compression, max_bytes=max_bytes,
                                      channel_metadata=channel_meta)
        self._stop = threading.Event()
        self._failure: BaseException | None = None
        self._threads: list[threading.Thread] = []
        self._queues: dict[str, queue.Queue[Any]] = {}

    # -- running --------------------------------------------------------------------------
    def run(self, on_progress: Any = None) -> str:
        """Record until every device has its duration, ``max_bytes`` is reached or a write
        fails (raised); returns why it stopped ("duration" or "max_bytes")."""
        try:
            self._start()
            started = time.monotonic()
            while not self._finished():
                if self._failure is not None:
                    raise self._failure
                self._check_first_samples(started)
                self.writer.flush_due()
                if on_progress is not None:
                    on_progress(self)
                self._stop.wait(0.1)
            if self._failure is not None:
                raise self._failure
            return "max_bytes" if self.writer.full else "duration"
        finally:
            self.close()

    def _finished(self) -> bool:
        for name, device in self.devices.items():  # a recording played as a device has an end
            queued = self._queues.get(name)  # (a tracker's pump sees its own end)
            if queued is not None and queued.empty() and device.status().state == DeviceState.ENDED:
                self.progress[name].done = True
        return self.writer.full or all(p.done for p in self.progress.values())

    def _check_first_samples(self, started: float) -> None:
        if time.monotonic() - started < FIRST_SAMPLE_S:
            return
        silent = [n for n, p in self.progress.items() if p.first is None]
        if silent:
            states = {n: self.devices[n].status().last_error or "no sample" for n in silent}
            whys = "; ".join(f"{n}: {why}" for n, why in states.items())
            raise DeviceOpenError(f"no sample within {FIRST_SAMPLE_S:.0f} s from {whys}")

    def _start(self) -> None:
        for name, device in self.devices.items():
            if device.kind == DeviceKind.TRACKER:
                if isinstance(device, FastrakTracker | ReplayTracker):
                    device.raw_tap = self._raw_tap(name)
                target = self._pump_records
            else:
                self._queues[name] = queue.Queue(FRAME_QUEUE)
                device.sample_tap = self._frame_tap(name, self._queues[name])
                target = self._pump_frames
            device.start()
            thread = threading.Thread(target=self._guarded, args=(target, name, device),
                                      name=f"record-{name}", daemon=True)
            thread.start()
            self._threads.append(thread)

    def _guarded(self, target: Any, name: str, device: Device) -> None:
        try:
            target(name, device)
        except BaseException as exc:  # handed to run(), which raises it
            self._failure = self._failure or exc
            self._stop.set()

    def _due(self, name: str, stamp: float) -> bool:
        """Whether a sample at ``stamp`` (epoch s) is inside the device's window."""
        progress = self.progress[name]
        if progress.first is None:
            progress.first = stamp
        if stamp > progress.first + self.duration_s:
            progress.done = True
        return not progress.done

    def _frame_tap(self, name: str, frames: queue.Queue[Any]) -> Any:
        """On the device's reader thread: every frame onto the queue (a full one: counted)."""

        def tap(sample: Any) -> None:
            try:
                frames.put_nowait(sample)
            except queue.Full:
                self.progress[name].skipped += 1

        return tap

    def _pump_frames(self, name: str, device: Device) -> None:
        frames: queue.Queue[Any] = self._queues[name]
        while not self._stop.is_set() and not self.progress[name].done:
            try:
                sample = frames.get(timeout=0.2)
            except queue.Empty:
                continue
            if not self._due(name, sample.timestamp):
                break
            self._write(name, sample)

    def _write(self, name: str, sample: Frame | StereoFrame) -> None:
        """The sample's images, after its calibration when it is the first or has changed."""
        progress = self.progress[name]
        key = sample.intrinsics if isinstance(sample, Frame) else sample.calibration
        changed = progress.calibration != key
        progress.calibration = key
        if write_sample(self.writer, name, sample, changed, self.png):
            progress.samples += 1
            progress.last = sample.timestamp

    def _raw_tap(self, name: str) -> Any:
        from google.protobuf.wrappers_pb2 import BytesValue

        topic = f"/{name}/raw"

        def tap(data: bytes, stamp: float) -> None:
            progress = self.progress[name]
            if self._stop.is_set() or progress.done:
                return
            try:
                self.writer.protobuf(topic, BytesValue(value=bytes(data)), stamp)
            except BaseException as exc:  # the driver's reader must not die of a full disk
                self._failure = self._failure or exc
                self._stop.set()

        return tap

    def _pump_records(self, name: str, device: Device) -> None:
        while not self._stop.is_set() and not self.progress[name].done:
            ended = device.status().state == DeviceState.ENDED  # before the last read of records
            batch = device.sample_for("record")
            if isinstance(batch, TrackerBatch):
                for record in batch.records:
                    if not self._due(name, record.timestamp):
                        break
                    if self.writer.json(f"/{name}/records", RECORD_SCHEMA, RECORD_JSON_SCHEMA,
                                        record_json(record), record.timestamp):
                        self.progress[name].samples += 1
                        self.progress[name].last = record.timestamp
                if batch.dropped:
                    self.progress[name].skipped += batch.dropped
            if ended:
                self.progress[name].done = True
            self._stop.wait(RECORDS_POLL_S)

    def close(self) -> None:
        self._stop.set()
        for device in self.devices.values():
            device.sample_tap = None
            if isinstance(device, FastrakTracker | ReplayTracker):
                device.raw_tap = None
        for thread in self._threads:
            thread.join(timeout=5.0)
        for device in self.devices.values():
            device.close()
        self.writer.close()

    def summary(self) -> Mapping[str, Mapping[str, Any]]:
        """Per device: samples written, seconds spanned, samples skipped."""
        return {name: {"samples": p.samples, "seconds": (p.last - p.first) if p.last and p.first
                       else 0.0, "skipped": p.skipped}
                for name, p in self.progress.items()}

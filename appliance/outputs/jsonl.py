"""``[outputs.jsonl]``: every published result as one JSON object per line, to a file or stdout.

A writer thread does the I/O so a slow disk or pipe never stalls the loop. Each batch of lines
is written with one ``os.write``; a failed write (disk full) is cut back to the last complete
line, so the file never holds half a record, and writing resumes when space returns.
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import queue
import sys
import threading
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from appliance.estimator import Result
from appliance.outputs.base import ApplianceInfo, Output
from appliance.status import Snapshot
from appliance.validate import bounded


@dataclass(frozen=True, slots=True)
class JsonlConfig:
    """``path``: a file (appended to) or ``-`` for stdout; ``estimators``: which ones (all when
    empty); ``extras``: also write what estimators publish beside their values (the AR light
    description, label images as base64 PNG); ``system_interval_s``: also write a system record
    this often (0: never)."""

    path: str = "-"
    estimators: tuple[str, ...] = ()
    extras: bool = True
    system_interval_s: float = bounded(0.0, low=0.0, help="seconds between system records")
    queue_size: int = bounded(10000, low=1, help="lines held while the writer is behind")


def encode_extra(value: Any) -> Any:
    """JSON form of an extra: numbers, strings, lists and dicts as they are; 8-bit images as
    base64 PNG; other arrays as lists when small. None when it has no JSON form."""
    if isinstance(value, np.ndarray):
        if value.dtype == np.uint8 and value.ndim in (2, 3):
            ok, png = cv2.imencode(".png", value)
            if ok:
                return {"encoding": "png/base64", "shape": list(value.shape),
                        "data": base64.b64encode(png.tobytes()).decode("ascii")}
            return None
        return value.tolist() if value.size <= 64 else None
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        encoded = {str(k): encode_extra(v) for k, v in value.items()}
        return {k: v for k, v in encoded.items() if v is not None}
    if isinstance(value, list | tuple):
        return [encode_extra(v) for v in value]
    if value is None or isinstance(value, str | int | float | bool):
        return value
    return None


def result_record(name: str, tick: int, result: Result, extras: bool = False) -> dict[str, Any]:
    record = {
        "type": "result",
        "estimator": name,
        "tick": tick,
        "status": result.status.name.lower(),
        "quality": round(float(result.quality), 6),
        "data_time": result.data_time,
        "values": {k: (float(v) if isinstance(v, float) else v) for k, v in result.values.items()},
        **({"message": result.message} if result.message else {}),
    }
    if extras and result.extra:
        encoded = encode_extra(dict(result.extra))
        if encoded:
            record["extra"] = encoded
    return record


class JsonlOutput(Output):
    def __init__(self, config: JsonlConfig, info: ApplianceInfo) -> None:
        super().__init__(config, info)
        self._queue: queue.Queue[str | None] = queue.Queue(maxsize=config.queue_size)
        self._thread: threading.Thread | None = None
        self._fd: int | None = None
        self._last_system = float("-inf")
        self.dropped = 0
        self.write_errors = 0
        self.written = 0

    def start(self) -> None:
        if self.config.path == "-":
            self._fd = sys.stdout.fileno()
        else:
            flags = os.O_WRONLY | os.O_CREAT | os.O_APPEND
            self._fd = os.open(self.config.path, flags, 0o644)
        self._thread = threading.Thread(target=self._write_loop, name="jsonl-writer", daemon=True)
        self._thread.start()

    def publish(self, snapshot: Snapshot) -> None:
        lines = []
        for name, result in snapshot.published.items():
            if not self.config.estimators or name in self.config.estimators:
                record = result_record(name, snapshot.tick, result, self.config.extras)
                record["time"] = snapshot.wall
                lines.append(json.dumps(record, separators=(",", ":")))
        interval = self.config.system_interval_s
        if interval > 0 and snapshot.system.uptime_s - self._last_system >= interval:
            self._last_system = snapshot.system.uptime_s
            lines.append(json.dumps(self._system_record(snapshot), separators=(",", ":")))
        if lines:
            try:
                self._queue.put_nowait("\n".join(lines) + "\n")
            except queue.Full:
                self.dropped += len(lines)

    def close(self) -> None:
        if self._thread is None:
            return
        self._queue.put(None)
        self._thread.join(timeout=10.0)
        self._thread = None
        if self._fd is not None and self.config.path != "-":
            os.close(self._fd)
        self._fd = None

    def _write_loop(self) -> None:
        pending = b""
        while True:
            try:
                item = self._queue.get(timeout=1.0 if pending else None)
            except queue.Empty:
                item = ""
            if item is None:
                if pending:
                    self._write(pending)
                return
            pending += item.encode()
            if self._write(pending):
                pending = b""

    def _write(self, data: bytes) -> bool:
        assert self._fd is not None
        start = None
        try:
            if self.config.path != "-":
                start = os.lseek(self._fd, 0, os.SEEK_END)
            view = memoryview(data)
            while view:
                view = view[os.write(self._fd, view):]
            self.written += data.count(b"\n")
            return True
        except OSError as exc:
            self.write_errors += 1
            if self.write_errors == 1 or self.write_errors % 100 == 0:
                self.log.error("jsonl %s: write failed (%s); holding %d bytes",
                               self.config.path, exc.strerror, len(data))
            if start is not None:
                with contextlib.suppress(OSError):
                    os.ftruncate(self._fd, start)
            if len(data) > 16 * 1024 * 1024:
                self.dropped += data.count(b"\n")
                return True
            return False

    @staticmethod
    def _system_record(snapshot: Snapshot) -> dict[str, Any]:
        system = snapshot.system
        return {
            "type": "system",
            "time": snapshot.wall,
            "tick": system.tick,
            "state": system.state.name.lower(),
            "rate_hz": round(system.rate_hz, 3),
            "worst_tick_ms": round(system.worst_tick_ms, 3),
            "overruns": system.overruns,
            "estimator_errors": system.estimator_errors,
            "p99_tick_ms": round(system.p99_tick_ms, 3),
            "jitter_p99_ms": round(system.jitter_p99_ms, 3),
            "devices": {d.name: d.state.name.lower() for d in system.devices},
            "estimators": {e.name: {"runs": e.runs, "errors": e.errors,
                                    "last_ms": round(e.last_ms, 3), "mean_ms": round(e.mean_ms, 3),
                                    "p99_ms": round(e.p99_ms, 3)} for e in system.estimators},
        }

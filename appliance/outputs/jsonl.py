"""``[outputs.jsonl]``: every published result as one JSON object per line, to a file or stdout.

A writer thread does the I/O so a slow disk or pipe never stalls the loop. Each batch of lines
is written with one ``os.write``; a failed write (disk full) is cut back to where it began, so
the file never holds half a record; lines wait in the bounded queue meanwhile, and the writer
reopens its path and writes them when space returns (see ``JsonlOutput``).

Rotation, either way, loses nothing: with ``rotate_bytes`` the writer itself renames the file
to ``.1`` (older ones to ``.2`` ... ``.<rotate_keep>``) between two whole batches; under
logrotate (``deploy/logrotate/fieldsense``, create mode) the file is renamed under the writer,
which goes on appending to the renamed file until SIGHUP (``reopen``) or until the path names
the new file logrotate created, then opens that; a path that stays missing is recreated after
``GONE_GRACE_S``.
"""

from __future__ import annotations

import base64
import contextlib
import os
import queue
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from appliance import strict_json
from appliance.errors import OutputError
from appliance.estimator import Result
from appliance.outputs.base import ApplianceInfo, Output
from appliance.snapshot import Snapshot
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
    rotate_bytes: int = bounded(0, low=0, help="rotate the file past this size in bytes (0: never)")
    rotate_keep: int = bounded(5, low=1, high=1000, help="rotated files kept (.1 newest)")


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
    """Lines wait in a bounded queue (one record an item) for the writer thread. A write that
    fails (ENOSPC, EIO) is cut back to where it began, so no line is ever torn; the writer then
    keeps the failed batch, stops taking lines from the queue (which holds what the loop goes on
    publishing, up to ``queue_size``; beyond it lines are dropped and counted), reopens its path
    and retries every ``RETRY_S`` s. Before each write it also reopens the path when the path
    names another file than the one open (log rotation, a remounted disk)."""

    RETRY_S = 0.5
    GONE_GRACE_S = 2.0  # a vanished path is recreated after this long (s)
    BATCH = 4096  # lines at most per write

    def __init__(self, config: JsonlConfig, info: ApplianceInfo) -> None:
        super().__init__(config, info)
        self._queue: queue.Queue[str] = queue.Queue(maxsize=config.queue_size)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._reopen = threading.Event()  # set by reopen() (SIGHUP): the writer reopens the path
        self._fd: int | None = None
        self._file_id: tuple[int, int] | None = None  # (st_dev, st_ino) of the open file
        self._gone_since: float | None = None  # when the path was first seen missing
        self._last_system = float("-inf")
        self._failing_since: float | None = None
        self._pending_lines = 0
        self._dropped_at_failure = 0
        self.dropped = 0
        self.write_errors = 0
        self.written = 0

    def counters(self) -> dict[str, int]:
        """Fault counters for the status registers (see ``Loop.counters``)."""
        return {"output_lines_held": self._queue.qsize() + self._pending_lines,
                "output_write_errors": self.write_errors, "output_lines_dropped": self.dropped}

    def start(self) -> None:
        if self.config.path == "-":
            self._fd = sys.stdout.fileno()
        else:
            try:
                self._open()
            except OSError as exc:
                raise OutputError(f"outputs.jsonl.path: cannot open {self.config.path}: "
                                  f"{exc.strerror}") from exc
        self._thread = threading.Thread(target=self._write_loop, name="jsonl-writer", daemon=True)
        self._thread.start()

    def publish(self, snapshot: Snapshot) -> None:
        lines = []
        for name, result in snapshot.published.items():
            if not self.config.estimators or name in self.config.estimators:
                record = result_record(name, snapshot.slot, result, self.config.extras)
                record["time"] = snapshot.wall
                lines.append(strict_json.dumps(record, None, separators=(",", ":")))
        interval = self.config.system_interval_s
        if interval > 0 and snapshot.system.uptime_s - self._last_system >= interval:
            self._last_system = snapshot.system.uptime_s
            lines.append(strict_json.dumps(self._system_record(snapshot), None, separators=(",", ":")))
        for index, line in enumerate(lines):
            try:
                self._queue.put_nowait(line + "\n")
            except queue.Full:
                self._drop(len(lines) - index)
                return

    def reopen(self) -> None:
        """Reopen the path before the next write (after logrotate moved the file); returns at once."""
        self._reopen.set()

    def close(self) -> None:
        """Write what is queued (one last attempt when failing), then stop; safe twice."""
        if self._thread is None:
            return
        self._stop.set()
        self._thread.join(timeout=10.0)
        self._thread = None
        if self._fd is not None and self.config.path != "-":
            with contextlib.suppress(OSError):
                os.close(self._fd)
        self._fd = None

    def _drop(self, lines: int) -> None:
        self.dropped += lines
        if self.dropped == lines or self.dropped // 1000 != (self.dropped - lines) // 1000:
            self.log.error("jsonl %s: queue full (%d lines held): %d lines dropped so far",
                           self.config.path, self.config.queue_size, self.dropped)

    # ---- writer thread
    def _write_loop(self) -> None:
        pending = b""
        while True:
            if not pending:
                batch = self._take()
                if not batch:
                    if self._stop.is_set():
                        return
                    continue
                pending = "".join(batch).encode()
                self._pending_lines = len(batch)
            pending = self._write(pending)
            self._pending_lines = pending.count(b"\n")
            if pending:
                if self._stop.is_set():  # closing while the disk is still full
                    lost = self._pending_lines + self._queue.qsize()
                    self.dropped += lost
                    self.log.error("jsonl %s: closing while writes fail: %d lines not written",
                                   self.config.path, lost)
                    return
                self._stop.wait(self.RETRY_S)

    def _take(self) -> list[str]:
        try:
            batch = [self._queue.get(timeout=0.1)]
        except queue.Empty:
            return []
        with contextlib.suppress(queue.Empty):
            while len(batch) < self.BATCH:
                batch.append(self._queue.get_nowait())
        return batch

    def _open(self) -> None:
        flags = os.O_WRONLY | os.O_CREAT | os.O_APPEND
        fd = os.open(self.config.path, flags, 0o644)
        old, self._fd = self._fd, fd
        self._gone_since = None
        info = os.fstat(fd)
        self._file_id = (info.st_dev, info.st_ino)
        if old is not None:
            with contextlib.suppress(OSError):
                os.close(old)

    def _rotate_if_full(self, size: int) -> None:
        """With ``rotate_bytes``: shift path.N to path.N+1 (the oldest goes), path to path.1,
        and open a new path, when ``size`` more bytes would take a non-empty file past it."""
        limit = self.config.rotate_bytes
        if not limit or self._fd is None:
            return
        current = os.fstat(self._fd).st_size
        if current == 0 or current + size <= limit:
            return
        path, keep = self.config.path, self.config.rotate_keep
        for number in range(keep - 1, 0, -1):
            if os.path.exists(f"{path}.{number}"):
                os.replace(f"{path}.{number}", f"{path}.{number + 1}")
        os.replace(path, f"{path}.1")
        self._open()

    def _reopen_if_moved(self) -> None:
        """Reopen after a failure, on request (SIGHUP), or when the path names another file.
        A path that vanished is recreated only after ``GONE_GRACE_S``: logrotate renames the
        file and then creates the new one itself (creating it first would race it)."""
        if self._reopen.is_set():
            self._reopen.clear()
            self._open()
            return
        if self._failing_since is None and self._fd is not None:
            try:
                info = os.stat(self.config.path)
            except OSError:  # gone: keep appending to the open (renamed) file for a moment
                now = time.monotonic()
                self._gone_since = self._gone_since or now
                if now - self._gone_since < self.GONE_GRACE_S:
                    return
                self.log.info("jsonl %s: the path is gone; creating it", self.config.path)
            else:
                self._gone_since = None
                if (info.st_dev, info.st_ino) == self._file_id:
                    return
                self.log.info("jsonl %s: the path names another file now; reopening it", self.config.path)
        self._open()

    def _write(self, data: bytes) -> bytes:
        """Write ``data``; returns what is still to be written (b"" when all went out)."""
        view = memoryview(data)
        start = None
        try:
            if self.config.path != "-":
                self._reopen_if_moved()
                self._rotate_if_full(len(data))
                start = os.lseek(self._fd, 0, os.SEEK_END)  # type: ignore[arg-type]  # _fd is open from start() on
            while view:
                view = view[os.write(self._fd, view):]  # type: ignore[arg-type]  # as above
        except OSError as exc:
            return self._failed(data, view, start, exc)
        self.written += data.count(b"\n")
        if self._failing_since is not None:
            self.log.warning("jsonl %s: writing again after %.1f s; %d held lines going out, %d "
                             "dropped while failing", self.config.path,
                             time.monotonic() - self._failing_since,
                             data.count(b"\n") + self._queue.qsize(),
                             self.dropped - self._dropped_at_failure)
            self._failing_since = None
        return b""

    def _failed(self, data: bytes, rest: memoryview, start: int | None, exc: OSError) -> bytes:
        """Cut a failed write back to whole lines; what is returned is retried later."""
        self.write_errors += 1
        if self._failing_since is None:
            self._failing_since = time.monotonic()
            self._dropped_at_failure = self.dropped
            self.log.error("jsonl %s: write failed (%s); holding lines in the queue (room for %d) "
                           "and retrying every %.1f s", self.config.path, exc.strerror or exc,
                           self.config.queue_size, self.RETRY_S)
        if start is not None and self._fd is not None:
            try:
                if os.fstat(self._fd).st_size > start:
                    os.ftruncate(self._fd, start)
                return data
            except OSError:
                pass  # not a regular file (/dev/full): nothing of it was kept
            if len(rest) == len(data):
                return data
        done = len(data) - len(rest)  # a pipe took part of it: finish that line, no repeat
        self.written += data[:done].count(b"\n")
        return bytes(rest)

    @staticmethod
    def _system_record(snapshot: Snapshot) -> dict[str, Any]:
        system = snapshot.system
        return {
            "type": "system",
            "time": snapshot.wall,
            "tick": system.ticks_run,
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
                                    "p99_ms": round(e.p99_ms, 3),
                                    **({"rate_rule": e.rate_rule} if e.rate_rule else {})}
                           for e in system.estimators},
            "counters": dict(system.counters),
        }

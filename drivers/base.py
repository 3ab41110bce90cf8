"""Device base classes: the public methods live here, backends fill in ``_open``/``_read``/``_close``.

Every device runs its own reader thread (the supervisor): it opens the device, reads samples
into a one-slot "latest" store (trackers keep a bounded record buffer instead), and when the
device fails or vanishes it closes it, waits with exponential backoff and opens it again. The
loop only ever calls ``sample_for``, which never blocks.
"""

from __future__ import annotations

import logging
import threading
import warnings
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, ClassVar, Self

import numpy as np

from appliance.clock import Clock, RealClock
from appliance.errors import DeviceOpenError, DeviceReadError, DriverError, EndOfStream
from drivers.samples import DeviceKind, Frame, Sample, StereoFrame, TrackerBatch, TrackerRecord
from drivers.url import DeviceUrl, Option, parse_options


class DeviceState(IntEnum):
    """Device states; the numbers are the ones published in the Modbus system block."""

    CLOSED = 0
    STARTING = 1
    OK = 2
    STALLED = 3
    RECONNECTING = 4
    FAILED = 5
    ENDED = 6


# STARTING is the first open still under way (within its grace, see DeviceBase.status): not a
# fault, so a daemon's start-up does not latch "device not OK" on every restart
HEALTHY_STATES = frozenset({DeviceState.OK, DeviceState.STARTING})
START_GRACE_S = 10.0  # a first open longer than this (or reconnect_after_s if longer) reads STALLED


@dataclass(frozen=True, slots=True)
class Supervision:
    """How a device is watched: seconds without a sample before it counts as stalled, before
    it is reopened (0: never), and the reconnection backoff bounds."""

    stall_timeout_s: float = 2.0
    reconnect_after_s: float = 10.0
    retry_initial_s: float = 0.5
    retry_max_s: float = 30.0


@dataclass(frozen=True, slots=True)
class DeviceStatus:
    name: str
    url: str
    kind: DeviceKind
    state: DeviceState
    samples: int
    reconnects: int
    errors: int
    last_error: str
    sample_age_s: float | None


class Device(ABC):
    """A device opened from a URL. Use as a context manager, or ``start()`` then ``close()``."""

    kind: ClassVar[DeviceKind]
    OPTIONS: ClassVar[Mapping[str, Option]] = {}
    # True when ``_read`` waits only on ``self.clock`` (simulated sources): under a simulated
    # clock the loop then waits for this reader to deliver what fell due before moving on
    clock_paced: ClassVar[bool] = False

    def __init__(
        self,
        url: DeviceUrl,
        *,
        name: str = "",
        clock: Clock | None = None,
        supervision: Supervision | None = None,
    ) -> None:
        self.url = url
        self.name = name or url.text
        self.clock = clock or RealClock()
        self.supervision = supervision or Supervision()
        self.options: dict[str, Any] = parse_options(url, self.OPTIONS)
        self.log = logging.getLogger(f"fieldsense.device.{self.name}")
        self._lock = threading.Lock()
        self._fresh = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._state = DeviceState.CLOSED
        self._started_at: float | None = None
        self._latest: Sample | None = None
        self._samples = 0
        self._reconnects = 0
        self._errors = 0
        self._last_error = ""
        self._last_sample_at: float | None = None
        self._stalled_since: float | None = None  # set (and logged) once a stall is seen
        self._closed = False
        # called on the reader thread with every sample as it is published (a recorder's tap:
        # it sees every frame, not only the latest); must be quick and never raise
        self.sample_tap: Callable[[Sample], None] | None = None

    # -- public -----------------------------------------------------------------------------
    def start(self) -> Self:
        """Start the reader thread (opening happens there, so a missing device never blocks)."""
        if self._thread is None and not self._closed:
            self._set_state(DeviceState.STARTING)
            self._started_at = self.clock.now()
            self._prepare()
            self._thread = threading.Thread(
                target=self._supervise, name=f"device-{self.name}", daemon=True
            )
            self._thread.start()
        return self

    def sample_for(self, consumer: str) -> Sample | None:
        """The newest sample for ``consumer``, never blocking (None before the first)."""
        with self._lock:
            return self._latest

    def read(self, timeout: float = 5.0, after: int = -1) -> Sample | None:
        """Wait up to ``timeout`` s (real time) for a sample with sequence > ``after``."""
        with self._fresh:
            self._fresh.wait_for(
                lambda: (self._latest is not None and self._sequence_of(self._latest) > after)
                or self._state == DeviceState.ENDED
                or self._closed,
                timeout,
            )
            latest = self._latest
        if latest is not None and self._sequence_of(latest) > after:
            return latest
        return None

    def status(self) -> DeviceStatus:
        with self._lock:
            age = None if self._last_sample_at is None else self.clock.now() - self._last_sample_at
            state = self._state
            if self._stalled(state, age):
                state = DeviceState.STALLED
            return DeviceStatus(
                name=self.name,
                url=self.url.text,
                kind=self.kind,
                state=state,
                samples=self._samples,
                reconnects=self._reconnects,
                errors=self._errors,
                last_error=self._last_error,
                sample_age_s=age,
            )

    def _stalled(self, state: DeviceState, age: float | None) -> bool:
        """OK but no sample for ``stall_timeout_s``, or a first open past its grace (hung)."""
        if state == DeviceState.OK:
            return age is not None and age > self.supervision.stall_timeout_s
        grace = max(START_GRACE_S, self.supervision.reconnect_after_s)
        return state == DeviceState.STARTING and self._started_at is not None \
            and self.clock.now() - self._started_at > grace

    def close(self) -> None:
        """Stop the reader and close the device; safe to call twice."""
        if self._closed:
            return
        self._stop.set()
        with self._fresh:
            self._closed = True
            self._fresh.notify_all()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=10.0)
            if self._thread.is_alive():
                self.log.error("reader thread did not stop within 10 s")
        self._release()
        self._set_state(DeviceState.CLOSED)

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        if getattr(self, "_thread", None) is not None and not getattr(self, "_closed", True):
            warnings.warn(f"device {self.name} was not closed", ResourceWarning, stacklevel=1)

    # -- hooks for backends ---------------------------------------------------------------
    @abstractmethod
    def _open(self) -> None:
        """Open the device; raise DeviceOpenError (or another DriverError) on failure."""

    @abstractmethod
    def _read(self) -> Sample | None:
        """Return the next sample, or None after at most ~0.2 s without one.

        Raise DeviceReadError when the device fails or sends garbage, EndOfStream at the end
        of a recording."""

    def _prepare(self) -> None:
        """Costly set-up that only a started device needs (a simulated scene's tables), done
        in ``start`` before the reader runs; building a device (a config check) skips it."""

    def _close(self) -> None:
        """Release the device; called after a failure too, so it must tolerate a half-open one."""

    def _release(self) -> None:
        """Called once by ``close()`` after the reader stopped: let go of what ``_prepare`` took
        (a shared device's stream registration)."""

    def _validate(self, sample: Sample) -> None:
        """Check a sample before it is published; raise DeviceReadError on garbage."""

    def _store(self, sample: Sample) -> None:
        self._latest = sample

    # -- supervisor -------------------------------------------------------------------------
    def _supervise(self) -> None:
        join = getattr(self.clock, "join", None) if self.clock_paced else None
        if join is not None:  # a simulated clock waits for this reader before moving on
            join()
        try:
            self._supervise_forever()
        finally:
            leave = getattr(self.clock, "leave", None)
            if leave is not None:
                leave()

    def _supervise_forever(self) -> None:
        backoff = self.supervision.retry_initial_s
        first = True
        while not self._stop.is_set():
            try:
                self._open()
            except Exception as exc:  # a backend bug must not kill the supervisor either
                what = exc if isinstance(exc, DriverError) else f"unexpected {type(exc).__name__}: {exc}"
                self._note_error(f"open failed: {what}", DeviceState.FAILED)
                self._safe_close()
                self._pause(backoff)
                backoff = min(backoff * 2, self.supervision.retry_max_s)
                continue
            if not first:
                self._reconnects += 1
                self.log.warning("device %s is back (reconnect %d)", self.name, self._reconnects)
            first = False
            self._set_state(DeviceState.OK)
            backoff = self.supervision.retry_initial_s
            ended = self._pump()
            self._safe_close()
            if ended:
                self._set_state(DeviceState.ENDED)
                return
            if not self._stop.is_set():
                self._pause(backoff)
                backoff = min(backoff * 2, self.supervision.retry_max_s)

    def _pause(self, seconds: float) -> None:
        """Wait on the device's clock (simulated time under a SimClock), waking on close."""
        self.clock.sleep_until(self.clock.now() + seconds, self._stop)

    def _pump(self) -> bool:
        """Read until failure or stop; True when the stream ended."""
        opened_at = self.clock.now()
        while not self._stop.is_set():
            try:
                sample = self._read()
                if sample is not None:
                    self._validate(sample)
            except EndOfStream:
                self.log.info("device %s: end of stream", self.name)
                return True
            except DriverError as exc:
                self._note_error(f"read failed: {exc}", DeviceState.RECONNECTING)
                return False
            except Exception as exc:  # a backend bug must not kill the supervisor
                self._note_error(f"unexpected {type(exc).__name__}: {exc}", DeviceState.RECONNECTING)
                return False
            if sample is None:
                self._watch_stall(opened_at)
                if self._stalled_too_long(opened_at):
                    self._note_error("no sample, reopening", DeviceState.RECONNECTING)
                    return False
                continue
            with self._fresh:
                self._store(sample)
                self._samples += 1
                self._last_sample_at = self.clock.now()
                self._fresh.notify_all()
            if self.sample_tap is not None:
                self.sample_tap(sample)
            if self._stalled_since is not None:
                self.log.warning("device %s (%s): samples again after %.1f s stalled", self.name,
                                 self.url.text, self._last_sample_at - self._stalled_since)
                self._stalled_since = None
        return False

    def _watch_stall(self, opened_at: float) -> None:
        """Log once when no sample has come for ``stall_timeout_s`` (the state reads STALLED)."""
        last = self._last_sample_at if self._last_sample_at is not None else opened_at
        if self._stalled_since is None and self.clock.now() - last > self.supervision.stall_timeout_s:
            self._stalled_since = last
            self.log.warning("device %s (%s): no sample for %.1f s: stalled", self.name, self.url.text,
                             self.clock.now() - last)

    def _stalled_too_long(self, opened_at: float) -> bool:
        limit = self.supervision.reconnect_after_s
        if limit <= 0:
            return False
        last = self._last_sample_at if self._last_sample_at is not None else opened_at
        return self.clock.now() - max(last, opened_at) > limit

    def _safe_close(self) -> None:
        try:
            self._close()
        except Exception as exc:
            self.log.warning("device %s: error while closing: %s", self.name, exc)

    def _note_error(self, message: str, state: DeviceState) -> None:
        with self._lock:
            self._errors += 1
            self._last_error = message
            self._state = state
        self.log.warning("device %s (%s): %s", self.name, self.url.text, message)

    def _set_state(self, state: DeviceState) -> None:
        with self._fresh:
            self._state = state
            self._fresh.notify_all()

    @staticmethod
    def _sequence_of(sample: Sample) -> int:
        return sample.sequence


def check_image(image: object, what: str) -> np.ndarray:
    """Reject garbage images: not an array, empty, wrong dtype or channel count."""
    if not isinstance(image, np.ndarray):
        raise DeviceReadError(f"{what}: not an image array ({type(image).__name__})")
    if image.dtype != np.uint8 or image.ndim not in (2, 3) or image.size == 0:
        raise DeviceReadError(f"{what}: bad image {image.dtype} shape {image.shape}")
    if image.ndim == 3 and image.shape[2] not in (1, 3):
        raise DeviceReadError(f"{what}: bad channel count {image.shape[2]}")
    return image


class Camera(Device):
    """A camera: the latest frame with timestamp, sequence number and intrinsics where known."""

    kind = DeviceKind.CAMERA

    def _validate(self, sample: Sample) -> None:
        if not isinstance(sample, Frame):
            raise DeviceReadError(f"expected a Frame, got {type(sample).__name__}")
        check_image(sample.image, f"frame {sample.sequence}")


class StereoCamera(Device):
    """A synchronised, rectified stereo pair with intrinsics and baseline."""

    kind = DeviceKind.STEREO

    def _validate(self, sample: Sample) -> None:
        if not isinstance(sample, StereoFrame):
            raise DeviceReadError(f"expected a StereoFrame, got {type(sample).__name__}")
        left = check_image(sample.left, f"left image {sample.sequence}")
        right = check_image(sample.right, f"right image {sample.sequence}")
        if left.shape != right.shape:
            raise DeviceReadError(f"stereo pair {sample.sequence}: {left.shape} != {right.shape}")


class Tracker(Device):
    """A multi-station tracker. Backends' ``_read`` returns a TrackerBatch of new records; each
    consumer gets every record since its previous call (up to ``BUFFER`` of them)."""

    kind = DeviceKind.TRACKER
    BUFFER: ClassVar[int] = 4096

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._records: deque[TrackerRecord] = deque(maxlen=self.BUFFER)
        self._total = 0
        self._cursors: dict[str, int] = {}
        self._latest_by_station: dict[int, TrackerRecord] = {}

    def records_received(self) -> int:
        """Records stored since the device was started (all stations)."""
        with self._lock:
            return self._total

    def _validate(self, sample: Sample) -> None:
        if not isinstance(sample, TrackerBatch):
            raise DeviceReadError(f"expected a TrackerBatch, got {type(sample).__name__}")

    def _store(self, sample: Sample) -> None:
        assert isinstance(sample, TrackerBatch)
        self._records.extend(sample.records)
        self._total += len(sample.records)
        for record in sample.records:
            self._latest_by_station[record.station] = record
        self._latest = TrackerBatch(
            records=(),
            latest=dict(self._latest_by_station),
            timestamp=sample.timestamp,
            sequence=self._total,
        )

    def sample_for(self, consumer: str) -> Sample | None:
        with self._lock:
            if self._latest is None:
                return None
            start = self._cursors.get(consumer, self._total - len(self._records))
            oldest = self._total - len(self._records)
            dropped = max(0, oldest - start)
            begin = max(start, oldest) - oldest
            records = tuple(list(self._records)[begin:])
            self._cursors[consumer] = self._total
            latest = self._latest
        assert isinstance(latest, TrackerBatch)
        return TrackerBatch(
            records=records,
            latest=latest.latest,
            timestamp=latest.timestamp,
            sequence=latest.sequence,
            dropped=dropped,
        )


class UnavailableDevice(Device):
    """Stands in for a device whose backend cannot be used here (vendor library missing): it
    never opens, so it reports FAILED with the reason while the rest of the appliance runs."""

    def __init__(self, url: DeviceUrl, reason: str, kind: DeviceKind, **kwargs: Any) -> None:
        self.kind = kind  # type: ignore[misc]  # the kind of the device it stands in for, per instance
        self.reason = reason
        self.OPTIONS = {name: Option(str, None, "") for name in url.query}  # type: ignore[misc]  # accepts whatever options the URL names
        super().__init__(url, **kwargs)

    def _open(self) -> None:
        raise DeviceOpenError(self.reason)

    def _read(self) -> Sample | None:
        return None

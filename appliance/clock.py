"""Clocks for the loop: the real one and a simulated one that runs faster than real time.

Every time here is in seconds. ``now()`` is monotonic (deadlines, latencies); ``wall()`` is
epoch time (timestamps that leave the appliance).
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float: ...

    def wall(self) -> float: ...

    def sleep_until(self, deadline: float, stop: threading.Event | None = None) -> None: ...


class RealClock:
    """The machine's clocks; ``sleep_until`` wakes early when ``stop`` is set."""

    def now(self) -> float:
        return time.monotonic()

    def wall(self) -> float:
        return time.time()

    def sleep_until(self, deadline: float, stop: threading.Event | None = None) -> None:
        delay = deadline - time.monotonic()
        if delay <= 0:
            return
        if stop is None:
            time.sleep(delay)
        else:
            stop.wait(delay)


class SimClock:
    """Simulated time, moved only by ``advance`` or by the thread that owns it sleeping.

    The owner (the loop) jumps straight to its deadline; any other thread calling
    ``sleep_until`` waits until the owner has moved time past its deadline (or ``stop``).
    ``wall()`` is ``epoch + now()``.
    """

    def __init__(self, start: float = 0.0, epoch: float = 1_767_225_600.0) -> None:
        self._now = start
        self._epoch = epoch
        self._cond = threading.Condition()
        self.owner: int | None = None

    def now(self) -> float:
        with self._cond:
            return self._now

    def wall(self) -> float:
        with self._cond:
            return self._epoch + self._now

    def advance(self, seconds: float) -> None:
        """Move time forward by ``seconds`` (a busy estimator in a test calls this)."""
        with self._cond:
            self._now += max(0.0, seconds)
            self._cond.notify_all()

    def step_wall(self, seconds: float) -> None:
        """Step the wall clock only (an NTP step); monotonic time is unaffected."""
        with self._cond:
            self._epoch += seconds

    def sleep_until(self, deadline: float, stop: threading.Event | None = None) -> None:
        if self.owner is None or threading.get_ident() == self.owner:
            with self._cond:
                if deadline > self._now:
                    self._now = deadline
                    self._cond.notify_all()
            return
        with self._cond:
            while self._now < deadline and not (stop is not None and stop.is_set()):
                self._cond.wait(0.05)

"""Clocks for the loop: the real one and a simulated one that runs faster than real time.

Every time here is in seconds. ``now()`` is monotonic (deadlines, latencies); ``wall()`` is
epoch time (timestamps that leave the appliance).
"""

from __future__ import annotations

import logging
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

    The owner (the loop) jumps straight to its deadline. Other threads calling ``sleep_until``
    wait until time has reached their deadline (or ``stop``). Threads that ``join()`` the clock
    (simulated devices' readers) are waited for: before the owner moves time on, each of them
    must be asleep with a deadline in the future, so a simulated camera delivers every frame
    that falls due, in lockstep with the loop, however fast simulated time runs. A participant
    stuck outside the clock is waited for at most ``lockstep_timeout_s``
    seconds of real time. ``wall()`` is ``epoch + now()``.
    """

    def __init__(self, start: float = 0.0, epoch: float = 1_767_225_600.0,
                 lockstep_timeout_s: float = 10.0) -> None:
        self._now = start
        self._epoch = epoch
        self._cond = threading.Condition()
        self._asleep: dict[int, float | None] = {}  # participant -> its deadline (None: busy)
        self.lockstep_timeout_s = lockstep_timeout_s
        self.lockstep_timeouts = 0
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

    def join(self) -> None:
        """Make the calling thread a participant the owner waits for."""
        with self._cond:
            self._asleep[threading.get_ident()] = None

    def leave(self) -> None:
        with self._cond:
            self._asleep.pop(threading.get_ident(), None)
            self._cond.notify_all()

    def sleep_until(self, deadline: float, stop: threading.Event | None = None) -> None:
        me = threading.get_ident()
        if self.owner is None or me == self.owner:
            self._owner_sleep(deadline)
            return
        with self._cond:
            participant = me in self._asleep
            if participant:
                self._asleep[me] = deadline
                self._cond.notify_all()
            while self._now < deadline and not (stop is not None and stop.is_set()):
                self._cond.wait(0.05)
            if participant and me in self._asleep:
                self._asleep[me] = None

    def _owner_sleep(self, deadline: float) -> None:
        """Jump to ``deadline``, then let every participant finish what fell due by then."""
        with self._cond:
            if deadline > self._now:
                self._now = deadline
                self._cond.notify_all()
            limit = time.monotonic() + self.lockstep_timeout_s
            while not self._caught_up():
                if time.monotonic() > limit:
                    self.lockstep_timeouts += 1
                    logging.getLogger("fieldsense.clock").warning(
                        "simulated clock: a device reader took over %.0f s of real time; "
                        "moving on without it", self.lockstep_timeout_s)
                    break
                self._cond.wait(0.005)

    def _caught_up(self) -> bool:
        return all(d is not None and d > self._now for d in self._asleep.values())

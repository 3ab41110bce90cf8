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
    """The machine's clocks; ``sleep_until`` wakes early when ``stop`` is set. ``offset_s``:
    seconds ``wall()`` runs ahead of the machine's time (a demo site's clock, ``site_time``)."""

    def __init__(self, offset_s: float = 0.0) -> None:
        self.offset_s = offset_s

    def now(self) -> float:
        return time.monotonic()

    def wall(self) -> float:
        return time.time() + self.offset_s

    def sleep_until(self, deadline: float, stop: threading.Event | None = None) -> None:
        delay = deadline - time.monotonic()
        if delay <= 0:
            return
        if stop is None:
            time.sleep(delay)
        else:
            stop.wait(delay)


class ScaledClock:
    """The machine's clock run ``speed`` times faster, from 0 at construction; ``wall()`` is
    ``epoch + now()`` (a replay at a chosen speed, on the recording's own times)."""

    def __init__(self, speed: float, epoch: float) -> None:
        self.speed, self.epoch = speed, epoch
        self._start = time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self._start) * self.speed

    def wall(self) -> float:
        return self.epoch + self.now()

    def sleep_until(self, deadline: float, stop: threading.Event | None = None) -> None:
        delay = (deadline - self.now()) / self.speed
        if delay <= 0:
            return
        if stop is None:
            time.sleep(delay)
        else:
            stop.wait(delay)


class _Participant:
    """A thread the owner waits for: its deadline (None while it is busy) and its own wake-up."""

    __slots__ = ("deadline", "wake")

    def __init__(self, lock: threading.Lock) -> None:
        self.deadline: float | None = None
        self.wake = threading.Condition(lock)


class SimClock:
    """Simulated time, moved only by ``advance`` or by the thread that owns it sleeping.

    The owner (the loop) jumps straight to its deadline. Other threads calling ``sleep_until``
    wait until time has reached their deadline (or ``stop``). Threads that ``join()`` the clock
    (simulated devices' readers) are waited for: before the owner moves time on, each of them
    must be asleep with a deadline in the future, so a simulated camera delivers every frame
    that falls due, in lockstep with the loop, however fast simulated time runs. A participant
    stuck outside the clock is waited for at most ``lockstep_timeout_s``
    seconds of real time. ``wall()`` is ``epoch + now()``. Until an owner is set, a thread that
    is not a participant owns the clock when it sleeps.

    The handoff is cheap: each participant sleeps on its own condition and is woken only when
    its deadline falls due, and a participant going to sleep wakes the owner, so a tick where no
    device is due costs the owner one pass over the participants' deadlines.
    """

    POLL_S = 0.05  # real seconds between checks of a ``stop`` event while asleep

    def __init__(self, start: float = 0.0, epoch: float = 1_767_225_600.0,
                 lockstep_timeout_s: float = 10.0) -> None:
        self._now = start
        self._epoch = epoch
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)  # non-participants sleep here
        self._owner_wake = threading.Condition(self._lock)
        self._participants: dict[int, _Participant] = {}
        self.lockstep_timeout_s = lockstep_timeout_s
        self.lockstep_timeouts = 0
        self.handoffs = 0  # participants woken because their deadline fell due
        self.owner: int | None = None

    def now(self) -> float:
        return self._now  # one attribute read: atomic, no lock needed

    def wall(self) -> float:
        with self._lock:
            return self._epoch + self._now

    def advance(self, seconds: float) -> None:
        """Move time forward by ``seconds`` (a busy estimator in a test calls this)."""
        with self._lock:
            self._now += max(0.0, seconds)
            self._wake_due()

    def step_wall(self, seconds: float) -> None:
        """Step the wall clock only (an NTP step); monotonic time is unaffected."""
        with self._lock:
            self._epoch += seconds

    def join(self) -> None:
        """Make the calling thread a participant the owner waits for."""
        with self._lock:
            self._participants[threading.get_ident()] = _Participant(self._lock)

    def participants(self) -> int:
        """Threads that have joined (and not left)."""
        with self._lock:
            return len(self._participants)

    def leave(self) -> None:
        with self._lock:
            self._participants.pop(threading.get_ident(), None)
            self._owner_wake.notify()

    def sleep_until(self, deadline: float, stop: threading.Event | None = None) -> None:
        me = threading.get_ident()
        with self._lock:
            participant = self._participants.get(me)
        # a participant never moves time, not even before the owner has started (the devices
        # start before the loop: one acting as owner would wait for the others for ever)
        if me == self.owner or (self.owner is None and participant is None):
            self._owner_sleep(deadline)
            return
        with self._lock:
            wake = self._cond if participant is None else participant.wake
            if participant is not None:
                participant.deadline = deadline
                self._owner_wake.notify()
            while self._now < deadline and not (stop is not None and stop.is_set()):
                wake.wait(self.POLL_S)
            if participant is not None:
                participant.deadline = None

    def _wake_due(self) -> None:
        """Wake the participants whose deadline has come, and every other sleeper (lock held)."""
        for participant in self._participants.values():
            if participant.deadline is not None and participant.deadline <= self._now:
                participant.wake.notify()
                self.handoffs += 1
        self._cond.notify_all()

    def _owner_sleep(self, deadline: float) -> None:
        """Jump to ``deadline``, then let every participant finish what fell due by then."""
        with self._lock:
            if deadline > self._now:
                self._now = deadline
                self._wake_due()
            if self._caught_up():
                return
            limit = time.monotonic() + self.lockstep_timeout_s
            while not self._caught_up():
                left = limit - time.monotonic()
                if left <= 0:
                    self.lockstep_timeouts += 1
                    logging.getLogger("fieldsense.clock").warning(
                        "simulated clock: a device reader took over %.0f s of real time; "
                        "moving on without it", self.lockstep_timeout_s)
                    break
                self._owner_wake.wait(min(left, self.POLL_S))

    def _caught_up(self) -> bool:
        now = self._now
        return all(p.deadline is not None and p.deadline > now for p in self._participants.values())

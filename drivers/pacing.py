"""Frame pacing for sources that make their own frames (recordings, the simulator)."""

from __future__ import annotations

import threading

from appliance.clock import Clock


class Pacer:
    """Says when the next frame is due at ``fps``; never bursts to catch up after a stall."""

    def __init__(self, clock: Clock, fps: float) -> None:
        self.clock = clock
        self.period = 1.0 / fps
        self._due: float | None = None

    def ready(self, stop: threading.Event, max_wait: float = 0.2) -> bool:
        """Wait up to ``max_wait`` s for the next frame time; True when a frame is due now."""
        now = self.clock.now()
        if self._due is None:
            self._due = now
        if now < self._due:
            self.clock.sleep_until(min(self._due, now + max_wait), stop)
            now = self.clock.now()
            if now < self._due:
                return False
        self._due += self.period
        if self._due < now - self.period:
            self._due = now + self.period
        return True

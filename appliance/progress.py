"""A progress line for offline commands that take minutes: shown on stderr only when it is a
terminal, redrawn at most a few times a second, cleared at the end."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """``update(done, note)`` after each item; ``close()`` when finished."""

    def __init__(self, total: int, label: str, stream: TextIO | None = None,
                 interval_s: float = 0.25) -> None:
        self.total, self.label = total, label
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty()
        self.interval_s = interval_s
        self.started = self._drawn = time.monotonic()
        self._width = 0

    def update(self, done: int, note: str = "") -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._drawn < self.interval_s and done < self.total:
            return
        self._drawn = now
        rate = done / max(now - self.started, 1e-9)
        left = (self.total - done) / rate if rate > 0 else float("inf")
        text = f"{self.label}: {done}/{self.total} ({100.0 * done / max(self.total, 1):.0f} %), " \
               f"{rate:.1f}/s, {left:.0f} s left" + (f", {note}" if note else "")
        self.stream.write("\r" + text.ljust(self._width))
        self.stream.flush()
        self._width = len(text)

    def close(self) -> None:
        if self.enabled and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()

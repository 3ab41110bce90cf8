"""A progress line for offline commands that take minutes: shown on stderr only when it is a
terminal, redrawn at most a few times a second, cleared at the end. ``show`` is the one place
that overwrites the terminal's line (benches call it with their own text)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


def show(text: str, stream: TextIO | None = None) -> None:
    """Overwrite the current terminal line with ``text`` ("" clears it); nothing off a terminal."""
    stream = stream or sys.stderr
    if stream.isatty():
        stream.write("\r" + text + "\033[K")
        stream.flush()


class Progress:
    """``update(done, note)`` after each item; ``close()`` when finished. ``total`` None: the
    count is not known in advance (a video), so no share and no time left are shown."""

    def __init__(self, total: int | None, label: str, stream: TextIO | None = None,
                 interval_s: float = 0.25) -> None:
        self.total, self.label = total, label
        self.stream = stream or sys.stderr
        self.interval_s = interval_s
        self.started = self._drawn = time.monotonic()
        self._shown = False

    def update(self, done: int, note: str = "") -> None:
        now = time.monotonic()
        if now - self._drawn < self.interval_s and done != self.total:
            return
        self._drawn = now
        rate = done / max(now - self.started, 1e-9)
        if self.total is None:
            text = f"{self.label}: {done}, {rate:.1f}/s"
        else:
            left = (self.total - done) / rate if rate > 0 else float("inf")
            text = f"{self.label}: {done}/{self.total} ({100.0 * done / max(self.total, 1):.0f} %), " \
                   f"{rate:.1f}/s, {left:.0f} s left"
        show(text + (f", {note}" if note else ""), self.stream)
        self._shown = True

    def close(self) -> None:
        if self._shown:
            show("", self.stream)

"""A progress line for offline commands that take minutes: shown on stderr only when it is a
terminal, redrawn at most a few times a second, cleared at the end. ``show`` is the one place
that overwrites the terminal's line (benches call it with their own text)."""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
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


class Working:
    """A progress line for work whose steps cannot be counted from outside (a training, a
    calibration, a simulator writing files): the label, the current stage, the seconds spent
    and what ``count()`` says (e.g. files written so far), redrawn by a thread twice a second.
    Use as a context manager; nothing happens off a terminal."""

    def __init__(self, label: str, count: Callable[[], str] | None = None,
                 stream: TextIO | None = None, interval_s: float = 0.5) -> None:
        self.label, self.count = label, count
        self.stream = stream or sys.stderr
        self.interval_s = interval_s
        self.stage = ""
        self.started = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> Working:
        if self.stream.isatty():
            self._thread = threading.Thread(target=self._draw, name="progress", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.done()

    def done(self) -> None:
        """Stop drawing and clear the line (before printing the results)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
            show("", self.stream)

    def text(self) -> str:
        counted = f"{self.count()}, " if self.count is not None else ""
        stage = f" ({self.stage})" if self.stage else ""
        return f"{self.label}{stage}: {counted}{time.monotonic() - self.started:.0f} s"

    def _draw(self) -> None:
        while not self._stop.wait(self.interval_s):
            show(self.text(), self.stream)


def files_under(folder: Path) -> Callable[[], str]:
    """A ``Working`` count: the files written under ``folder`` so far."""
    def count() -> str:
        try:
            total = sum(1 for path in folder.rglob("*") if path.is_file())
        except OSError:
            total = 0
        return f"{total} files written"
    return count

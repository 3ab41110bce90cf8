"""SIGTERM and SIGINT caught from the daemon's first moment: a stop asked for while it is still
starting (imports, config, devices, workers) is remembered, not fatal, and honoured as soon as the
start-up reaches a point where it can close what it began (``fieldsense run`` then exits 0)."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from types import FrameType

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
requested = threading.Event()
_then: list[Callable[[int], None]] = []  # what to do besides remembering (stop the loop)


def _handler(signum: int, _frame: FrameType | None) -> None:
    requested.set()
    for action in list(_then):
        action(signum)


def install() -> None:
    """Catch the stop signals from now on (call before any heavy import)."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, _handler)


def on_stop(action: Callable[[int], None]) -> None:
    """Also call ``action(signum)`` on a stop signal (once the loop exists to be stopped)."""
    _then.append(action)


def restore() -> None:
    """Back to the default handlers, forgetting any action."""
    _then.clear()
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_DFL if sig == signal.SIGTERM else signal.default_int_handler)

"""Small helpers shared by tests: configs written from text, waiting without timing asserts."""

from __future__ import annotations

import time
from collections.abc import Callable


def wait_for(condition: Callable[[], object], timeout: float = 20.0, interval: float = 0.02) -> bool:
    """Poll ``condition`` until true or ``timeout`` s pass; returns its last truth value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(interval)
    return bool(condition())

"""SIGTERM and SIGINT caught from the daemon's first moment: a stop asked for while it is still
starting (imports, config, devices, workers) is remembered, not fatal, and honoured as soon as the
start-up reaches a point where it can close what it began (``fieldsense run`` then exits 0).

The handler itself only writes the signal's number to a pipe; a thread of this module reads it and
acts (sets ``requested``, stops the loop, reopens files on SIGHUP). A handler runs in the main
thread between two of its bytecodes, possibly while that thread holds the lock of the very Event
the loop sleeps on: setting the Event there would wait for that lock forever."""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Callable
from types import FrameType

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
requested = threading.Event()
_then: list[Callable[[int], None]] = []  # what to do besides remembering (stop the loop)
_on_hangup: list[Callable[[], None]] = []
_pipe: tuple[int, int] | None = None  # (read, write) ends while installed
_reader: threading.Thread | None = None
_END = 0  # no signal's number: ``restore`` writes it to end the reading thread


def _handler(signum: int, _frame: FrameType | None) -> None:
    if _pipe is not None:
        with contextlib.suppress(OSError):  # a full pipe: this signal's number is already there
            os.write(_pipe[1], bytes([signum]))


def _act(read_fd: int) -> None:
    while True:
        for signum in os.read(read_fd, 64):
            if signum == _END:
                return
            if signum == signal.SIGHUP:
                for reopen in list(_on_hangup):
                    reopen()
                continue
            requested.set()  # before the actions: a caller that registers one later sees it
            for action in list(_then):
                action(signum)


def install() -> None:
    """Catch the stop signals from now on (call before any heavy import); again: nothing more."""
    global _pipe, _reader
    if _pipe is None:
        _pipe = os.pipe()
        os.set_blocking(_pipe[1], False)
        _reader = threading.Thread(target=_act, args=(_pipe[0],), name="stop-signals", daemon=True)
        _reader.start()
    for sig in STOP_SIGNALS:
        signal.signal(sig, _handler)


def on_stop(action: Callable[[int], None]) -> None:
    """Also call ``action(signum)`` on a stop signal (once the loop exists to be stopped)."""
    _then.append(action)


def on_hangup(action: Callable[[], None]) -> None:
    """Call ``action()`` on SIGHUP (reopen files after log rotation) until ``restore``."""
    _on_hangup.append(action)
    signal.signal(signal.SIGHUP, _handler)


def restore() -> None:
    """Back to the default handlers, forgetting any action; the reading thread ends."""
    global _pipe, _reader
    _then.clear()
    _on_hangup.clear()
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_DFL if sig == signal.SIGTERM else signal.default_int_handler)
    signal.signal(signal.SIGHUP, signal.SIG_DFL)
    if _pipe is not None:
        read_fd, write_fd = _pipe
        _pipe = None
        os.set_blocking(write_fd, True)
        os.write(write_fd, bytes([_END]))
        if _reader is not None:
            _reader.join()
        os.close(write_fd)
        os.close(read_fd)
    _reader = None

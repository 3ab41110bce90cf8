"""A pseudo-terminal pair for simulated serial devices: the simulator holds the master end and
the real driver opens the slave path with pyserial, as it would open /dev/ttyUSB0."""

from __future__ import annotations

import os
import select
import threading
import tty
from typing import Self


class PtyPort:
    """Raw 8N1 pseudo-terminal. ``path`` is what a driver opens; ``write``/``read`` act on the
    master (device) side. ``hangup()`` closes the master, which the driver sees as the cable
    being pulled; ``reopen()`` makes a new pair (a new path, like a re-plugged adapter)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.master = -1
        self.slave = -1
        self.path = ""
        self._open_pair()

    def _open_pair(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        tty.setraw(master)
        os.set_blocking(master, False)
        self.master, self.slave, self.path = master, slave, os.ttyname(slave)

    def write(self, data: bytes) -> int:
        """Write all of ``data`` to the driver's side; returns bytes written (0 when hung up)."""
        with self._lock:
            if self.master < 0:
                return 0
            view = memoryview(data)
            while view:
                try:
                    view = view[os.write(self.master, view):]
                except BlockingIOError:
                    select.select([], [self.master], [], 0.05)
                except OSError:
                    return len(data) - len(view)
            return len(data)

    def read(self, size: int = 4096, timeout: float = 0.1) -> bytes:
        """Bytes the driver sent, or b"" after ``timeout`` seconds."""
        master = self.master
        if master < 0:
            return b""
        ready, _, _ = select.select([master], [], [], timeout)
        if not ready:
            return b""
        try:
            return os.read(master, size)
        except (BlockingIOError, OSError):
            return b""

    def hangup(self) -> None:
        with self._lock:
            for fd in (self.master, self.slave):
                if fd >= 0:
                    os.close(fd)
            self.master = self.slave = -1

    def reopen(self) -> str:
        self.hangup()
        with self._lock:
            self._open_pair()
        return self.path

    def close(self) -> None:
        self.hangup()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""A serial line on a pseudo-terminal, for a simulated site with no cable: ``port = "pty"``.

The appliance holds the master end and writes sentences to it; a reader opens the slave path
(logged, and symlinked at ``link`` when set) with pyserial, ``cat`` or a terminal program, as it
would open a USB adapter. Bytes nobody read by the next write are discarded, as on a real line
with no listener, so the writer never blocks and a reader that opens late gets current sentences.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import struct
import termios
import tty
from pathlib import Path

from appliance.errors import OutputError

log = logging.getLogger("fieldsense.serial")


class PtyLine:
    """The writer's end of a pseudo-terminal; ``path`` is the end a reader opens."""

    def __init__(self, link: str = "") -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.master)
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.link = link
        if link:
            self._make_link(link)
        self.discarded = 0  # bytes dropped because nobody read them

    def _make_link(self, link: str) -> None:
        """Point ``link`` at the pty, atomically; a link left by a run that was killed (its pty
        gone) is replaced, but never a file or folder that is not a link."""
        where = Path(link)
        if (where.exists() and not where.is_symlink()) or where.is_dir():
            self.close()
            raise OutputError(f"outputs.serial.link: {link} exists and is not a symbolic link; "
                              "remove it or choose another link")
        if where.is_symlink() and not where.exists():
            log.info("serial: replacing the stale link %s (to %s, gone)", link, os.readlink(link))
        temporary = Path(f"{link}.{os.getpid()}.tmp")
        try:
            temporary.unlink(missing_ok=True)
            temporary.symlink_to(self.path)
            temporary.replace(link)  # atomic: a reader never sees a missing link
        except OSError as exc:
            self.close()
            raise OutputError(f"outputs.serial.link: cannot link {link} to {self.path}: "
                              f"{exc.strerror}") from exc

    def write(self, data: bytes) -> int:
        """Write ``data`` after discarding what the last write left unread (nobody is
        listening: a reader that opens later gets current sentences, not a backlog)."""
        waiting = _unread(self.slave)
        if waiting:
            termios.tcflush(self.slave, termios.TCIFLUSH)
            self.discarded += waiting
        view = memoryview(data)
        for _ in range(2):
            try:
                while view:
                    view = view[os.write(self.master, view):]
                return len(data)
            except BlockingIOError:
                waiting = _unread(self.slave)
                termios.tcflush(self.slave, termios.TCIFLUSH)
                self.discarded += waiting
        self.discarded += len(view)
        return len(data) - len(view)

    def close(self) -> None:
        if self.link:
            with contextlib.suppress(OSError):
                if os.readlink(self.link) == self.path:
                    os.unlink(self.link)
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)
        self.master = self.slave = -1


def _unread(fd: int) -> int:
    """Bytes waiting in the terminal's input queue."""
    raw = fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0")
    return struct.unpack("i", raw)[0]

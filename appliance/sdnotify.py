"""systemd notification (``sd_notify``): READY, WATCHDOG, STATUS and STOPPING datagrams.

No-ops when not started by systemd (no ``NOTIFY_SOCKET``). The watchdog is fed from the loop's
tick hook, so it stops being fed as soon as the loop stops ticking.
"""

from __future__ import annotations

import contextlib
import os
import socket

from appliance.clock import Clock
from appliance.snapshot import Snapshot


class Notifier:
    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        address = os.environ.get("NOTIFY_SOCKET", "")
        self._address = "\0" + address[1:] if address.startswith("@") else address
        self._socket: socket.socket | None = None
        if self._address:
            self._socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        usec = os.environ.get("WATCHDOG_USEC", "")
        self.watchdog_interval = int(usec) / 2e6 if usec.isdigit() and int(usec) > 0 else 0.0
        self._last_ping = float("-inf")

    @property
    def enabled(self) -> bool:
        return self._socket is not None

    def send(self, message: str) -> None:
        if self._socket is None:
            return
        with contextlib.suppress(OSError):
            self._socket.sendto(message.encode(), self._address)

    def ready(self) -> None:
        self.send("READY=1\nSTATUS=running")

    def stopping(self) -> None:
        self.send("STOPPING=1")

    def on_tick(self, snapshot: Snapshot) -> None:
        """Tick hook: feed the watchdog at half its period, with a short status text."""
        if self._socket is None or self.watchdog_interval <= 0:
            return
        now = self.clock.now()
        if now - self._last_ping >= self.watchdog_interval:
            self._last_ping = now
            system = snapshot.system
            self.send(f"WATCHDOG=1\nSTATUS={system.state.name.lower()} "
                      f"{system.rate_hz:.1f} Hz, worst tick {system.worst_tick_ms:.1f} ms")

    def close(self) -> None:
        if self._socket is not None:
            self._socket.close()
            self._socket = None

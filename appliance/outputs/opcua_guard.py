"""What keeps ``[outputs.opcua]`` contained: a guard in front of asyncua's listener.

asyncua reads a whole message into memory before it looks at its size, in the appliance's own
process; one client declaring a 4 GiB message and streaming zeros costs loop time and memory
until it stops. The guard listens on the endpoint instead and relays each connection to asyncua
on a loopback port, reading every chunk's 8-byte header (message type, chunk type, size, OPC UA
Part 6, 7.1.2) as it passes: a chunk declared larger than ``max_message_bytes`` (a Hello larger
than 8 KiB), or a header that is not OPC UA's, ends the connection before its body is read.
asyncua sees a connection only once its Hello is complete. Past ``max_connections`` the oldest
connection that has not finished its Hello is closed for the new one (the new one is refused
when every connection is past it), and a connection that sends no complete Hello within
``hello_timeout_s`` is closed; a client sending more than ``max_messages_per_s`` chunks in a
second is not read until the next. Counters: refused, dropped (oversized, malformed, slow),
throttled.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from dataclasses import dataclass
from typing import cast

log = logging.getLogger("fieldsense.output.opcua")
MESSAGE_TYPES = frozenset({b"HEL", b"ACK", b"OPN", b"MSG", b"CLO", b"ERR", b"RHE"})
CHUNK_TYPES = frozenset(b"FCA")
HEADER_BYTES = 8
HELLO_MAX_BYTES = 8192  # a Hello holds five numbers and an endpoint URL of at most 4096 bytes
SWEEP_S = 0.5


class ChunkScanner:
    """Follows the chunk headers of one direction of a connection; ``feed`` says whether the
    bytes so far are well-formed and within the size limit."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self.header = b""
        self.remaining = 0  # bytes of the current chunk's body still to come
        self.chunks = 0  # complete chunks seen
        self.first = b""  # the first chunk's message type
        self.problem = ""

    def feed(self, data: bytes) -> bool:
        index = 0
        while index < len(data):
            if self.remaining:
                taken = min(self.remaining, len(data) - index)
                self.remaining -= taken
                index += taken
                if not self.remaining:
                    self.chunks += 1
                continue
            need = HEADER_BYTES - len(self.header)
            self.header += data[index:index + need]
            index += need
            if len(self.header) < HEADER_BYTES:
                return True
            if not self._header_ok():
                return False
        return True

    def _header_ok(self) -> bool:
        kind, chunk, size = self.header[:3], self.header[3], int.from_bytes(self.header[4:8], "little")
        self.header = b""
        if kind not in MESSAGE_TYPES or chunk not in CHUNK_TYPES or size < HEADER_BYTES:
            self.problem = f"not an OPC UA chunk header ({kind!r} {chunk:#04x}, size {size})"
            return False
        self.first = self.first or kind
        limit = HELLO_MAX_BYTES if self.chunks == 0 else self.max_bytes
        if size > limit:
            self.problem = f"a {kind.decode()} chunk of {size} bytes (at most {limit})"
            return False
        self.remaining = size - HEADER_BYTES
        if not self.remaining:
            self.chunks += 1
        return True


@dataclass(slots=True)
class Counters:
    refused: int = 0  # connections refused or closed for a newer one
    dropped: int = 0  # connections ended for an oversized or malformed chunk, or a slow Hello
    throttled: int = 0  # times a client over its message rate was made to wait


class Relay(asyncio.Protocol):
    """The client's side of one guarded connection."""

    def __init__(self, guard: Guard) -> None:
        self.guard = guard
        self.scanner = ChunkScanner(guard.max_message_bytes)
        self.transport: asyncio.Transport | None = None
        self.inner: asyncio.Transport | None = None
        self.pending: list[bytes] = []
        self.opened = time.monotonic()
        self.peer = ""
        self.window_start, self.window_chunks = self.opened, 0  # the throttle's second

    @property
    def greeted(self) -> bool:
        return self.scanner.chunks > 0

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = stream = cast(asyncio.Transport, transport)  # a TCP server's: a stream
        self.peer = str(stream.get_extra_info("peername"))
        if not self.guard.admit(self):
            stream.abort()

    async def _connect_inner(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            inner, _ = await loop.create_connection(lambda: Upstream(self), *self.guard.inner)
        except OSError as exc:
            log.error("opcua: guard cannot reach the server at %s:%s: %s", *self.guard.inner, exc)
            self.close()
            return
        if self.transport is None or self.transport.is_closing():
            inner.close()
            return
        self.inner = inner
        for data in self.pending:
            inner.write(data)
        self.pending.clear()

    def data_received(self, data: bytes) -> None:
        greeted = self.greeted
        if not self.scanner.feed(data):
            self.guard.drop(self, self.scanner.problem)
            return
        if not greeted and self.scanner.first != b"HEL":
            self.guard.drop(self, f"the first message is {self.scanner.first!r}, not a Hello")
            return
        self._throttle()
        if self.inner is not None:
            self.inner.write(data)
            return
        self.pending.append(data)
        if not greeted and self.greeted:  # the Hello is complete: now asyncua sees the client
            asyncio.get_running_loop().create_task(self._connect_inner())

    def _throttle(self) -> None:
        """Past ``max_messages_per_s`` chunks in a second, stop reading until the next one (the
        client's requests wait, as the Modbus gate delays a client over its rate)."""
        now = time.monotonic()
        if now - self.window_start >= 1.0:
            self.window_start, self.window_chunks = now, self.scanner.chunks
        if self.scanner.chunks - self.window_chunks > self.guard.max_messages_per_s and self.transport:
            self.guard.counters.throttled += 1
            self.transport.pause_reading()
            asyncio.get_running_loop().call_later(self.window_start + 1.0 - now, self._resume)

    def _resume(self) -> None:
        if self.transport is not None and not self.transport.is_closing():
            self.transport.resume_reading()

    def connection_lost(self, exc: Exception | None) -> None:
        self.guard.forget(self)
        if self.inner is not None:
            self.inner.close()

    def pause_writing(self) -> None:  # the client reads slowly: stop reading the server
        if self.inner is not None:
            self.inner.pause_reading()

    def resume_writing(self) -> None:
        if self.inner is not None:
            self.inner.resume_reading()

    def close(self) -> None:
        if self.transport is not None:
            self.transport.abort()
        if self.inner is not None:
            self.inner.abort()


class Upstream(asyncio.Protocol):
    """asyncua's side of one guarded connection."""

    def __init__(self, relay: Relay) -> None:
        self.relay = relay

    def data_received(self, data: bytes) -> None:
        if self.relay.transport is not None:
            self.relay.transport.write(data)

    def connection_lost(self, exc: Exception | None) -> None:
        if self.relay.transport is not None:
            self.relay.transport.close()

    def pause_writing(self) -> None:  # the server reads slowly: stop reading the client
        if self.relay.transport is not None:
            self.relay.transport.pause_reading()

    def resume_writing(self) -> None:
        if self.relay.transport is not None:
            self.relay.transport.resume_reading()


class Guard:
    """Listens on ``public`` (host, port) and relays to asyncua on ``inner``."""

    def __init__(self, inner: tuple[str, int], max_message_bytes: int, max_connections: int,
                 hello_timeout_s: float, max_messages_per_s: int = 1000) -> None:
        self.inner = inner
        self.max_message_bytes = max_message_bytes
        self.max_messages_per_s = max_messages_per_s
        self.max_connections = max_connections
        self.hello_timeout_s = hello_timeout_s
        self.open: list[Relay] = []
        self.counters = Counters()
        self._server: asyncio.AbstractServer | None = None
        self._sweeper: asyncio.Task[None] | None = None

    async def start(self, host: str, port: int) -> None:
        loop = asyncio.get_running_loop()
        self._server = await loop.create_server(lambda: Relay(self), host, port, backlog=256)
        self._sweeper = asyncio.create_task(self._sweep())

    def admit(self, relay: Relay) -> bool:
        if len(self.open) >= self.max_connections:
            waiting = [r for r in self.open if not r.greeted]
            self.counters.refused += 1
            if not waiting:
                self._note("refused %s: %d connections open, all in session", relay.peer)
                return False
            oldest = min(waiting, key=lambda r: r.opened)
            self.open.remove(oldest)
            oldest.close()
            self._note("closed %s (no Hello yet) for a newer connection", oldest.peer)
        self.open.append(relay)
        return True

    def drop(self, relay: Relay, why: str) -> None:
        self.counters.dropped += 1
        self._note("dropped %s: %s", relay.peer, why)
        with contextlib.suppress(ValueError):
            self.open.remove(relay)
        relay.close()

    def forget(self, relay: Relay) -> None:
        with contextlib.suppress(ValueError):
            self.open.remove(relay)

    def _note(self, message: str, *args: object) -> None:
        """Log the first few, then every hundredth (a flood must not fill the journal)."""
        total = self.counters.refused + self.counters.dropped
        if total <= 5 or total % 100 == 0:
            log.warning("opcua: " + message + " (refused %d, dropped %d so far)", *args,
                        self.counters.refused, self.counters.dropped)

    async def _sweep(self) -> None:
        while True:
            await asyncio.sleep(SWEEP_S)
            now = time.monotonic()
            for relay in [r for r in self.open if not r.greeted and now - r.opened > self.hello_timeout_s]:
                self.drop(relay, f"no Hello within {self.hello_timeout_s:g} s")

    async def stop(self) -> None:
        if self._sweeper is not None:
            self._sweeper.cancel()
        if self._server is not None:
            self._server.close()
        for relay in list(self.open):
            relay.close()
        if self._server is not None:
            await self._server.wait_closed()

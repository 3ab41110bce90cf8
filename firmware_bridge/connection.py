"""One Modbus TCP/TLS connection: every request answered exactly once, in order, whatever the
segmentation of the byte stream, and no client able to stall another.

pymodbus 3.16 decodes one frame per receive and drops the rest of its buffer when it replies,
so pipelined requests (which Modbus/TCP allows) lose answers. Here the connection cuts its
stream into frames itself (``FrameCheck``), queues them, and one task per connection answers
them in order through pymodbus' PDU classes and the server's datastore. Requests are checked
first (``requests.check_request``): unserved functions answer ILLEGAL FUNCTION, bad counts and
lengths ILLEGAL DATA VALUE. Each client address is paced by its own token bucket
(``Gate.delay``): a flooding client waits alone, its socket is read no further than
``MAX_PENDING`` queued requests (TCP backpressure), and while it is paused the socket is polled
for a closed peer so a client that sent a burst and left frees its slot. A frame must be
complete ``FRAME_TIME_S`` after its first byte. TLS connections are admitted (allowlist,
limit) before their handshake, which is bounded by ``Gate.handshake_timeout_s``.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import select
import ssl
import time
from typing import Any

from pymodbus.constants import ExcCodes
from pymodbus.exceptions import NoSuchIdException
from pymodbus.pdu import ExceptionResponse
from pymodbus.server import ModbusTcpServer
from pymodbus.server.requesthandler import ServerRequestHandler

from firmware_bridge.bridge import CLIENT_ROLE, CONNECTION
from firmware_bridge.gate import FrameCheck, Gate, certificate_role
from firmware_bridge.requests import (
    ILLEGAL_VALUE,
    WRITE_FUNCTIONS,
    check_request,
    exception_frame,
)

log = logging.getLogger("fieldsense.bridge")
FRAME_TIME_S = 1.0  # a frame not complete this long after its first byte is truncated
MAX_PENDING = 256  # queued requests beyond which a connection's socket is not read
PEER_CHECK_S = 0.5  # how often a paused connection is checked for a closed peer
PEER_GONE = select.POLLRDHUP | select.POLLHUP | select.POLLERR


class Connection(ServerRequestHandler):
    """A gated connection of a ``GatedTcpServer``; replaces pymodbus' receive path."""

    def __init__(self, owner: Any, *args: Any) -> None:
        super().__init__(owner, *args)
        self.gate: Gate = owner.gate
        self.peer: Any = None
        self.address = "?"
        self.role: str | None = None
        self.frames = FrameCheck()
        self.pending: collections.deque[tuple[int, int, bytes]] = collections.deque()
        self.started = self.last_request = self.last_data = self.last_reply = time.monotonic()
        self.requests = 0
        self.throttled_here = 0
        self._worker: asyncio.Task[None] | None = None
        self._handshake: asyncio.Task[None] | None = None
        self._writable = asyncio.Event()
        self._writable.set()
        self._paused = self._eof = self._gone = False
        self._partial_since: float | None = None
        self._timers: dict[str, asyncio.TimerHandle] = {}

    # ---- asyncio protocol
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        super().connection_made(transport)
        self.peer = transport.get_extra_info("peername")
        self.address = str(self.peer[0]) if self.peer else "?"
        if not self.gate.admit(self, self.peer, time.monotonic()):
            self._drop()
            return
        sslctx = getattr(self.server, "sslctx", None)
        if sslctx is not None:
            self._handshake = self.loop.create_task(self._start_tls(sslctx))
        else:
            self._serving()

    def data_received(self, data: bytes) -> None:
        now = self.last_data = time.monotonic()
        frames, problem = self.frames.feed(data)
        if frames:
            self.last_request = now
            self.requests += len(frames)
            self.pending.extend(frames)
        if problem:
            self.gate.note_malformed(self.peer, problem, "connection closed")
            self._drop()
            return
        self._watch_partial(now, bool(frames))
        if self.pending and (self._worker is None or self._worker.done()):
            self._worker = self.loop.create_task(self._serve())
        if len(self.pending) > MAX_PENDING and not self._paused:
            self._paused = True
            self.transport.pause_reading()  # type: ignore[attr-defined]  # pymodbus types it BaseTransport; a server's is a socket transport
            self._later("peer", PEER_CHECK_S, self._check_peer)

    def eof_received(self) -> bool | None:  # type: ignore[override]  # asyncio lets it return True (keep open); pymodbus annotates None
        """The client finished sending: answer what it sent, then close."""
        self._eof = True
        if getattr(self.server, "sslctx", None) is not None:
            return None  # asyncio's TLS transport cannot stay half open
        return True if self.pending or self._busy_worker() else None

    def pause_writing(self) -> None:
        self._writable.clear()

    def resume_writing(self) -> None:
        self._writable.set()

    def connection_lost(self, exc: Exception | None) -> None:
        self._release()
        super().connection_lost(exc)

    # ---- gate hooks
    def busy(self) -> bool:
        """Requests queued or being answered, and the client reading its replies (one that
        does not read is not busy on our side: it may be evicted)."""
        return (bool(self.pending) or self._busy_worker()) and self._writable.is_set()

    def evict(self, reason: str) -> None:
        log.info("%s: closing connection from %s: %s", self.gate.what, self.peer, reason)
        self._drop()

    # ---- the connection's life
    async def _start_tls(self, sslctx: ssl.SSLContext) -> None:
        try:
            transport = await self.loop.start_tls(
                self.transport, self, sslctx, server_side=True,  # type: ignore[arg-type]  # as above
                ssl_handshake_timeout=self.gate.handshake_timeout_s)
        except (TimeoutError, ssl.SSLError, OSError) as exc:
            reason = getattr(exc, "reason", None) or str(exc) or type(exc).__name__
            self.gate.refuse(self.peer, f"TLS handshake failed: {reason}")
            self._drop()
            return
        if transport is None or self._gone:
            self._drop()
            return
        self.transport = transport
        ssl_object = transport.get_extra_info("ssl_object")
        self.role = certificate_role(ssl_object.getpeercert(binary_form=True))
        log.info("%s: client %s authenticated, role %r", self.gate.what, self.peer, self.role)
        self.requests += 1  # a finished handshake counts as the first sign of a real client
        self._serving()

    def _serving(self) -> None:
        self.last_request = self.last_data = time.monotonic()
        if self.gate.idle_timeout_s > 0:
            self._later("idle", self.gate.idle_timeout_s, self._check_idle)

    async def _serve(self) -> None:
        """Answer the queued requests one by one, each client address at its own rate."""
        CLIENT_ROLE.set(self.role)
        CONNECTION.set(self)  # the key of this connection's frozen view (command.freeze)
        while self.pending and not self._gone:
            transaction, unit, pdu = self.pending.popleft()
            wait = self.gate.delay(self.address, time.monotonic())
            if wait > 0:
                self._note_throttled()
                await asyncio.sleep(wait)
            reply = await self._answer(transaction, unit, pdu)
            await self._writable.wait()
            if self._gone:
                return
            if reply:
                self.transport.write(reply)  # type: ignore[attr-defined]  # as above
            self.last_request = self.last_reply = time.monotonic()
            if self._paused and len(self.pending) <= MAX_PENDING // 2:
                self._paused = False
                self.transport.resume_reading()  # type: ignore[attr-defined]  # as above
        if self._eof and not self._gone:
            self.close()

    async def _answer(self, transaction: int, unit: int, pdu: bytes) -> bytes | None:
        """The reply frame to one request (None: no reply, an unknown unit when configured so)."""
        code, why = check_request(pdu)
        function = pdu[0] if pdu else 0
        request = None if code else self.framer.decoder.decode(pdu)
        if request is None:
            code = code or ILLEGAL_VALUE
            if function in WRITE_FUNCTIONS:
                self.server.bridge.note_rejected()
            if code == ILLEGAL_VALUE or function >= 0x80 or \
                    function not in self.framer.decoder.pdu_table:
                self.gate.note_malformed(self.peer, why or f"function {function}: undecodable",
                                         f"answered exception {code:02d}")
            return exception_frame(transaction, unit, function, code)
        request.dev_id, request.transaction_id = unit, transaction
        rejected = self.server.bridge.rejected
        try:
            response = await request.datastore_update(self.server.context, unit)
        except NoSuchIdException:
            if self.server.ignore_missing_devices:
                return None
            response = ExceptionResponse(function, ExcCodes.GATEWAY_NO_RESPONSE)
        except Exception as exc:  # a datastore fault must not end the connection
            log.error("%s: request function %d from %s failed: %s: %s", self.gate.what,
                      function, self.peer, type(exc).__name__, exc)
            response = ExceptionResponse(function, ExcCodes.DEVICE_FAILURE)
        if function in WRITE_FUNCTIONS and response.isError() \
                and self.server.bridge.rejected == rejected:
            self.server.bridge.note_rejected()  # refused by pymodbus before the bridge saw it
        response.transaction_id, response.dev_id = transaction, unit
        return self.framer.buildFrame(response)

    # ---- timers and checks
    def _later(self, name: str, delay: float, callback: Any, *args: Any) -> None:
        old = self._timers.pop(name, None)
        if old is not None:
            old.cancel()
        self._timers[name] = self.loop.call_later(delay, callback, *args)

    def _watch_partial(self, now: float, completed: bool) -> None:
        """Start the whole-frame timer at a frame's first byte (not at every byte)."""
        if not self.frames.partial:
            self._partial_since = None
            timer = self._timers.pop("partial", None)
            if timer is not None:
                timer.cancel()
        elif self._partial_since is None or completed:
            self._partial_since = now
            self._later("partial", FRAME_TIME_S, self._truncated, now)

    def _truncated(self, since: float) -> None:
        if self._partial_since == since and self.frames.partial and not self._gone:
            self.gate.note_malformed(self.peer, f"truncated frame: {self.frames.partial} bytes "
                                     f"not completed within {FRAME_TIME_S:.0f} s",
                                     "connection closed")
            self._drop()

    def _check_idle(self) -> None:
        """Close a connection with nothing received and no reply sent for idle_timeout_s (a
        client that stopped reading its replies is idle too)."""
        silent = time.monotonic() - max(self.last_data, self.last_reply)
        if self._gone:
            return
        if silent >= self.gate.idle_timeout_s:
            log.info("%s: closing connection from %s, silent for %.1f s", self.gate.what,
                     self.peer, silent)
            self._drop()
            return
        self._later("idle", max(0.05, self.gate.idle_timeout_s - silent), self._check_idle)

    def _check_peer(self) -> None:
        """While reading is paused, EOF goes unseen: poll the socket for a closed peer."""
        if self._gone or not self._paused:
            return
        sock = self.transport.get_extra_info("socket") if self.transport else None
        if sock is not None:
            poller = select.poll()
            poller.register(sock.fileno(), select.POLLRDHUP)
            if any(events & PEER_GONE for _, events in poller.poll(0)):
                log.info("%s: client %s closed its connection with %d requests unanswered",
                         self.gate.what, self.peer, len(self.pending))
                self._drop()
                return
        self._later("peer", PEER_CHECK_S, self._check_peer)

    def _note_throttled(self) -> None:
        self.throttled_here += 1
        if self.throttled_here == 1:
            log.warning("%s: client %s is over the request rate: its requests wait",
                        self.gate.what, self.peer)

    def _busy_worker(self) -> bool:
        return self._worker is not None and not self._worker.done()

    def _drop(self) -> None:
        """Close at once, unsent replies and queued requests dropped."""
        self._release()
        if self.transport is not None:
            self.transport.abort()  # type: ignore[attr-defined]  # as above
        self.close()

    def _release(self) -> None:
        if self._gone:
            return
        self._gone = True
        for timer in self._timers.values():
            timer.cancel()
        self._timers.clear()
        self.pending.clear()
        self._writable.set()  # a worker waiting to write sees the connection gone
        for task in (self._worker, self._handshake):
            if task is not None and not task.done() and task is not asyncio.current_task():
                task.cancel()
        self.gate.release(self)
        if self.throttled_here:
            log.warning("%s: client %s disconnected; %d of its requests throttled (waited for "
                        "its rate)",
                        self.gate.what, self.peer, self.throttled_here)


class GatedTcpServer(ModbusTcpServer):
    """pymodbus' TCP server with ``Connection`` handlers; ``gate`` and ``bridge`` are set by
    the output before it serves."""

    gate: Gate
    bridge: Any
    sslctx: ssl.SSLContext | None = None

    def callback_new_connection(self) -> ServerRequestHandler:
        return Connection(self, self.trace_packet, self.trace_pdu, self.trace_connect)


class GatedTlsServer(GatedTcpServer):
    """Modbus/TCP Security: a TCP listener whose connections are admitted by the gate first
    and only then start their TLS handshake (so refused clients cost no TLS state)."""

    def __init__(self, context: Any, *, sslctx: ssl.SSLContext, **kwargs: Any) -> None:
        super().__init__(context, **kwargs)
        self.sslctx = sslctx

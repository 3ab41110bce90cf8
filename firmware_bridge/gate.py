"""Who may talk to a Modbus TCP/TLS server: allowed networks, a connection limit, an idle
timeout, a per-connection request rate, and for TLS the certificate check at the handshake.

A refused connection is closed at once and logged (the first 20, then every 1000th). Each
connection's byte stream is also cut into frames by their MBAP headers before pymodbus sees it:
a bad header (protocol id not 0, a length no Modbus frame has) or a frame left truncated for
``TRUNCATED_AFTER_S`` closes the connection (a TCP stream cannot be resynchronised); a PDU
pymodbus cannot decode (unknown function, short body) is answered with an exception by pymodbus.
All of these count in ``Gate.malformed``; requests over a rate limit count in ``Gate.throttled``.
"""

from __future__ import annotations

import asyncio
import ipaddress
import logging
import ssl
import time
from typing import Any

from pymodbus.server import ModbusTcpServer, ModbusTlsServer
from pymodbus.server.requesthandler import ServerRequestHandler

from appliance.errors import ConfigError
from firmware_bridge.bridge import CLIENT_ROLE, CONNECTION
from firmware_bridge.config import ModbusTlsConfig

log = logging.getLogger("fieldsense.bridge")
MBAP_BYTES = 7  # transaction id, protocol id, length, unit id
MAX_LENGTH = 254  # MBAP length field: unit id + a PDU of at most 253 bytes
TRUNCATED_AFTER_S = 1.0  # a partial frame with no more bytes for this long is dropped
FLOOD_QUIET_S = 1.0  # a throttled connection this long without throttling is back under its rate
NEVER_MADE_S = 180.0  # longer than asyncio's TLS handshake timeout (60 s)
ROLE_OID = "1.3.6.1.4.1.50316.802.1"  # Modbus/TCP Security: the client's role, a UTF8String


def certificate_role(der: bytes | None) -> str:
    """The Modbus/TCP Security role in a DER client certificate, or "" when it carries none."""
    if not der:
        return ""
    from cryptography import x509
    from cryptography.x509.oid import ObjectIdentifier

    try:
        extension = x509.load_der_x509_certificate(der).extensions.get_extension_for_oid(
            ObjectIdentifier(ROLE_OID))
    except (x509.ExtensionNotFound, ValueError):
        return ""
    raw = extension.value.value  # the extension's DER value: a UTF8String (tag 0x0C)
    if len(raw) < 2 or raw[0] != 0x0C:
        return ""
    length, start = raw[1], 2
    if length & 0x80:  # long form length
        size = length & 0x7F
        length, start = int.from_bytes(raw[2:2 + size], "big"), 2 + size
    return raw[start:start + length].decode("utf-8", "replace")


class TokenBucket:
    """``rate`` requests a second with bursts of ``burst``; ``take(now)`` spends one token and
    says how long (s) to wait before the next one may be read (0: go on)."""

    def __init__(self, rate: float, burst: float) -> None:
        self.rate, self.burst, self.tokens = rate, burst, burst
        self.stamp: float | None = None

    def take(self, now: float) -> float:
        if self.rate <= 0:
            return 0.0
        if self.stamp is not None:
            self.tokens = min(self.burst, self.tokens + (now - self.stamp) * self.rate)
        self.stamp = now
        self.tokens -= 1.0
        return -self.tokens / self.rate if self.tokens < 0 else 0.0


def _burst(rate: float) -> float:
    return max(5.0, rate / 5.0)


class FrameCheck:
    """Cuts a Modbus TCP byte stream into frames by their MBAP headers. ``feed`` returns the
    complete frames' PDUs and a problem ("" when the stream is sound so far); ``partial`` is
    the number of bytes of an incomplete frame waiting for the rest."""

    def __init__(self) -> None:
        self.buffer = bytearray()

    def feed(self, data: bytes) -> tuple[list[bytes], str]:
        self.buffer += data
        pdus: list[bytes] = []
        while len(self.buffer) >= MBAP_BYTES:
            protocol = int.from_bytes(self.buffer[2:4], "big")
            length = int.from_bytes(self.buffer[4:6], "big")
            if protocol != 0:
                return pdus, f"bad MBAP header: protocol id {protocol} (Modbus is 0)"
            if not 2 <= length <= MAX_LENGTH:
                return pdus, f"bad MBAP length {length} (a frame has 2..{MAX_LENGTH})"
            if len(self.buffer) < 6 + length:
                break
            pdus.append(bytes(self.buffer[MBAP_BYTES:6 + length]))
            del self.buffer[:6 + length]
        return pdus, ""

    @property
    def partial(self) -> int:
        return len(self.buffer)


class Gate:
    """Who may connect: allowed networks, connection limit, idle timeout; counts refusals,
    throttled requests and malformed frames."""

    def __init__(self, what: str, allowed: tuple[str, ...], max_connections: int,
                 idle_timeout_s: float, max_requests_per_s: float = 0.0,
                 max_total_requests_per_s: float = 0.0) -> None:
        self.what = what
        self.networks = [ipaddress.ip_network(n, strict=False) for n in allowed]
        self.max_connections = max_connections
        self.idle_timeout_s = idle_timeout_s
        self.max_requests_per_s = max_requests_per_s
        self.total = TokenBucket(max_total_requests_per_s, _burst(max_total_requests_per_s))
        self.throttled = 0
        self.malformed = 0
        self.active = 0
        self.refused = 0

    def note_malformed(self, peer: Any, what: str, action: str) -> None:
        self.malformed += 1
        if self.malformed <= 20 or self.malformed % 1000 == 0:
            log.warning("%s: malformed frame from %s: %s; %s (%d malformed so far)", self.what,
                        peer, what, action, self.malformed)

    def refusal(self, peer: Any) -> str:
        """Why a new connection from ``peer`` must be closed, or "" to serve it."""
        if self.networks:
            try:
                address = ipaddress.ip_address(peer[0])
            except (TypeError, ValueError, IndexError):
                return f"unknown peer address {peer!r}"
            mapped = getattr(address, "ipv4_mapped", None)
            address = mapped or address
            if not any(address in network for network in self.networks):
                return "not in allowed_clients"
        if self.active >= self.max_connections:
            return f"max_connections ({self.max_connections}) reached"
        return ""

    def refuse(self, peer: Any, reason: str) -> None:
        self.refused += 1
        if self.refused <= 20 or self.refused % 1000 == 0:
            log.warning("%s: refused connection from %s: %s (%d refused so far)", self.what,
                        peer, reason, self.refused)


class GatedHandler(ServerRequestHandler):
    """pymodbus's per-connection handler, checked against the server's ``Gate`` on connect."""

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        super().connection_made(transport)
        gate: Gate | None = getattr(self.server, "gate", None)
        self._counted = False
        self._idle: asyncio.TimerHandle | None = None
        self._last_data = time.monotonic()
        if gate is None:
            return
        peer = self._peer_name = transport.get_extra_info("peername")
        reason = gate.refusal(peer)
        if reason:
            gate.refuse(peer, reason)
            self.close()
            return
        gate.active += 1
        self._counted = True
        ssl_object = transport.get_extra_info("ssl_object")
        self._role = certificate_role(ssl_object.getpeercert(binary_form=True)) \
            if ssl_object is not None else None
        if ssl_object is not None:
            log.info("%s: client %s authenticated, role %r", gate.what, peer, self._role)
        if gate.idle_timeout_s > 0:
            self._idle = self.loop.call_later(gate.idle_timeout_s, self._check_idle, gate, peer)

    def data_received(self, data: bytes) -> None:
        now = time.monotonic()
        self._last_data = now
        gate: Gate | None = getattr(self.server, "gate", None)
        pdus: list[bytes] = []
        if gate is not None:
            pdus, problem = self._frames.feed(data)
            if problem:
                self._drop(gate, problem)
                return
            self._bad_pdus(gate, pdus)
        CLIENT_ROLE.set(getattr(self, "_role", None))  # seen by the request this data completes
        CONNECTION.set(self)  # the key of this connection's frozen view (command.freeze)
        super().data_received(data)
        if gate is not None and self.transport is not None:
            self._watch_partial(gate)
            self._throttle(gate, now, len(pdus))

    @property
    def _frames(self) -> FrameCheck:
        check = getattr(self, "_frame_check", None)
        if check is None:
            check = self._frame_check = FrameCheck()
        return check

    def _peer(self) -> Any:
        return getattr(self, "_peer_name", "?")

    def _drop(self, gate: Gate, problem: str) -> None:
        gate.note_malformed(self._peer(), problem, "connection closed")
        self.close()
        self._release()

    def _bad_pdus(self, gate: Gate, pdus: list[bytes]) -> None:
        """PDUs pymodbus will answer with an exception (it cannot decode them): count them."""
        for pdu in pdus:
            if self.framer.decoder.decode(pdu) is None:
                gate.note_malformed(self._peer(), f"undecodable PDU (function {pdu[0]}, "
                                    f"{len(pdu)} bytes)", "answered ILLEGAL FUNCTION")

    def _watch_partial(self, gate: Gate) -> None:
        """A frame left incomplete for TRUNCATED_AFTER_S is truncated: drop the connection."""
        timer = getattr(self, "_partial_timer", None)
        if timer is not None:
            timer.cancel()
            self._partial_timer = None
        if self._frames.partial:
            self._partial_timer = self.loop.call_later(TRUNCATED_AFTER_S, self._truncated, gate,
                                                       self._last_data)

    def _truncated(self, gate: Gate, stamp: float) -> None:
        self._partial_timer = None
        if self._last_data == stamp and self._frames.partial and self.transport is not None:
            self._drop(gate, f"truncated frame: {self._frames.partial} bytes, then nothing for "
                       f"{TRUNCATED_AFTER_S:.0f} s")

    def _throttle(self, gate: Gate, now: float, requests: int) -> None:
        """Token buckets per connection and per server: past either rate, stop reading this
        socket for a while (TCP backpressure); flooding clients slow themselves down and the
        server thread stays idle. Each request over a rate counts as throttled."""
        bucket = getattr(self, "_bucket", None)
        if bucket is None:
            bucket = self._bucket = TokenBucket(gate.max_requests_per_s,
                                                _burst(gate.max_requests_per_s))
        bucket.rate = gate.max_requests_per_s
        wait = 0.0
        for _ in range(max(1, requests)):
            over = max(bucket.take(now), gate.total.take(now))
            if over > 0:
                self._note_throttled(gate)
            wait = max(wait, over)
        if wait > 0:
            self.transport.pause_reading()
            self.loop.call_later(wait, self._resume)

    def _note_throttled(self, gate: Gate) -> None:
        gate.throttled += 1
        self._throttled_here = getattr(self, "_throttled_here", 0) + 1
        self._last_throttled = time.monotonic()
        if getattr(self, "_flooding", False):
            return
        self._flooding = True
        log.warning("%s: client %s is over the request rate (%g/s per connection, %g/s in all): "
                    "reading it more slowly", gate.what, self._peer(), gate.max_requests_per_s,
                    gate.total.rate)
        self.loop.call_later(FLOOD_QUIET_S, self._flood_check, gate)

    def _flood_check(self, gate: Gate) -> None:
        if not getattr(self, "_flooding", False):
            return
        quiet = time.monotonic() - self._last_throttled
        if quiet < FLOOD_QUIET_S and self.transport is not None:
            self.loop.call_later(FLOOD_QUIET_S - quiet, self._flood_check, gate)
            return
        self._flooding = False
        how = "is back under the request rate" if self.transport is not None else "disconnected"
        log.warning("%s: client %s %s (%d of its requests throttled)", gate.what, self._peer(),
                    how, self._throttled_here)

    def _resume(self) -> None:
        if self.transport is not None and not self.is_closing:
            self.transport.resume_reading()

    def _check_idle(self, gate: Gate, peer: Any) -> None:
        silent = time.monotonic() - self._last_data
        if silent >= gate.idle_timeout_s:
            log.info("%s: closing connection from %s, silent for %.1f s", gate.what, peer, silent)
            self.close()
            self._release()
            return
        self._idle = self.loop.call_later(gate.idle_timeout_s - silent, self._check_idle, gate, peer)

    def _release(self) -> None:
        if getattr(self, "_partial_timer", None) is not None:
            self._partial_timer.cancel()  # type: ignore[union-attr]
            self._partial_timer = None
        if getattr(self, "_idle", None) is not None:
            self._idle.cancel()  # type: ignore[union-attr]
            self._idle = None
        if getattr(self, "_counted", False):
            self._counted = False
            self.server.gate.active -= 1

    def connection_lost(self, exc: Exception | None) -> None:
        self._release()
        super().connection_lost(exc)


def _new_handler(server: Any) -> ServerRequestHandler:
    """A gated handler; also drops handlers of connections that never completed (a refused TLS
    handshake never reaches the handler, and pymodbus would keep it forever)."""
    now = time.monotonic()
    dead = [key for key, handler in server.active_connections.items()
            if handler.transport is None and now - getattr(handler, "created", now) > NEVER_MADE_S]
    for key in dead:
        del server.active_connections[key]
    handler = GatedHandler(server, server.trace_packet, server.trace_pdu, server.trace_connect)
    handler.created = now
    return handler


class GatedTcpServer(ModbusTcpServer):
    gate: Gate | None = None

    def callback_new_connection(self) -> ServerRequestHandler:
        return _new_handler(self)


class GatedTlsServer(ModbusTlsServer):
    gate: Gate | None = None

    def callback_new_connection(self) -> ServerRequestHandler:
        return _new_handler(self)


class _LoggedHandshake(ssl.SSLObject):
    """Logs why a client was refused at the TLS handshake (asyncio keeps that to itself)."""

    gate: Gate | None = None

    def do_handshake(self) -> None:
        try:
            super().do_handshake()
        except (ssl.SSLWantReadError, ssl.SSLWantWriteError):
            raise
        except ssl.SSLError as exc:
            if self.gate is not None:
                self.gate.refuse("a TLS client", f"handshake failed: {exc.reason or exc}")
            raise


def tls_context(config: ModbusTlsConfig, gate: Gate | None = None) -> ssl.SSLContext:
    """Server context: TLS 1.2+, our certificate, clients must present one signed by ``ca``."""
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    context.sslobject_class = type("LoggedHandshake", (_LoggedHandshake,), {"gate": gate})
    context.minimum_version = ssl.TLSVersion.TLSv1_2
    context.verify_mode = ssl.CERT_REQUIRED
    for key, load in (("cert", lambda: context.load_cert_chain(config.cert, config.key)),
                      ("ca", lambda: context.load_verify_locations(cafile=config.ca))):
        try:
            load()
        except (OSError, ssl.SSLError) as exc:
            path = config.ca if key == "ca" else f"{config.cert} / {config.key}"
            raise ConfigError(f"outputs.modbus_tls.{key}: cannot load {path}: {exc}") from exc
    return context

"""Who may talk to a Modbus TCP/TLS server: allowed networks, a connection limit, an idle
timeout, request rates per client address, and for TLS the certificate check at the handshake.

A refused connection is closed at once and logged (the first 20, then every 1000th); at the
connection limit a connection is closed to make room for the new client (``Gate._evictable``:
first one of an address holding several slots, then one that never sent a whole request, then
the one idle longest); only when every connection is at work is the new one refused.
Refusals count in ``Gate.refused``, requests delayed by a rate in ``Gate.throttled``, bad frames
(see ``connection``) in ``Gate.malformed``. ``FrameCheck`` cuts each connection's byte stream
into frames by their MBAP headers.
"""

from __future__ import annotations

import ipaddress
import logging
import ssl
from collections import Counter
from typing import Any, Protocol

from appliance.errors import ConfigError
from firmware_bridge.config import ModbusTlsConfig

log = logging.getLogger("fieldsense.bridge")
MBAP_BYTES = 7  # transaction id, protocol id, length, unit id
MAX_LENGTH = 254  # MBAP length field: unit id + a PDU of at most 253 bytes
EVICT_IDLE_S = 1.0  # a connection without a complete request this long may be evicted
SILENT_GRACE_S = 0.25  # a connection that never sent a whole request may be evicted this old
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
    value = extension.value
    if not isinstance(value, x509.UnrecognizedExtension):  # the role OID is not one cryptography knows
        return ""
    raw = value.value  # the extension's DER value: a UTF8String (tag 0x0C)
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
    complete frames as (transaction id, unit id, PDU) and a problem ("" when the stream is
    sound so far); ``partial`` is the number of bytes of an incomplete frame waiting for the
    rest."""

    def __init__(self) -> None:
        self.buffer = bytearray()

    def feed(self, data: bytes) -> tuple[list[tuple[int, int, bytes]], str]:
        self.buffer += data
        frames: list[tuple[int, int, bytes]] = []
        while len(self.buffer) >= MBAP_BYTES:
            protocol = int.from_bytes(self.buffer[2:4], "big")
            length = int.from_bytes(self.buffer[4:6], "big")
            if protocol != 0:
                return frames, f"bad MBAP header: protocol id {protocol} (Modbus is 0)"
            if not 2 <= length <= MAX_LENGTH:
                return frames, f"bad MBAP length {length} (a frame has 2..{MAX_LENGTH})"
            if len(self.buffer) < 6 + length:
                break
            frames.append((int.from_bytes(self.buffer[0:2], "big"), self.buffer[6],
                           bytes(self.buffer[MBAP_BYTES:6 + length])))
            del self.buffer[:6 + length]
        return frames, ""

    @property
    def partial(self) -> int:
        return len(self.buffer)


class Admitted(Protocol):
    """What the gate needs of a connection it admitted."""

    last_request: float  # monotonic s of its last complete request (or of its start)
    started: float  # monotonic s it was accepted
    requests: int  # complete requests received

    def busy(self) -> bool: ...

    def evict(self, reason: str) -> None: ...


class Gate:
    """Who may connect and how fast: allowed networks, a connection limit (the connection idle
    longest makes room for a new client), an idle timeout, request rates per client address;
    counts refusals, evictions, throttled requests and malformed frames."""

    def __init__(self, what: str, allowed: tuple[str, ...], max_connections: int,
                 idle_timeout_s: float, max_requests_per_s: float = 0.0,
                 max_total_requests_per_s: float = 0.0, handshake_timeout_s: float = 10.0) -> None:
        self.what = what
        self.networks = [ipaddress.ip_network(n, strict=False) for n in allowed]
        self.max_connections = max_connections
        self.idle_timeout_s = idle_timeout_s
        self.max_requests_per_s = max_requests_per_s
        self.max_total_requests_per_s = max_total_requests_per_s
        self.handshake_timeout_s = handshake_timeout_s
        self.connections: dict[Admitted, str] = {}  # connection -> its client address
        self.buckets: dict[str, TokenBucket] = {}  # client address -> its request bucket
        self.throttled = 0
        self.malformed = 0
        self.refused = 0
        self.evicted = 0

    @property
    def active(self) -> int:
        return len(self.connections)

    def note_malformed(self, peer: Any, what: str, action: str) -> None:
        self.malformed += 1
        if self.malformed <= 20 or self.malformed % 1000 == 0:
            log.warning("%s: malformed frame from %s: %s; %s (%d malformed so far)", self.what,
                        peer, what, action, self.malformed)

    def not_allowed(self, peer: Any) -> str:
        """Why ``peer``'s address may not connect at all, or ""."""
        if not self.networks:
            return ""
        try:
            address = ipaddress.ip_address(peer[0])
        except (TypeError, ValueError, IndexError):
            return f"unknown peer address {peer!r}"
        address = getattr(address, "ipv4_mapped", None) or address
        if not any(address in network for network in self.networks):
            return "not in allowed_clients"
        return ""

    def admit(self, connection: Admitted, peer: Any, now: float) -> bool:
        """Count ``connection`` in, making room at the limit (``_evictable``); False (and
        logged) when refused."""
        reason = self.not_allowed(peer)
        address = str(peer[0]) if peer else "?"
        if not reason and len(self.connections) >= self.max_connections:
            victim = self._evictable(address, now)
            if victim is not None:
                self.evicted += 1
                victim.evict(f"{victim.requests} requests, idle for "
                             f"{now - victim.last_request:.1f} s, making room for {address}")
                self.release(victim)
            else:
                reason = f"max_connections ({self.max_connections}) reached, none idle"
        if reason:
            self.refuse(peer, reason)
            return False
        self.connections[connection] = address
        return True

    def _evictable(self, newcomer: str, now: float) -> Admitted | None:
        """The connection to close for a newcomer from ``newcomer``, or None when every one is
        at work. A client address holding several slots gives one up to a newcomer from
        elsewhere (its oldest not at work, one that never sent a request first); otherwise
        (a newcomer from that address, or one connection per address) the oldest that never
        sent a whole request or finished its handshake (``SILENT_GRACE_S`` old: slowloris,
        idle hordes, TLS handshakes never made), else the one idle longest (``EVICT_IDLE_S``)."""
        held = Counter(self.connections.values())
        top, most = held.most_common(1)[0]
        free = [c for c in self.connections if not c.busy()]
        if most > 1 and top != newcomer:
            hogged = [c for c in free if self.connections[c] == top]
            if hogged:
                return min(hogged, key=lambda c: (bool(c.requests), c.last_request))
        silent = [c for c in free if not c.requests and now - c.started >= SILENT_GRACE_S]
        if silent:
            return min(silent, key=lambda c: c.started)
        idle = [c for c in free if now - c.last_request >= EVICT_IDLE_S]
        return min(idle, key=lambda c: c.last_request) if idle else None

    def release(self, connection: Admitted) -> None:
        address = self.connections.pop(connection, None)
        if address is not None and address not in self.connections.values():
            self.buckets.pop(address, None)

    def refuse(self, peer: Any, reason: str) -> None:
        self.refused += 1
        if self.refused <= 20 or self.refused % 1000 == 0:
            log.warning("%s: refused connection from %s: %s (%d refused so far)", self.what,
                        peer, reason, self.refused)

    def delay(self, address: str, now: float) -> float:
        """Seconds the next request from ``address`` must wait (0: serve it now). Each client
        address has its own bucket: ``max_requests_per_s``, or its fair share of
        ``max_total_requests_per_s`` among the addresses connected, whichever is lower. A
        flooding client waits for itself alone."""
        rates = [r for r in (self.max_requests_per_s, self._share()) if r > 0]
        if not rates:
            return 0.0
        rate = min(rates)
        bucket = self.buckets.get(address)
        if bucket is None:
            bucket = TokenBucket(rate, _burst(rate))
            if address in self.connections.values():  # buckets live as long as connections
                self.buckets[address] = bucket
        bucket.rate, bucket.burst = rate, _burst(rate)
        wait = bucket.take(now)
        if wait > 0:
            self.throttled += 1
        return wait

    def _share(self) -> float:
        if self.max_total_requests_per_s <= 0:
            return 0.0
        return self.max_total_requests_per_s / max(1, len(set(self.connections.values())))


def tls_context(config: ModbusTlsConfig) -> ssl.SSLContext:
    """Server context: TLS 1.2+, our certificate, clients must present one signed by ``ca``."""
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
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

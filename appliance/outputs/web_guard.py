"""What keeps ``[outputs.web]`` contained: credentials and the limits on connections.

Connections are counted by a thin protocol wrapper around aiohttp's request handler: past
``max_connections`` the oldest idle connection is closed (or the new one, when none is idle); a
client that has begun a request but not finished its headers within ``header_timeout_s`` is
closed (slowloris); an idle one after ``idle_timeout_s``.
"""

from __future__ import annotations

import asyncio
import base64
import hmac
import os
import stat
import time
from dataclasses import dataclass, field
from typing import Any

from aiohttp import web

from appliance.errors import OutputError


# ---- credentials ------------------------------------------------------------------------------
def _private_text(path: str, key: str) -> str:
    try:
        mode = os.stat(path).st_mode
        with open(path, encoding="utf-8") as handle:
            text = handle.read()
    except OSError as exc:
        raise OutputError(f"outputs.web.{key}: cannot read {path}: {exc.strerror}") from exc
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise OutputError(f"outputs.web.{key}: {path} is readable by others "
                          f"(mode {stat.S_IMODE(mode):o}); chmod 600 it")
    return text


@dataclass(frozen=True, slots=True)
class Credentials:
    """A bearer token and/or ``user:password`` pairs; empty: no credential asked."""

    token: str = ""
    passwords: dict[str, str] = field(default_factory=dict)

    @classmethod
    def load(cls, token_file: str, password_file: str) -> Credentials:
        token = _private_text(token_file, "token_file").strip() if token_file else ""
        if token_file and not token:
            raise OutputError(f"outputs.web.token_file: {token_file} is empty")
        passwords: dict[str, str] = {}
        if password_file:
            for number, line in enumerate(_private_text(password_file, "password_file").splitlines(), 1):
                if not line.strip() or line.lstrip().startswith("#"):
                    continue
                user, sep, password = line.partition(":")
                if not sep or not user or not password:
                    raise OutputError(f"outputs.web.password_file: {password_file} line {number}: "
                                      "expected user:password")
                passwords[user] = password
        return cls(token, passwords)

    @property
    def required(self) -> bool:
        return bool(self.token or self.passwords)

    def allows(self, request: web.Request) -> bool:
        header = request.headers.get("Authorization", "")
        scheme, _, value = header.partition(" ")
        if self.token:
            offered = value if scheme.lower() == "bearer" else request.query.get("token", "")
            if offered and hmac.compare_digest(offered.encode(), self.token.encode()):
                return True
        if self.passwords and scheme.lower() == "basic":
            try:
                user, _, password = base64.b64decode(value, validate=True).decode().partition(":")
            except (ValueError, UnicodeDecodeError):
                return False
            known = self.passwords.get(user)
            return known is not None and hmac.compare_digest(password.encode(), known.encode())
        return False


# ---- connection limits ------------------------------------------------------------------------
@dataclass(slots=True)
class Connection:
    transport: asyncio.Transport
    opened: float
    last_data: float
    busy: int = 0  # requests being answered
    pending_since: float | None = None  # first byte of a request whose headers are not done


class Connections:
    """Every open connection of the page's server, with the limits enforced on them."""

    def __init__(self, limit: int, header_timeout_s: float, idle_timeout_s: float) -> None:
        self.limit, self.header_timeout_s, self.idle_timeout_s = limit, header_timeout_s, idle_timeout_s
        self.open: dict[int, Connection] = {}  # id(aiohttp handler) -> connection
        self.refused = 0
        self.evicted = 0
        self.peak = 0  # most connections open at once
        self.timed_out = 0

    def opened(self, key: int, transport: asyncio.Transport) -> None:
        now = time.monotonic()
        if len(self.open) >= self.limit:
            idle = [(c.last_data, k) for k, c in self.open.items() if not c.busy]
            if not idle:
                self.refused += 1
                transport.abort()
                return
            _, oldest = min(idle)
            self.evicted += 1
            self.open.pop(oldest).transport.abort()
        self.open[key] = Connection(transport, now, now)
        self.peak = max(self.peak, len(self.open))

    def data(self, key: int) -> None:
        connection = self.open.get(key)
        if connection is not None:
            connection.last_data = time.monotonic()
            if not connection.busy and connection.pending_since is None:
                connection.pending_since = connection.last_data

    def begin(self, key: int) -> None:
        connection = self.open.get(key)
        if connection is not None:
            connection.busy += 1
            connection.pending_since = None

    def end(self, key: int) -> None:
        connection = self.open.get(key)
        if connection is not None:
            connection.busy = max(0, connection.busy - 1)
            connection.last_data = time.monotonic()

    def closed(self, key: int) -> None:
        self.open.pop(key, None)

    def sweep(self) -> None:
        now = time.monotonic()
        for key, c in list(self.open.items()):
            slow_headers = c.pending_since is not None and now - c.pending_since > self.header_timeout_s
            idle = not c.busy and c.pending_since is None and now - c.last_data > self.idle_timeout_s
            if slow_headers or idle:
                self.timed_out += 1
                self.open.pop(key, None)
                c.transport.abort()


class Tracked(asyncio.Protocol):
    """aiohttp's request handler behind a wrapper that reports to ``Connections``."""

    def __init__(self, inner: Any, connections: Connections) -> None:
        self.inner, self.connections, self.key = inner, connections, id(inner)

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.connections.opened(self.key, transport)  # type: ignore[arg-type]  # a TCP transport
        self.inner.connection_made(transport)

    def data_received(self, data: bytes) -> None:
        self.connections.data(self.key)
        self.inner.data_received(data)

    def eof_received(self) -> bool | None:
        return self.inner.eof_received()

    def connection_lost(self, exc: Exception | None) -> None:
        self.connections.closed(self.key)
        self.inner.connection_lost(exc)

    def pause_writing(self) -> None:
        self.inner.pause_writing()

    def resume_writing(self) -> None:
        self.inner.resume_writing()

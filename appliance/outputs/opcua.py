"""``[outputs.opcua]``: an OPC UA server (asyncua) with the published values as variables.

Address space: ``Objects/<site name>/system/<field>`` and ``Objects/<site name>/<estimator>/<output>``
(node ids ``ns=<urn:fieldsense:<site>>;s=<block>/<name>``), one variable per point of the catalogue
(``points``) with its data type, ``EngineeringUnits`` (EUInformation, UNECE codes), ``EURange``,
``EnumStrings`` for labelled values, the description, the value's StatusCode from the result
status and its SourceTimestamp from the data time. The commands of the catalogue (enable, each
estimator's declared commands, acknowledge_faults and record on the site object) are methods taking one
integer, queued by name in the published state and executed at the next loop tick, refused
with BadUserAccessDenied unless ``allow_writes``, BadOutOfRange outside their range.

Security: the listed ``security_policies`` only (``Basic256Sha256_SignAndEncrypt`` by default,
``None`` only when listed) with the server's ``cert``/``key``; client application certificates
must be in (or signed by a CA in) ``trusted_clients``; the user identity is the client's
certificate (X509 token), anonymous sessions only with ``allow_anonymous``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from appliance.errors import OutputError
from appliance.outputs.base import ApplianceInfo, AsyncioThread, Output
from appliance.outputs.points import block_values, points
from appliance.outputs.state import CommandDef, CommandResult, Refusal, state_for
from appliance.snapshot import Snapshot
from appliance.validate import bounded

log = logging.getLogger("fieldsense.output.opcua")
POLICIES = ("Basic256Sha256_SignAndEncrypt", "Basic256Sha256_Sign", "None")
COMMAND_WAIT_S = 5.0
RETRY_S = 30.0  # between attempts to listen (building the address space costs seconds of CPU)


@dataclass(frozen=True, slots=True)
class OpcuaConfig:
    """``endpoint``: ``opc.tcp://host:port``; ``security_policies``: of ``POLICIES``;
    ``allow_anonymous``; ``cert``/``key``: the server's certificate (DER or PEM) and PEM key,
    required with any Basic256Sha256 policy; ``trusted_clients``: a folder of trusted client (or
    CA) certificates, empty: any client certificate (logged as a warning); ``allow_writes``:
    the command methods act."""

    endpoint: str = "opc.tcp://127.0.0.1:4840"
    security_policies: tuple[Literal["Basic256Sha256_SignAndEncrypt", "Basic256Sha256_Sign",
                                     "None"], ...] = ("Basic256Sha256_SignAndEncrypt",)
    allow_anonymous: bool = False
    cert: str = ""
    key: str = ""
    trusted_clients: str = ""
    allow_writes: bool = False
    max_message_bytes: int = bounded(1 << 20, low=8192, high=1 << 30,
                                     help="largest message chunk a client may send, bytes")
    max_connections: int = bounded(64, low=1, high=10_000, help="client connections at once")
    hello_timeout_s: float = bounded(10.0, low=0.5, high=300.0,
                                     help="seconds a new connection has to send its Hello")
    max_messages_per_s: int = bounded(200, low=1, high=100_000,
                                      help="message chunks a client may send a second (more wait)")

    def __post_init__(self) -> None:
        if not self.endpoint.startswith("opc.tcp://"):
            raise ValueError(f"endpoint: {self.endpoint!r} is not opc.tcp://host:port")
        if not self.security_policies:
            raise ValueError("security_policies: at least one")
        secure = [p for p in self.security_policies if p != "None"]
        if secure and not (self.cert and self.key):
            raise ValueError(f"cert and key: required for {', '.join(secure)}")


def _host_port(endpoint: str) -> tuple[str, int]:
    """(host, port) of ``opc.tcp://host:port`` (port 4840 when none is given)."""
    from urllib.parse import urlsplit

    parts = urlsplit(endpoint)
    return parts.hostname or "0.0.0.0", parts.port or 4840


def _format(path: str) -> str:
    """``pem`` or ``der`` from the file's first bytes (asyncua goes by the file name's end)."""
    try:
        with open(path, "rb") as handle:
            return "pem" if handle.read(11) == b"-----BEGIN " else "der"
    except OSError:
        return "der"  # the load reports the missing file


class OpcuaOutput(Output):
    """The server runs on an asyncio loop in its own thread; ``publish`` hands it each tick's
    state (a wake-up), commands wait in the published state for the next tick."""

    def __init__(self, config: OpcuaConfig, info: ApplianceInfo) -> None:
        super().__init__(config, info)
        self.state, self._owns_state = state_for(info)
        self.catalogue = self.state.catalogue
        self.points = points(self.catalogue)
        self.site = info.site
        self.rejected = 0  # method calls refused (server thread)
        self.thread = AsyncioThread("opcua-server", "opcua", self._serve, log)
        self._wake: asyncio.Event | None = None
        self._stop: asyncio.Event | None = None
        self.listening = threading.Event()
        self._waiting: list[tuple[asyncio.Future[int], int]] = []  # (future, commands done before)
        self.endpoint = config.endpoint
        self.updates = 0
        self.guard: Any = None  # opcua_guard.Guard once listening

    def start(self) -> None:
        thread = self.thread
        thread.start(60.0)
        if thread.error is not None:
            thread.stop(10.0)
            raise OutputError(f"outputs.opcua: cannot serve {self.config.endpoint}: "
                              f"{thread.error}") from thread.error

    def publish(self, snapshot: Snapshot) -> None:
        if self._owns_state:
            self.state.publish(snapshot)
        wake = self._wake
        if wake is not None:
            self.thread.call_soon(wake.set)

    def close(self) -> None:
        self.thread.stop(15.0)

    def counters(self) -> dict[str, int]:
        """Clients refused and connections dropped by the guard (see ``Loop.counters``)."""
        guard = self.guard
        return {"opcua_refused": guard.counters.refused if guard else 0,
                "opcua_dropped": guard.counters.dropped if guard else 0,
                "opcua_throttled": guard.counters.throttled if guard else 0}

    # ---- server thread
    async def _serve(self, stop: asyncio.Event) -> None:
        """Serve until closed; a server that cannot listen (port taken) is logged and tried
        again every ``RETRY_S`` (start returns after the first attempt); a bad certificate or
        trust folder is a start error. asyncua listens on a loopback port; the guard
        (``opcua_guard``) on the endpoint."""
        self._wake, self._stop = asyncio.Event(), stop
        failures = 0
        while not self._stop.is_set():
            server, space = await self._build()
            try:
                await self._listen(server)
            except OSError as exc:
                failures += 1
                if failures <= 3 or failures % 20 == 0:
                    log.error("opcua: cannot listen on %s (%s; %d attempts); retrying every "
                              "%.0f s", self.config.endpoint, exc, failures, RETRY_S)
                self.thread.ready.set()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._stop.wait(), RETRY_S)
                continue
            try:
                await self._run_server(space)
            finally:
                if self.guard is not None:
                    await self.guard.stop()
                await server.stop()

    async def _listen(self, server: Any) -> None:
        """asyncua on 127.0.0.1 (a free port), then the guard on the endpoint's address."""
        from appliance.outputs.opcua_guard import Guard

        server.socket_address = ("127.0.0.1", 0)
        # the guard holds the limit; asyncua may briefly see closed relays still open
        server.iserver.max_connections = 2 * self.config.max_connections
        await server.start()
        inner = ("127.0.0.1", server.bserver.port)
        guard = Guard(inner, self.config.max_message_bytes, self.config.max_connections,
                      self.config.hello_timeout_s, self.config.max_messages_per_s)
        if self.guard is not None:  # a reopened server keeps counting
            guard.counters = self.guard.counters
        try:
            await guard.start(*_host_port(self.config.endpoint))
        except OSError:
            await server.stop()
            raise
        self.guard = guard

    async def _build(self) -> tuple[Any, Any]:
        from asyncua import Server

        from appliance.outputs.opcua_space import AddressSpace

        server = Server()
        await server.init()
        await self._secure(server)
        space = AddressSpace(server, self)
        await space.build()
        return server, space

    async def _run_server(self, space: Any) -> None:
        assert self._stop is not None
        log.info("opcua: serving %s (%s; anonymous %s; commands %s)", self.config.endpoint,
                 ", ".join(self.config.security_policies),
                 "allowed" if self.config.allow_anonymous else "refused",
                 "allowed" if self.config.allow_writes else "refused")
        self.listening.set()
        self.thread.ready.set()
        updater = asyncio.create_task(self._update(space))
        await self._stop.wait()
        updater.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await updater

    async def _secure(self, server: Any) -> None:
        from asyncua import ua
        from asyncua.crypto.truststore import TrustStore
        from asyncua.crypto.validator import CertificateValidator, CertificateValidatorOptions

        config = self.config
        server.set_endpoint(config.endpoint)
        server.set_server_name(f"fieldsense {self.site}")
        await server.set_application_uri(f"urn:fieldsense:{self.site}:server")
        server.set_security_policy([getattr(ua.SecurityPolicyType,
                                            "NoSecurity" if p == "None" else p)
                                    for p in config.security_policies])
        tokens = [ua.X509IdentityToken] + ([ua.AnonymousIdentityToken]
                                           if config.allow_anonymous else [])
        server.set_identity_tokens(tokens)
        if config.cert:
            try:
                await server.load_certificate(config.cert, format=_format(config.cert))
                await server.load_private_key(config.key, format=_format(config.key))
            except (OSError, ValueError) as exc:
                raise OutputError(f"outputs.opcua.cert: cannot load {config.cert} / {config.key}: "
                                  f"{exc}") from exc
        options = CertificateValidatorOptions.TIME_RANGE | CertificateValidatorOptions.PEER_CLIENT
        store = None
        if config.trusted_clients:
            if not Path(config.trusted_clients).is_dir():
                raise OutputError(f"outputs.opcua.trusted_clients: {config.trusted_clients} is "
                                  "not a folder")
            store = TrustStore([Path(config.trusted_clients)], [])
            await store.load()
            options |= CertificateValidatorOptions.TRUSTED
        else:
            log.warning("opcua: no trusted_clients folder: any client certificate is accepted")
        server.set_certificate_validator(CertificateValidator(options, store))

    async def _update(self, space: Any) -> None:
        assert self._wake is not None
        shown = None
        while True:
            await self._wake.wait()
            self._wake.clear()
            state = self.state.state
            if state is shown or state.snapshot is None:
                continue
            shown = state
            values = block_values(state, self.catalogue, self.points, self.state.map_id,
                                  self.rejected)
            await space.show(values, state.snapshot.wall)
            self.updates += 1
            self._settle(state.commands_done, state.command_result)

    # ---- commands (server thread)
    async def command(self, command: CommandDef, value: Any) -> Any:
        """A method call: queue the command by name, wait for the tick that runs it."""
        from asyncua import ua

        try:
            number = int(value)
        except (TypeError, ValueError):
            return ua.StatusCode(ua.StatusCodes.BadTypeMismatch)
        done = self.state.state.commands_done
        if not self.config.allow_writes:
            self.rejected += 1
            log.warning("opcua: command %s=%d refused: allow_writes is off", command.name, number)
            return ua.StatusCode(ua.StatusCodes.BadUserAccessDenied)
        refused = self.state.submit([(command.name, number)])
        if refused is not None:
            self.rejected += 1
            code = "BadOutOfRange" if refused is Refusal.OUT_OF_RANGE else "BadUserAccessDenied"
            return ua.StatusCode(getattr(ua.StatusCodes, code))
        future: asyncio.Future[int] = asyncio.get_running_loop().create_future()
        self._waiting.append((future, done))
        try:
            result = await asyncio.wait_for(future, COMMAND_WAIT_S)
        except TimeoutError:
            return ua.StatusCode(ua.StatusCodes.BadTimeout)
        return ua.StatusCode(ua.StatusCodes.Good if result == CommandResult.DONE
                             else ua.StatusCodes.BadRequestNotAllowed)

    def _settle(self, done: int, result: int) -> None:
        waiting, self._waiting = self._waiting, []
        for future, before in waiting:
            if done > before and not future.done():
                future.set_result(result)
            elif not future.done():
                self._waiting.append((future, before))

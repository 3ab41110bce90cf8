"""Modbus servers as appliance outputs: TCP, TCP with TLS (Modbus/TCP Security) and RTU.

Each server runs on an asyncio loop in its own thread beside the fixed-rate loop; the loop's
``publish`` only swaps in a new immutable state (see ``bridge``). A server that cannot listen
(port taken, serial adapter missing) logs why and retries; the appliance keeps running.
TCP and TLS connections pass a ``gate.Gate`` (allowed networks, connection limit, idle
timeout, request rates) and are served by ``connection.Connection``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import threading
import time
from collections.abc import Awaitable, Callable
from typing import Any

from pymodbus.exceptions import NoSuchIdException
from pymodbus.pdu.decoders import DecodePDU
from pymodbus.pdu.device import ModbusDeviceIdentification
from pymodbus.pdu.mei_message import ReadDeviceInformationRequest, ReadDeviceInformationResponse
from pymodbus.server import ModbusSerialServer
from pymodbus.simulator import SimDevice
from pymodbus.simulator.simcore import SimCore

from appliance.errors import OutputError
from appliance.outputs.base import ApplianceInfo, AsyncioThread, Output
from appliance.snapshot import Snapshot
from firmware_bridge.bridge import Bridge
from firmware_bridge.config import ModbusConfig, ModbusRtuConfig, ModbusTcpConfig, ModbusTlsConfig
from firmware_bridge.connection import GatedTcpServer, GatedTlsServer
from firmware_bridge.gate import Gate, tls_context
from firmware_bridge.regmap import map_for_info

# the config classes are named here too: OUTPUTS takes a section's config and output from one module
__all__ = ["ModbusConfig", "ModbusRtuConfig", "ModbusRtuOutput", "ModbusTcpConfig",
           "ModbusTcpOutput", "ModbusTlsConfig", "ModbusTlsOutput", "ServerThread"]

log = logging.getLogger("fieldsense.bridge")
RETRY_S = 5.0  # longest wait between attempts to open a server
RETRY_INITIAL_S = 0.5  # first wait; doubled after each failure
WATCH_S = 0.5  # how often a serving server's liveness is checked
LOST_GRACE_S = 1.5  # pymodbus reopens a lost serial port once after 1 s: give it that first


def _reason(exc: BaseException) -> str:
    text = str(exc) or repr(exc)
    return text if isinstance(exc, OSError | RuntimeError) else f"{type(exc).__name__}: {text}"


class LogBudget(logging.Filter):
    """Passes at most ``budget`` records per ``window_s`` (pymodbus logs every bad frame at
    ERROR, so a client sending garbage would otherwise flood the journal); says how many it
    dropped when the next window opens."""

    def __init__(self, budget: int = 20, window_s: float = 60.0) -> None:
        super().__init__()
        self.budget, self.window_s = budget, window_s
        self.window_start, self.passed, self.dropped = float("-inf"), 0, 0

    def filter(self, record: logging.LogRecord) -> bool:
        now = time.monotonic()
        if now - self.window_start >= self.window_s:
            if self.dropped:
                log.warning("%d pymodbus messages suppressed in the last %.0f s", self.dropped,
                            self.window_s)
            self.window_start, self.passed, self.dropped = now, 0, 0
        if self.passed < self.budget:
            self.passed += 1
            return True
        self.dropped += 1
        return False


PYMODBUS_LOG_BUDGET = LogBudget()


class UnitCore(SimCore):
    """pymodbus's datastore for SimDevices, raising NoSuchIdException for a unit id it does
    not serve (pymodbus 3.16 raises KeyError there and answers "device failure" with a traceback
    in the log). The server then answers 0x0B (gateway target failed to respond) over TCP, and
    stays silent over RTU, where another unit on the line may be the one addressed."""

    aliases: frozenset[int] = frozenset()  # further unit ids answered as the device's own

    def _check(self, device_id: int) -> int:
        if device_id in self.devices or 0 in self.devices:
            return device_id
        if device_id in self.aliases:
            return next(iter(self.devices))
        raise NoSuchIdException(f"unit id {device_id} is not served")

    async def async_getValues(self, device_id: int, func_code: int, address: int,
                              count: int = 1) -> Any:
        device_id = self._check(device_id)
        return await super().async_getValues(device_id, func_code, address, count)

    async def async_setValues(self, device_id: int, func_code: int, address: int,
                              values: Any) -> Any:
        device_id = self._check(device_id)
        return await super().async_setValues(device_id, func_code, address, values)


def serve_unit(server: Any, device: SimDevice, aliases: tuple[int, ...] = ()) -> Any:
    server.context = UnitCore(device)
    server.context.aliases = frozenset(aliases)
    answer_device_id(server, conformity(server.control.Identity))  # where ``identity`` is kept
    return server


def conformity(ident: ModbusDeviceIdentification) -> int:
    """Function 43/14's conformity level (MODBUS Application Protocol 1.1b3, 6.21) for the objects
    offered: 0x81 basic (0x00-0x02 only), 0x82 regular (up to 0x06), 0x83 extended (0x80 and
    above); the 0x80 bit: objects can also be read one at a time (read code 04)."""
    offered = [key for key, value in ident if value]
    if any(key >= 0x80 for key in offered):
        return 0x83
    return 0x82 if any(0x03 <= key <= 0x06 for key in offered) else 0x81


def answer_device_id(server: Any, level: int) -> None:
    """Make ``server`` answer function 43/14 with conformity ``level`` (pymodbus always says 0x83)."""

    class DeviceIdRequest(ReadDeviceInformationRequest):
        async def datastore_update(self, context: Any, device_id: int) -> Any:
            answer = await super().datastore_update(context, device_id)
            if isinstance(answer, ReadDeviceInformationResponse):
                answer.conformity = level
            return answer

    decoder = server.decoder  # this server's table only: pymodbus' class-level one stays as it is
    table = {code: dict(subs) for code, subs in DecodePDU.pdu_sub_table.items()}
    table[DeviceIdRequest.function_code][DeviceIdRequest.sub_function_code] = (
        DeviceIdRequest, ReadDeviceInformationResponse)
    decoder.pdu_sub_table = table


def identity(info: ApplianceInfo) -> ModbusDeviceIdentification:
    """What function 43/14 (read device identification) answers."""
    from appliance import __version__

    site = info.site
    return ModbusDeviceIdentification(info_name={
        "VendorName": "fieldsense", "ProductCode": "FS", "MajorMinorRevision": __version__,
        "ProductName": "fieldsense perception appliance", "ModelName": "fieldsense",
        "UserApplicationName": site})


class ServerThread:
    """An asyncio loop in a thread serving one pymodbus server made by ``factory``. A server
    that cannot open (port taken, adapter missing, a setting the port refuses) is logged with
    ``where`` and tried again with backoff up to ``retry_max_s``; one whose ``alive(server)``
    stays false for ``LOST_GRACE_S`` (a serial port that vanished) is closed and reopened the
    same way, each reopening counted in ``reopens``."""

    def __init__(self, name: str, what: str, factory: Callable[[], Awaitable[Any]],
                 where: str = "", alive: Callable[[Any], bool] | None = None,
                 retry_max_s: float = RETRY_S) -> None:
        self.name = name
        self.what = what
        self.where = where
        self._factory = factory
        self._alive = alive
        self.retry_max_s = retry_max_s
        self.reopens = 0
        self._thread = AsyncioThread(name, what, self._serve, log)
        self._stop: asyncio.Event | None = None
        self.listening = threading.Event()
        self.server: Any = None

    def start(self, timeout: float = 10.0) -> None:
        """Start; returns after the first attempt to listen (success or not)."""
        logging.getLogger("pymodbus.logging").addFilter(PYMODBUS_LOG_BUDGET)
        if not self._thread.start(timeout):
            raise OutputError(f"{self.what}: server did not start within {timeout} s")
        if self._thread.error is not None:
            raise OutputError(f"{self.what}: {self._thread.error}") from self._thread.error

    async def _serve(self, stop: asyncio.Event) -> None:
        self._stop = stop
        failures = 0
        while not self._stop.is_set():
            try:
                self.server = await self._factory()
                await self.server.serve_forever(background=True)
            except Exception as exc:  # port taken, adapter missing, parity a pty refuses: logged
                failures += 1
                wait = min(self.retry_max_s, RETRY_INITIAL_S * 2 ** (failures - 1))
                if failures <= 3 or failures % 60 == 0:
                    log.error("%s: cannot open%s: %s (%d attempts); retrying every %.1f s at most",
                              self.what, f" {self.where}" if self.where else "", _reason(exc),
                              failures, self.retry_max_s)
                self._thread.ready.set()
                await self._discard()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._stop.wait(), wait)
                continue
            if failures or self.reopens:
                log.warning("%s: serving again on %s after %d failed attempts", self.what,
                            self.where or self.address_text(), failures)
            failures = 0
            self.listening.set()
            self._thread.ready.set()
            log.info("%s: serving on %s", self.what, self.where or self.address_text())
            if await self._watch():
                self.reopens += 1
                log.warning("%s: %s is gone; closing and reopening (reopen %d)", self.what,
                            self.where or "the server", self.reopens)
            await self._discard()

    async def _watch(self) -> bool:
        """Wait for the stop; True when the server died first (``alive`` false too long)."""
        assert self._stop is not None
        lost_since: float | None = None
        while not self._stop.is_set():
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._stop.wait(), WATCH_S)
            if self._alive is None or self._stop.is_set():
                continue
            if self._alive(self.server):
                lost_since = None
            elif lost_since is None:
                lost_since = time.monotonic()
            elif time.monotonic() - lost_since > LOST_GRACE_S:
                return True
        return False

    async def _discard(self) -> None:
        server, self.server = self.server, None
        if server is not None:
            with contextlib.suppress(Exception):  # a half-open server: nothing more to release
                await server.shutdown()

    def address_text(self) -> str:
        address = self.address
        return f"{address[0]}:{address[1]}" if address else "?"

    @property
    def address(self) -> tuple[str, int] | None:
        """(host, port) a TCP server listens on, once listening."""
        transport = getattr(self.server, "transport", None)
        sockets = getattr(transport, "sockets", None)
        if not sockets:
            return None
        host, port = sockets[0].getsockname()[:2]
        return host, port

    def close(self) -> None:
        self._thread.stop(10.0)


class ModbusOutput(Output):
    """Base of the server outputs: one bridge (map, state, commands) and one server thread."""

    what = "modbus"

    def __init__(self, config: Any, info: ApplianceInfo) -> None:
        super().__init__(config, info)
        self.bridge = Bridge(map_for_info(info), info.command,
                             tuple(getattr(config, "write_roles", ())), shared=info.state)
        self.thread = ServerThread(f"modbus-{self.what}", f"modbus {self.what}", self._make_server)

    async def _make_server(self) -> Any:
        raise NotImplementedError

    def start(self) -> None:
        self.thread.start()

    def publish(self, snapshot: Snapshot) -> None:
        self.bridge.publish(snapshot)

    def close(self) -> None:
        self.thread.close()

    @property
    def address(self) -> tuple[str, int] | None:
        return self.thread.address


class ModbusTcpOutput(ModbusOutput):
    """``[outputs.modbus_tcp]``."""

    what = "tcp"

    def __init__(self, config: ModbusTcpConfig, info: ApplianceInfo) -> None:
        super().__init__(config, info)
        self.gate = Gate(f"modbus {self.what}", config.allowed_clients, config.max_connections,
                         config.idle_timeout_s, config.max_requests_per_s,
                         config.max_total_requests_per_s,
                         getattr(config, "handshake_timeout_s", 10.0))

    def counters(self) -> dict[str, int]:
        """Fault counters for the status registers (see ``Loop.counters``)."""
        return {"modbus_throttled": self.gate.throttled, "modbus_malformed": self.gate.malformed,
                "modbus_refused": self.gate.refused}

    async def _make_server(self) -> Any:
        device = self.bridge.device(self.config.unit_id)
        server = GatedTcpServer(device, address=(self.config.bind, self.config.port),
                                identity=identity(self.info))
        server.gate, server.bridge = self.gate, self.bridge
        return serve_unit(server, device, self.config.unit_ids)


class ModbusTlsOutput(ModbusTcpOutput):
    """``[outputs.modbus_tls]``: Modbus/TCP Security with mutual certificate authentication, and
    the TCP server's connection gate."""

    what = "tls"

    def __init__(self, config: ModbusTlsConfig, info: ApplianceInfo) -> None:
        super().__init__(config, info)
        self.sslctx = tls_context(config)

    async def _make_server(self) -> Any:
        device = self.bridge.device(self.config.unit_id)
        server = GatedTlsServer(device, address=(self.config.bind, self.config.port),
                                sslctx=self.sslctx, identity=identity(self.info))
        server.gate, server.bridge = self.gate, self.bridge
        return serve_unit(server, device, self.config.unit_ids)


class ModbusRtuOutput(ModbusOutput):
    """``[outputs.modbus_rtu]``: Modbus RTU on a serial port, reopened (backoff up to 2 s) when
    it vanishes and returns, as a device is."""

    what = "rtu"

    def __init__(self, config: ModbusRtuConfig, info: ApplianceInfo) -> None:
        super().__init__(config, info)
        where = (f"{config.port} ({config.baud} baud, parity {config.parity}, "
                 f"{config.stopbits} stop bit{'s' if config.stopbits != 1 else ''})")
        self.thread = ServerThread(f"modbus-{self.what}", f"modbus {self.what}", self._make_server,
                                   where=where, alive=_serial_open(config.port),
                                   retry_max_s=RTU_RETRY_MAX_S)

    def counters(self) -> dict[str, int]:
        """Reopenings of the port after it vanished (see ``Loop.counters``)."""
        return {"modbus_rtu_reopens": self.thread.reopens}

    async def _make_server(self) -> Any:
        config: ModbusRtuConfig = self.config
        device = self.bridge.device(config.unit_id)
        server = ModbusSerialServer(device, port=config.port, baudrate=config.baud,
                                    parity=config.parity, stopbits=config.stopbits, bytesize=8,
                                    ignore_missing_devices=True, identity=identity(self.info))
        return serve_unit(server, device, config.unit_ids)

    @property
    def address(self) -> tuple[str, int] | None:
        return None


RTU_RETRY_MAX_S = 2.0  # a serial port that returns answers again within about this


def _serial_open(port: str) -> Callable[[Any], bool]:
    """A liveness test of a serial server on ``port``: it holds the port open and the path still
    names the device it opened (an unplugged adapter's node goes, a pty pair's link goes or
    names another pty; a hung-up port need not raise on read)."""
    def alive(server: Any) -> bool:
        transport = getattr(server, "transport", None)
        if transport is None or transport.is_closing():
            return False
        serial = getattr(transport, "sync_serial", None)  # pymodbus' SerialTransport's port,
        if serial is None:  # None once it closed it (its is_closing() stays False)
            return False
        try:
            return os.fstat(serial.fileno()).st_rdev == os.stat(port).st_rdev
        except (OSError, ValueError, AttributeError):  # the path is gone, or the port closed
            return False
    return alive

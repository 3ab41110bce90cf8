"""The bridge's config sections: ``[outputs.modbus]`` (the register map), ``[outputs.modbus_tcp]``,
``[outputs.modbus_tls]`` (Modbus/TCP Security), ``[outputs.modbus_rtu]`` and ``[outputs.serial]``.

Checks that need only the section itself live here (CIDR syntax, base syntax); checks against
the estimators (a base naming an unknown instance) are made when the map is built.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from typing import Literal

from appliance.validate import bounded

COMMAND_BASE = 9000  # start of the command area (holding registers)
BLOCK_STRIDE = 100  # estimator blocks start on multiples of this


def parse_block_base(entry: str) -> tuple[str, int]:
    """``"instance=address"`` -> (instance, address); raises ValueError saying what is wrong."""
    name, sep, address = entry.partition("=")
    name, address = name.strip(), address.strip()
    if not sep or not name or not address.isdigit():
        raise ValueError(f"block_bases: {entry!r} is not \"<estimator>=<address>\"")
    base = int(address)
    if base % BLOCK_STRIDE or not BLOCK_STRIDE <= base < COMMAND_BASE:
        raise ValueError(f"block_bases: {entry!r}: the address must be a multiple of "
                         f"{BLOCK_STRIDE} from {BLOCK_STRIDE} to {COMMAND_BASE - BLOCK_STRIDE}")
    return name, base


@dataclass(frozen=True, slots=True)
class ModbusConfig:
    """The register map shared by every Modbus server. ``word_order``: 32-bit values high word
    first (``ABCD``), low word first (``CDAB``), or either with the bytes of each register
    swapped (``BADC``, ``DCBA``); ``mirror_holding``: the input registers can
    also be read as holding registers (function 3); ``allow_writes``: the command registers
    accept writes; ``block_bases``: fixed bases, ``["<estimator>=<address>", ...]``."""

    word_order: Literal["ABCD", "CDAB", "BADC", "DCBA"] = "ABCD"
    mirror_holding: bool = True
    allow_writes: bool = False
    block_bases: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        names = [parse_block_base(entry)[0] for entry in self.block_bases]
        if len(set(names)) != len(names):
            raise ValueError("block_bases: an estimator is named twice")

    def bases(self) -> dict[str, int]:
        return dict(parse_block_base(entry) for entry in self.block_bases)


def _check_networks(networks: tuple[str, ...]) -> None:
    for index, text in enumerate(networks):
        try:
            ipaddress.ip_network(text, strict=False)
        except ValueError as exc:
            raise ValueError(f"allowed_clients[{index}]: {text!r} is not a CIDR network "
                             f"(e.g. \"192.168.10.0/24\")") from exc


def _check_units(units: tuple[int, ...], low: int, high: int) -> None:
    for index, unit in enumerate(units):
        if not low <= unit <= high:
            raise ValueError(f"unit_ids[{index}]: {unit} is not a unit id {low}..{high}")


@dataclass(frozen=True, slots=True)
class ModbusTcpConfig:
    """A Modbus TCP server. ``port`` 0 picks a free port (tests); ``unit_ids``: further unit ids
    answered like ``unit_id`` (default 255); ``allowed_clients``: CIDR
    networks whose clients are served (empty: any); connections beyond ``max_connections`` or
    from elsewhere are closed at once and logged; ``idle_timeout_s``: a connection silent this
    long is closed (0: never); ``max_requests_per_s``: a connection sending faster is read more
    slowly (its requests wait in TCP buffers), so a flooding client cannot load the appliance;
    ``max_total_requests_per_s`` caps all connections together the same way."""

    bind: str = "127.0.0.1"
    port: int = bounded(5020, low=0, high=65535, help="TCP port (0: any free port)")
    unit_id: int = bounded(1, low=0, high=255, help="Modbus unit id answered (0: any)")
    allowed_clients: tuple[str, ...] = ()
    max_connections: int = bounded(16, low=1, high=1024, help="concurrent connections")
    idle_timeout_s: float = bounded(60.0, low=0.0, help="close connections silent this long (0: never)")
    max_requests_per_s: float = bounded(100.0, low=0.0, help="per connection; beyond it the "
                                        "server stops reading that socket for a while (0: no limit)")
    max_total_requests_per_s: float = bounded(500.0, low=0.0, help="all connections together "
                                              "(0: no limit)")
    # further unit ids answered like unit_id: 255 is what many PLCs and gateways send to a
    # Modbus TCP device (0 is broadcast on serial lines, so it is not among them by default)
    unit_ids: tuple[int, ...] = (255,)

    def __post_init__(self) -> None:
        _check_networks(self.allowed_clients)
        _check_units(self.unit_ids, 0, 255)


@dataclass(frozen=True, slots=True)
class ModbusTlsConfig(ModbusTcpConfig):
    """Modbus/TCP Security: TLS with mutual X.509 authentication (port 802 by convention), with
    every setting of a TCP server besides. ``cert``/``key``: the server's PEM certificate and
    key; ``ca``: the CA that signs clients' certificates (a client without one is refused at the
    handshake); ``write_roles``: roles (certificate extension 1.3.6.1.4.1.50316.802.1) whose
    clients may write commands, others are answered ILLEGAL FUNCTION (empty: any authenticated
    client); ``handshake_timeout_s``: a client that has not finished its TLS handshake this long
    after connecting is closed (connections are checked against ``allowed_clients`` and
    ``max_connections`` before the handshake)."""

    port: int = bounded(802, low=0, high=65535, help="TCP port (0: any free port)")
    handshake_timeout_s: float = bounded(10.0, low=0.1, high=120.0,
                                         help="seconds a client has to finish the TLS handshake")
    cert: str = ""
    key: str = ""
    ca: str = ""
    write_roles: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        problems = [f"{key}: required (path of a PEM file)" for key in ("cert", "key", "ca")
                    if not getattr(self, key)]
        for check in (lambda: _check_networks(self.allowed_clients),
                      lambda: _check_units(self.unit_ids, 0, 255)):
            try:
                check()
            except ValueError as exc:
                problems.append(str(exc))
        if problems:
            raise ValueError("; ".join(problems))


@dataclass(frozen=True, slots=True)
class ModbusRtuConfig:
    """A Modbus RTU server on a serial port (8 data bits). The Modbus serial line spec makes
    even parity the default; pseudo-terminals only take ``parity = "N"``."""

    port: str
    baud: int = bounded(19200, low=300, high=4_000_000, help="bits per second")
    parity: Literal["N", "E", "O"] = "E"
    stopbits: Literal[1, 2] = 1
    unit_id: int = bounded(1, low=1, high=247, help="Modbus unit id of this server")
    unit_ids: tuple[int, ...] = ()  # further unit ids this server answers on the line

    def __post_init__(self) -> None:
        _check_units(self.unit_ids, 1, 247)


@dataclass(frozen=True, slots=True)
class SerialConfig:
    """The sentence line: ``$FS<ID>,...*hh`` sentences on a serial port. ``estimators``: which
    ones (empty: all); ``rate_hz``: sentences of each estimator per second; ``system``: also
    send the ``$FSSYS`` sentence. ``port = "pty"`` makes a pseudo-terminal instead of opening
    a device (a simulated site); its path is logged and symlinked at ``link`` when given."""

    port: str
    baud: int = bounded(9600, low=300, high=4_000_000, help="bits per second")
    estimators: tuple[str, ...] = ()
    rate_hz: float = bounded(1.0, low=0.01, high=100.0, help="sentences per second per estimator")
    system: bool = True
    link: str = ""

"""Which Modbus requests the TCP/TLS servers answer, and the checks a request's PDU passes
before pymodbus decodes it (Modbus Application Protocol v1.1b3, section 6 and 7).

A function the appliance does not serve is answered ILLEGAL FUNCTION (01); a served function
whose PDU has the wrong length for its counts, or a count out of range, ILLEGAL DATA VALUE (03).
Function codes 0x80-0xFF are exception responses, never requests: ILLEGAL FUNCTION.
"""

from __future__ import annotations

import struct

ILLEGAL_FUNCTION = 0x01
ILLEGAL_VALUE = 0x03
# function code -> what it is; the servers answer these and refuse every other code
SERVED_FUNCTIONS = {3: "read holding registers", 4: "read input registers",
                    6: "write single register", 16: "write multiple registers",
                    23: "read/write multiple registers", 43: "encapsulated interface (device id)"}
# functions that write: refused ones count in commands_rejected
WRITE_FUNCTIONS = frozenset({5, 6, 15, 16, 21, 22, 23})
MAX_READ = 125  # registers per read (FC3, FC4, FC23 read part)
MAX_WRITE = 123  # registers per FC16 write
MAX_RW_WRITE = 121  # registers per FC23 write


def _registers(pdu: bytes, at: int, count_at: int, limit: int) -> str:
    """PDU check of a write with a register count at ``count_at`` and a byte count at ``at``."""
    if len(pdu) < at + 1:
        return f"{len(pdu)} bytes, shorter than the function's header"
    count = int.from_bytes(pdu[count_at:count_at + 2], "big")
    size = pdu[at]
    if not 1 <= count <= limit:
        return f"write count {count} (allowed 1..{limit})"
    if size != 2 * count:
        return f"byte count {size} for {count} registers"
    if len(pdu) != at + 1 + size:
        return f"{len(pdu)} bytes where the counts say {at + 1 + size}"
    return ""


def _read(pdu: bytes) -> str:
    if len(pdu) != 5:
        return f"{len(pdu)} bytes (a read request has 5)"
    count = struct.unpack(">H", pdu[3:5])[0]
    return "" if 1 <= count <= MAX_READ else f"count {count} (allowed 1..{MAX_READ})"


def _read_write(pdu: bytes) -> str:
    if len(pdu) < 10:
        return f"{len(pdu)} bytes, shorter than the function's header"
    count = struct.unpack(">H", pdu[3:5])[0]
    if not 1 <= count <= MAX_READ:
        return f"read count {count} (allowed 1..{MAX_READ})"
    return _registers(pdu, 9, 7, MAX_RW_WRITE)


def _problem(pdu: bytes) -> str:
    """What is wrong with the PDU of a served function ("" when nothing)."""
    function = pdu[0]
    if function in (3, 4):
        return _read(pdu)
    if function == 6:
        return "" if len(pdu) == 5 else f"{len(pdu)} bytes (a single write has 5)"
    if function == 16:
        return _registers(pdu, 5, 3, MAX_WRITE)
    if function == 23:
        return _read_write(pdu)
    if function == 43:
        return "" if len(pdu) == 4 else f"{len(pdu)} bytes (read device identification has 4)"
    return ""


def check_request(pdu: bytes) -> tuple[int, str]:
    """(exception code, why) for a request PDU the server must refuse, or (0, "")."""
    if not pdu:
        return ILLEGAL_FUNCTION, "empty PDU"
    function = pdu[0]
    if function >= 0x80:
        return ILLEGAL_FUNCTION, f"function {function:#04x} is an exception code, not a request"
    if function not in SERVED_FUNCTIONS:
        return ILLEGAL_FUNCTION, f"function {function} is not served"
    if function == 43 and (len(pdu) < 2 or pdu[1] != 0x0E):
        return ILLEGAL_FUNCTION, "function 43: only MEI type 14 (read device identification)"
    problem = _problem(pdu)
    return (ILLEGAL_VALUE, f"function {function}: {problem}") if problem else (0, "")


def exception_frame(transaction: int, unit: int, function: int, code: int) -> bytes:
    """A Modbus TCP exception reply: MBAP header, function | 0x80, exception code."""
    return struct.pack(">HHHBBB", transaction, 0, 3, unit, (function | 0x80) & 0xFF, code)

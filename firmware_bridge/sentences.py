"""``[outputs.serial]``: NMEA-0183-style ASCII sentences on a serial line, for kiosks and loggers.

One sentence type per estimator type, ``$FS<ID>,<fields>*<hh>\\r\\n``; ``hh`` is the XOR of every
byte between ``$`` and ``*`` as two upper-case hex digits (as in NMEA 0183). The grammar is
built from the estimators' declared outputs (``grammar``) and printed by ``fieldsense
sentences``. A writer thread sends the latest results at ``rate_hz`` with absolute deadlines;
the loop's ``publish`` only swaps a reference. A port that fails is reopened with backoff.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from functools import reduce
from typing import Any

import serial

from appliance.errors import ConfigError
from appliance.estimator import OutputSpec, Result, Status
from appliance.outputs.base import ApplianceInfo, Output
from appliance.outputs.state import state_for
from appliance.snapshot import Snapshot
from firmware_bridge.config import SerialConfig
from firmware_bridge.ptyline import PtyLine

__all__ = ["SerialConfig", "SerialOutput", "checksum", "grammar", "sentence"]

log = logging.getLogger("fieldsense.serial")

# estimator type -> sentence id (three capitals). Later estimator types add one line each;
# types not listed use the first three letters of their name.
SENTENCE_IDS: dict[str, str] = {
    "scene_stats": "SCN",
    "illumination": "ILL",
    "shadow": "SHD",
    "eye": "EYE",
    "egomotion": "EGO",
    "gesture": "GES",
}
HEADER_FIELDS = (
    ("instance", "", "estimator instance name from the config"),
    ("status", "", "NO_DATA, VALID, STALE, ERROR, CALIBRATING, DISABLED or NOT_VISIBLE"),
    ("quality", "", "0.000..1.000"),
    ("data_time", "hhmmss.sss", "UTC time of the data used (empty: none yet)"),
    ("sequence", "", "appliance heartbeat of the tick that published the result"),
)
SYSTEM_FIELDS = (
    ("heartbeat", "", "loop ticks executed, wraps at 65536"),
    ("state", "", "STARTING, RUNNING, DEGRADED or STOPPING"),
    ("time", "hhmmss.sss", "appliance clock, UTC"),
    ("date", "ddmmyy", "appliance clock, UTC"),
    ("uptime", "s", "seconds since the loop started"),
    ("loop_rate", "Hz", "measured loop rate"),
    ("worst_tick", "ms", "longest recent tick"),
    ("overruns", "", "ticks that overran"),
    ("estimator_errors", "", "estimator steps that raised"),
)
PTY = "pty"  # the port value that makes a pseudo-terminal
DISABLED = Result({}, Status.DISABLED, 0.0, None, "disabled")
FORBIDDEN = str.maketrans({c: "_" for c in ",*$\r\n!"})


def checksum(body: str) -> str:
    """NMEA checksum of ``body`` (the text between ``$`` and ``*``)."""
    return f"{reduce(lambda acc, byte: acc ^ byte, body.encode('ascii'), 0):02X}"


def sentence(talker_id: str, fields: Sequence[str]) -> bytes:
    body = "FS" + talker_id + "," + ",".join(fields)
    return f"${body}*{checksum(body)}\r\n".encode("ascii")


def parse_sentence(line: bytes) -> tuple[str, list[str]]:
    """``$FS<ID>,f1,f2*hh\\r\\n`` -> (ID, fields): what a receiver of the line does (the tests
    read the line back with it). Raises ValueError naming what is wrong: framing, characters
    outside printable ASCII, or the checksum."""
    text = line.removesuffix(b"\r\n")
    if not text.startswith(b"$FS") or b"*" not in text:
        raise ValueError("not a $FS sentence (no '$FS' start or no '*' before the checksum)")
    body, _, given = text[1:].rpartition(b"*")
    if any(not 0x20 <= byte < 0x7F for byte in body) or b"$" in body or b"*" in body:
        raise ValueError("characters outside printable ASCII or a second '$'/'*' in the body")
    decoded = body.decode("ascii")
    if given.decode("ascii", "replace").upper() != checksum(decoded) or len(given) != 2:
        raise ValueError(f"checksum {given!r} does not match {checksum(decoded)}")
    ident, _, rest = decoded[2:].partition(",")
    return ident, rest.split(",")


def sentence_id(type_name: str) -> str:
    if type_name in SENTENCE_IDS:
        return SENTENCE_IDS[type_name]
    letters = "".join(c for c in type_name.upper() if c.isalpha())
    ident = (letters + "XXX")[:3]
    return "XXX" if ident == "SYS" else ident


@dataclass(frozen=True, slots=True)
class SentenceType:
    ident: str
    type_name: str
    fields: tuple[tuple[str, str, str], ...]  # (name, unit, description)


def grammar(estimators: Mapping[str, tuple[str, tuple[OutputSpec, ...]]]) -> list[SentenceType]:
    """The sentence types these estimator instances (name -> (type, outputs)) produce, with SYS."""
    types: dict[str, SentenceType] = {}
    for type_name, outputs in estimators.values():
        if type_name in types:
            continue
        values = tuple((o.name, o.unit, o.description + ("" if o.dtype == "float32" else
                                                         f" ({o.dtype})")) for o in outputs)
        types[type_name] = SentenceType(sentence_id(type_name), type_name, HEADER_FIELDS + values)
    return [SentenceType("SYS", "system", SYSTEM_FIELDS), *types.values()]


def _time(epoch: float | None) -> str:
    if epoch is None:
        return ""
    moment = datetime.fromtimestamp(epoch, UTC)
    return moment.strftime("%H%M%S.") + f"{moment.microsecond // 1000:03d}"


def _value(value: float | int | None, spec: OutputSpec) -> str:
    if value is None:
        return ""
    if spec.dtype == "float32":
        return f"{float(value):.4f}"
    return str(int(value))


def estimator_sentence(name: str, type_name: str, outputs: Sequence[OutputSpec],
                       result: Result | None, sequence: int) -> bytes:
    fields = [name.translate(FORBIDDEN)]
    if result is None:
        fields += ["NO_DATA", "0.000", "", str(sequence)] + [""] * len(outputs)
    else:
        fields += [result.status.name, f"{min(max(result.quality, 0.0), 1.0):.3f}",
                   _time(result.data_time), str(sequence)]
        fields += [_value(result.values.get(spec.name), spec) for spec in outputs]
    return sentence(sentence_id(type_name), fields)


def system_sentence(snapshot: Snapshot) -> bytes:
    system = snapshot.system
    moment = datetime.fromtimestamp(snapshot.wall, UTC)
    fields = [str(system.ticks_run & 0xFFFF), system.state.name, _time(snapshot.wall),
              moment.strftime("%d%m%y"), str(int(system.uptime_s)), f"{system.rate_hz:.2f}",
              f"{system.worst_tick_ms:.2f}", str(system.overruns), str(system.estimator_errors)]
    return sentence("SYS", fields)


class SerialOutput(Output):
    """Writes the sentences of the latest snapshot ``rate_hz`` times a second."""

    def __init__(self, config: SerialConfig, info: ApplianceInfo) -> None:
        super().__init__(config, info)
        unknown = sorted(set(config.estimators) - set(info.estimators))
        if unknown:
            raise ConfigError(f"outputs.serial.estimators: no estimator {', '.join(unknown)}; "
                              f"estimators: {', '.join(info.estimators) or 'none'}")
        self.names = list(config.estimators) or list(info.estimators)
        self.state, self._owns_state = state_for(info)
        self._current: tuple[Snapshot, Mapping[str, int]] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.sent = 0
        self.dropped = 0
        self.pty_path = ""  # the reader's end when port = "pty"
        self._pty: PtyLine | None = None

    def start(self) -> None:
        if self.config.port == PTY:
            self._open_pty()  # here, so a bad link is an error at start and the path is known
        self._thread = threading.Thread(target=self._run, name="serial-sentences", daemon=True)
        self._thread.start()

    def publish(self, snapshot: Snapshot) -> None:
        if self._owns_state:
            self.state.publish(snapshot)
        self._current = (snapshot, self.state.state.sequences)

    def close(self) -> None:
        if self._thread is None:
            return
        self._stop.set()
        self._thread.join(timeout=10.0)
        self._thread = None

    def lines(self, snapshot: Snapshot, sequences: Mapping[str, int]) -> bytes:
        """All sentences for one period, SYS first."""
        out = [system_sentence(snapshot)] if self.config.system else []
        off = {e.name for e in snapshot.system.estimators if not e.enabled}
        for name in self.names:
            type_name, outputs = self.info.estimators[name]
            result = snapshot.latest.get(name) or (DISABLED if name in off else None)
            out.append(estimator_sentence(name, type_name, outputs, result, sequences.get(name, 0)))
        return b"".join(out)

    def _run(self) -> None:
        port: Any = None
        backoff = 0.5
        period = 1.0 / self.config.rate_hz
        due = time.monotonic()
        try:
            while not self._stop.is_set():
                if port is None:
                    port = self._open()
                    if port is None:
                        self._stop.wait(backoff)
                        backoff = min(backoff * 2, 30.0)
                        continue
                    backoff = 0.5
                current = self._current
                if current is not None and not self._write(port, self.lines(*current)):
                    port.close()
                    port = None
                    continue
                due += period
                now = time.monotonic()
                if due < now:
                    due = now
                self._stop.wait(due - now)
        finally:
            if port is not None:
                port.close()

    def _open(self) -> Any:
        if self.config.port == PTY:
            return self._pty if self._pty and self._pty.master >= 0 else self._open_pty()
        try:
            return serial.Serial(self.config.port, self.config.baud, write_timeout=1.0)
        except (serial.SerialException, OSError) as exc:
            log.error("serial sentences: cannot open %s: %s; retrying", self.config.port, exc)
            return None

    def _open_pty(self) -> PtyLine:
        self._pty = PtyLine(self.config.link)
        self.pty_path = self._pty.path
        log.info("serial sentences on pseudo-terminal %s%s", self.pty_path,
                 f" (linked at {self.config.link})" if self.config.link else "")
        return self._pty

    def _write(self, port: Any, data: bytes) -> bool:
        try:
            port.write(data)
            self.sent += data.count(b"\n")
            return True
        except serial.SerialTimeoutException:
            self.dropped += data.count(b"\n")
            if self.dropped <= 3 or self.dropped % 100 == 0:
                log.warning("serial sentences: %s too slow or not read; dropped %d so far",
                            self.config.port, self.dropped)
            return True
        except (serial.SerialException, OSError) as exc:
            log.error("serial sentences: write to %s failed: %s; reopening", self.config.port, exc)
            return False

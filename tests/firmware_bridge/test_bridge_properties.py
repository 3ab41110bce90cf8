"""Property tests (hypothesis) of the parsers that meet outside bytes: the Modbus gate (frame
cutting, request checks, admission and rates, and the running server with pipelined streams),
the sentence parser and the config loader. No exception escapes them; state stays consistent."""

from __future__ import annotations

import itertools
import json
import socket
import struct

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymodbus.pdu import DecodePDU

from appliance import config as config_module
from appliance.errors import ConfigError
from firmware_bridge.gate import MAX_LENGTH, FrameCheck, Gate
from firmware_bridge.requests import check_request
from firmware_bridge.sentences import parse_sentence, sentence
from tests.firmware_bridge.conftest import output, running, wait_for

FAST = settings(max_examples=300, deadline=None, derandomize=True, database=None)

pdus = st.binary(min_size=1, max_size=MAX_LENGTH - 1)
frames = st.tuples(st.integers(0, 65535), st.integers(0, 255), pdus)


def mbap(tid: int, unit: int, pdu: bytes) -> bytes:
    return struct.pack(">HHHB", tid, 0, len(pdu) + 1, unit) + pdu


def pieces(stream: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(stream) + 1) for c in cuts} | {0, len(stream)})
    return [stream[a:b] for a, b in itertools.pairwise(points)]


@FAST
@given(st.lists(frames, max_size=20), st.lists(st.integers(0, 10_000), max_size=30))
def test_frames_survive_any_segmentation(sent, cuts):
    check, got = FrameCheck(), []
    for piece in pieces(b"".join(mbap(*f) for f in sent), cuts):
        cut, problem = check.feed(piece)
        assert problem == ""
        got += cut
    assert got == sent and check.partial == 0


@FAST
@given(st.binary(max_size=600), st.lists(st.integers(0, 1000), max_size=10))
def test_garbage_never_raises_and_the_buffer_stays_bounded(stream, cuts):
    check = FrameCheck()
    for piece in pieces(stream, cuts):
        got, problem = check.feed(piece)
        assert all(len(pdu) <= MAX_LENGTH - 1 for _, _, pdu in got)
        if problem:
            break
        assert check.partial < 6 + MAX_LENGTH


@FAST
@given(st.one_of(pdus, st.builds(lambda f, b: bytes([f]) + b, st.sampled_from([3, 4, 6, 16, 23, 43]),
                                 st.binary(max_size=40))))
def test_a_request_that_passes_the_check_decodes(pdu):
    code, why = check_request(pdu)
    assert code in (0, 1, 3) and (code == 0) == (why == "")
    if code == 0:
        assert DecodePDU(is_server=True).decode(pdu) is not None, pdu.hex()


class Peer:
    """A connection as the gate sees it."""

    def __init__(self, stamp: float, busy: bool) -> None:
        self.last_request, self._busy, self.evicted = stamp, busy, False
        self.started, self.requests = stamp, int(busy)

    def busy(self) -> bool:
        return self._busy

    def evict(self, reason: str) -> None:
        self.evicted = True


operations = st.lists(st.tuples(st.sampled_from(["connect", "leave", "request"]),
                                st.integers(0, 5), st.booleans(), st.floats(0, 3)), max_size=60)


@FAST
@given(operations, st.integers(1, 4), st.sampled_from([0.0, 10.0]), st.sampled_from([0.0, 30.0]))
def test_gate_state_stays_consistent(ops, limit, rate, total):
    gate = Gate("test", ("127.0.0.0/30",), limit, 0.0, rate, total)
    now, peers, refusals = 0.0, [], 0
    for action, who, busy, step in ops:
        now += step
        address = f"127.0.0.{who}"
        if action == "connect":
            peer = Peer(now, busy)
            if gate.admit(peer, (address, 1), now):
                peers.append(peer)
            else:
                refusals += 1
        elif action == "leave" and peers:
            gate.release(peers.pop(who % len(peers)))
        elif action == "request":
            assert gate.delay(address, now) >= 0.0
        peers = [p for p in peers if not p.evicted]
        assert gate.active == len(peers) <= limit
        assert set(gate.buckets) <= set(gate.connections.values())
        assert gate.refused == refusals


def served(port: int, stream: list[bytes]) -> list[int]:
    with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
        for piece in stream:
            sock.sendall(piece)
        sock.shutdown(socket.SHUT_WR)  # the server answers everything, then closes
        data = b""
        while chunk := sock.recv(65536):
            data += chunk
    tids = []
    while data:
        size = 6 + struct.unpack(">H", data[4:6])[0]
        tids.append(struct.unpack(">H", data[:2])[0])
        data = data[size:]
    return tids


requests = st.tuples(st.sampled_from([1, 1, 1, 0, 7]), st.one_of(
    st.builds(lambda f, a, c: struct.pack(">BHH", f, a, c), st.sampled_from([3, 4]),
              st.integers(0, 120), st.integers(0, 130)),
    st.binary(min_size=1, max_size=20)))


def test_the_server_answers_every_pipelined_request_once_in_order():
    text = "[outputs.modbus_tcp]\nport = 0\nmax_requests_per_s = 0\nmax_total_requests_per_s = 0\n"
    with running(text) as appliance:
        server = output(appliance, "ModbusTcpOutput")
        port = wait_for(lambda: server.address, what="listening")[1]

        @settings(max_examples=60, deadline=None, derandomize=True, database=None,
                  suppress_health_check=[HealthCheck.too_slow])
        @given(st.lists(requests, min_size=1, max_size=40), st.lists(st.integers(0, 5000), max_size=8))
        def check(sent, cuts):
            stream = b"".join(mbap(tid, unit, pdu) for tid, (unit, pdu) in enumerate(sent, 1))
            assert served(port, pieces(stream, cuts)) == list(range(1, len(sent) + 1))

        check()
        wait_for(lambda: server.gate.active == 0, what="the connections to close")


fields = st.lists(st.text(st.characters(min_codepoint=0x20, max_codepoint=0x7E,
                                        blacklist_characters=",*$"), max_size=12), max_size=8)


@FAST
@given(st.text("ABCDEFGHIJKLMNOPQRSTUVWXYZ", min_size=3, max_size=3), fields)
def test_sentences_round_trip(ident, values):
    assert parse_sentence(sentence(ident, values)) == (ident, values or [""])


@FAST
@given(st.binary(max_size=120))
def test_any_line_parses_or_raises_value_error(line):
    try:
        ident, values = parse_sentence(line)
    except ValueError:
        return
    assert isinstance(ident, str) and all(isinstance(v, str) for v in values)


scalars = st.one_of(st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                    st.text(st.characters(min_codepoint=0x20, max_codepoint=0x7E), max_size=20),
                    st.sampled_from(["sim://testcard?seed=1", "sim://outdoor", "cam", "scene_stats",
                                     "file:///nowhere/*.png?fps=5", "127.0.0.1/32", "pty"]))
values = st.one_of(scalars, st.lists(scalars, max_size=4))
keys = st.sampled_from(["name", "latitude", "rate_hz", "url", "camera", "type", "port", "bind",
                        "enabled", "allowed_clients", "block_bases", "estimators", "cert",
                        "retry_initial_s", "max_connections", "word_order", "path", "x"])
tables = st.dictionaries(keys, values, max_size=6)
sections = st.sampled_from(["site", "loop", "devices.cam", "devices.b", "estimators.scene_stats",
                            "estimators.e", "outputs.modbus", "outputs.modbus_tcp",
                            "outputs.modbus_tls", "outputs.serial", "outputs.jsonl", "other"])


def toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return {"nan": "nan", "inf": "inf", "-inf": "-inf"}.get(repr(value), repr(value))
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return json.dumps(value) if isinstance(value, str) else str(value)


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(st.dictionaries(sections, tables, max_size=8))
def test_the_config_loader_raises_only_config_errors(document):
    text = "".join(f"[{name}]\n" + "".join(f"{k} = {toml_value(v)}\n" for k, v in table.items())
                   for name, table in document.items())
    try:
        config = config_module.loads(text, source="fuzz")
    except ConfigError as exc:
        assert exc.problems and all(isinstance(p, str) and p for p in exc.problems)
        return
    assert config_module.describe_config(config)


def test_an_address_hogging_slots_gives_one_up_to_a_newcomer_from_elsewhere():
    gate = Gate("test", (), 3, 0.0)
    flood = [Peer(0.0, False) for _ in range(2)]
    honest = Peer(0.0, False)  # handshaking: no request yet, not at work
    assert gate.admit(flood[0], ("10.0.0.9", 1), 0.0) and gate.admit(honest, ("10.0.0.1", 1), 0.0)
    assert gate.admit(flood[1], ("10.0.0.9", 1), 0.0)
    newcomer = Peer(0.1, False)
    assert gate.admit(newcomer, ("10.0.0.2", 1), 0.1)  # young, yet the hog gives a slot up
    assert flood[0].evicted and not honest.evicted
    honest.requests = newcomer.requests = 1  # their handshakes done
    assert gate.admit(Peer(0.5, False), ("10.0.0.9", 1), 0.5)  # silent ones go first
    assert flood[1].evicted and not honest.evicted and not newcomer.evicted

"""The sentence line read back through a pseudo-terminal and parsed here, checksums verified."""

from __future__ import annotations

import re
import time
from functools import reduce
from pathlib import Path

from appliance.estimator import Status
from simulator.pty import PtyPort
from tests.firmware_bridge.conftest import running

SENTENCE = re.compile(rb"^\$(FS[A-Z]{3}),([^*$]*)\*([0-9A-F]{2})\r\n$")


def parse(line: bytes) -> tuple[str, list[str]]:
    """One sentence -> (talker+type, fields); raises on a bad frame or checksum."""
    match = SENTENCE.match(line)
    assert match, line
    body = match.group(1) + b"," + match.group(2)
    assert reduce(lambda a, b: a ^ b, body, 0) == int(match.group(3), 16), line
    return match.group(1).decode(), match.group(2).decode().split(",")


def collect(port: PtyPort, count: int, timeout: float = 20.0) -> list[bytes]:
    buffer, lines = b"", []
    deadline = time.monotonic() + timeout
    while len(lines) < count and time.monotonic() < deadline:
        buffer += port.read(4096, timeout=0.2)
        while b"\n" in buffer:
            line, buffer = buffer.split(b"\n", 1)
            lines.append(line + b"\n")
    assert len(lines) >= count, f"only {len(lines)} sentences"
    return lines


def test_sentences_read_back_through_a_pty():
    with PtyPort() as port:
        text = f'[outputs.serial]\nport = "{port.path}"\nbaud = 115200\nrate_hz = 10.0\n'
        with running(text):
            lines = collect(port, 24)
    parsed = [parse(line) for line in lines[2:]]  # the first may be cut by the pty opening
    system = [fields for kind, fields in parsed if kind == "FSSYS"]
    scene = [fields for kind, fields in parsed if kind == "FSSCN"]
    assert len(system) >= 5 and len(scene) >= 5
    heartbeats = [int(f[0]) for f in system]
    assert heartbeats == sorted(heartbeats) and heartbeats[-1] > heartbeats[0]
    assert all(len(f) == 9 and f[1] in ("RUNNING", "DEGRADED", "STARTING") for f in system)
    valid = [f for f in scene if f[1] == Status.VALID.name]
    assert valid and all(len(f) == 10 and f[0] == "scene_stats" for f in valid)
    assert all(0 < float(v) < 255 for f in valid for v in f[5:8])
    assert re.fullmatch(r"\d{6}\.\d{3}", valid[-1][3])
    assert len({tuple(f[5:8]) for f in valid}) > 1  # the scene changes


def test_checksum_matches_nmea():
    from firmware_bridge.sentences import checksum, sentence

    # a sentence from the NMEA 0183 examples: $GPGLL,5300.97914,N,00259.98174,E,125926,A*28
    assert checksum("GPGLL,5300.97914,N,00259.98174,E,125926,A") == "28"
    assert parse(sentence("ABC", ["1", "", "x"]))[1] == ["1", "", "x"]


def test_docs_serial_md_shows_the_current_grammar(capsys):
    import argparse
    from pathlib import Path

    from appliance.commands import sentences

    sentences.main(argparse.Namespace(config=None, format="text"))
    printed = capsys.readouterr().out
    docs = (Path(__file__).resolve().parents[2] / "docs" / "serial.md").read_text()
    assert printed in docs, "docs/serial.md is stale: paste `fieldsense sentences` into it"
    for line in re.findall(r"^    (\$FS.*)$", docs, re.MULTILINE):  # the examples' checksums
        parse(line.encode() + b"\r\n")


def test_pty_port_serves_sentences_at_its_link(tmp_path):
    import serial

    link = tmp_path / "sentences"
    with running(f'[outputs.serial]\nport = "pty"\nlink = "{link}"\nrate_hz = 20.0\n') as app:
        output = next(o for o in app.outputs if type(o).__name__ == "SerialOutput")
        assert link.resolve() == Path(output.pty_path)
        time.sleep(0.5)  # unread sentences pile up and are discarded, never block the writer
        with serial.Serial(str(link), 9600, timeout=0.2) as reader:
            reader.reset_input_buffer()
            buffer = b""
            deadline = time.monotonic() + 20.0
            while buffer.count(b"\n") < 6 and time.monotonic() < deadline:
                buffer += reader.read(4096)
    assert not link.exists()  # removed with the output
    lines = [line + b"\n" for line in buffer.split(b"\n")[1:-1]]  # the first may be cut
    assert len(lines) >= 4
    assert {parse(line)[0] for line in lines} >= {"FSSYS", "FSSCN"}

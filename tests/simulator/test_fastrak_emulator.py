"""The FASTRAK emulator: its command answers over a real pty (pyserial), and the framer on the
emulator's own byte stream with its garbage and dropped-byte faults (hypothesis); the
``simulate tracker`` command stopped by SIGTERM."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import serial
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.fastrak_protocol import OutputList, RecordFramer
from simulator.fastrak import FastrakEmulator
from simulator.tracker import performer_source


def _ask(port: serial.Serial, command: bytes, size: int) -> bytes:
    port.write(command)
    data, deadline = b"", time.monotonic() + 2.0
    while len(data) < size and time.monotonic() < deadline:
        data += port.read(size - len(data))
    return data


def test_commands_over_the_pty():
    with FastrakEmulator(stations_present=(1, 2, 3)) as emulator, \
            serial.Serial(emulator.port.path, 115200, timeout=0.2) as port:
        status = _ask(port, b"S", 55)
        assert len(status) == 55 and status.startswith(b"21S") and status.endswith(b"\r\n")
        assert _ask(port, b"l4,1\rl1\r", 9) == b"21l1110\r\n"  # station 4 has no receiver
        assert _ask(port, b"O2,2,11,1\rO2\r", 11) == b"22O 211 1\r\n"
        assert emulator.lists[2] == OutputList((2, 11, 1))
        error = _ask(port, b"Z", 40)
        assert b"*ERROR*" in error and b"EC -99" in error
        _ask(port, b"uf", 0)
        time.sleep(0.2)
        assert (emulator.units, emulator.fmt) == ("cm", "binary")
        _ask(port, b"\x19", 0)
        time.sleep(0.2)
        assert (emulator.units, emulator.fmt, emulator.lists[2]) == ("in", "ascii", OutputList((2, 4, 1)))
        polled = _ask(port, b"P", 3 * 47)
        assert [polled[k * 47:k * 47 + 2] for k in range(3)] == [b"01", b"02", b"03"]


def test_missing_receiver_is_reported_by_the_driver(tmp_path):
    from drivers import open_device
    from drivers.base import Supervision

    with FastrakEmulator(stations_present=(1, 2), link=str(tmp_path / "tty")) as emulator, \
            open_device(f"fastrak://{emulator.path}?stations=1,2,3",
                        supervision=Supervision(retry_initial_s=0.1)) as tracker:
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and not tracker.status().errors:
            time.sleep(0.05)
        assert "station(s) [3] did not enable" in tracker.status().last_error


@pytest.fixture(scope="module")
def emulator():
    emu = FastrakEmulator(performer_source(2, 0, cycles=1))
    yield emu
    emu.close()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**16), fmt=st.sampled_from(["ascii", "binary"]),
       faults=st.lists(st.sampled_from(["none", "garbage", "drop", "both"]), min_size=6, max_size=30))
def test_framer_on_emulator_streams_with_garbage_and_drops(emulator, seed, fmt, faults):
    emulator.fmt, emulator.units = fmt, "cm"
    emulator.lists = {s: OutputList((2, 11, 1)) for s in (1, 2, 3, 4)}
    emulator.rng = np.random.default_rng(seed)
    emulator.drop_probability = 0.05
    state = {"garbage": False, "drop": False}
    emulator.active = lambda kind: state.get(kind, False)  # faults per cycle, not by the clock
    stream, clean, truth = b"", [], []
    for k, fault in enumerate(faults):
        t = k / 30.0
        state.update(garbage=fault in ("garbage", "both"), drop=fault in ("drop", "both"))
        stream += emulator._cycle_bytes(t)
        state.update(garbage=False, drop=False)
        lists = {s: emulator.lists[s] for s in (1, 2, 3, 4)}
        expected = RecordFramer(lists, fmt).feed(emulator._cycle_bytes(t), 0)
        truth += [(k, r) for r in expected]
        clean += [fault in ("none", "garbage")] * len(expected)
    framer = RecordFramer({s: emulator.lists[s] for s in (1, 2, 3, 4)}, fmt)
    out = framer.feed(stream[: len(stream) // 2], 1.0) + framer.feed(stream[len(stream) // 2:], 2.0)
    found = set()
    for record in out:
        match = [i for i, (_, r) in enumerate(truth)
                 if r.station == record.station and r.position == record.position
                 and r.quaternion == record.quaternion]
        assert match, f"framer invented {record}"
        found.update(match)
    assert {i for i, ok in enumerate(clean) if ok} <= found


def test_simulate_tracker_stops_on_sigterm_with_its_link_removed(tmp_path):
    link = tmp_path / "fastrak"
    process = subprocess.Popen([sys.executable, "-m", "appliance.cli", "simulate", "tracker", "--pty",
                                "--link", str(link)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    assert process.stdout is not None
    first = process.stdout.readline()  # printed once the emulator serves the port
    assert "FASTRAK emulator on" in first and link.is_symlink()
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 0, err[-2000:]
    assert "Traceback" not in err
    assert not link.exists() and not link.is_symlink()

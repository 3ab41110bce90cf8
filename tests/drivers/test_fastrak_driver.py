"""The real FASTRAK driver (pyserial) against the emulator on a pty: start-up, both formats,
injected garbage and drops, a pulled cable and the reconnection."""

from __future__ import annotations

import time

import numpy as np
import pytest

from appliance.errors import DeviceUrlError
from drivers import open_device
from drivers.base import DeviceState, Supervision
from simulator.fastrak import FastrakEmulator, still_source

FAST = Supervision(stall_timeout_s=1.0, reconnect_after_s=3.0, retry_initial_s=0.1, retry_max_s=0.4)


def _collect(tracker, seconds: float) -> list:
    records, deadline = [], time.monotonic() + seconds
    while time.monotonic() < deadline:
        tracker.read(timeout=0.2, after=-1)
        batch = tracker.sample_for("test")
        if batch is not None:
            records += batch.records
        time.sleep(0.05)
    return records


def _wait_for(predicate, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


@pytest.fixture
def emulator(tmp_path):
    emu = FastrakEmulator(still_source, link=str(tmp_path / "ttyFASTRAK")).start()
    yield emu
    emu.close()


@pytest.mark.parametrize("fmt, units, items", [("binary", "cm", ""), ("ascii", "in", ""),
                                               ("ascii", "cm", "&items=0,2,0,0,11,1")])
def test_driver_configures_the_tracker_and_reads_every_station(emulator, fmt, units, items):
    url = f"fastrak://{emulator.path}?format={fmt}&units={units}&stations=1,2,4{items}"
    with open_device(url, supervision=FAST) as tracker:
        records = _collect(tracker, 0.8)
        assert tracker.status().state == DeviceState.OK
    assert emulator.fmt == fmt and emulator.units == units
    assert _wait_for(lambda: not emulator.continuous, 2.0)  # closing stops continuous mode
    assert {r.station for r in records} == {1, 2, 4}
    scale = 1.0 if units == "cm" else 2.54
    truth = still_source(0.0)
    for record in records:
        assert record.units == units and record.status == " "
        expected = truth[record.station].position_cm
        assert np.allclose(np.array(record.position) * scale, expected, atol=2.5)
    stamps = [r.timestamp for r in records]
    assert stamps == sorted(stamps) and abs(stamps[-1] - time.time()) < 5.0


def test_garbage_and_dropped_bytes_are_skipped_and_records_keep_coming(emulator):
    with open_device(f"fastrak://{emulator.path}", supervision=FAST) as tracker:
        _collect(tracker, 0.3)
        emulator.inject("garbage", 0.6)
        emulator.inject("drop", 0.6)
        records = _collect(tracker, 1.2)
        stats = tracker.framer.stats
    assert stats.resyncs > 0 and stats.skipped_bytes > 0
    assert len(records) > 40
    truth = still_source(0.0)
    assert all(np.allclose(r.position, truth[r.station].position_cm, atol=2.5) for r in records)


def test_pulled_cable_reconnects_and_records_resume(emulator):
    with open_device(f"fastrak://{emulator.path}", supervision=FAST) as tracker:
        assert _collect(tracker, 0.4)
        emulator.inject("disconnect", 0.6)
        assert _wait_for(lambda: tracker.status().errors > 0, 3.0)
        assert _wait_for(lambda: tracker.status().reconnects >= 1, 5.0)
        after = _collect(tracker, 0.5)
        status = tracker.status()
    assert after and status.state == DeviceState.OK
    assert "read failed" in status.last_error or "open failed" in status.last_error


def test_a_storm_of_junk_restarts_the_tracker(emulator):
    with open_device(f"fastrak://{emulator.path}", supervision=FAST) as tracker:
        assert _collect(tracker, 0.3)
        emulator.inject("stall", 0.5)
        emulator.port.write(np.random.default_rng(0).integers(0, 256, 20000, dtype=np.uint8).tobytes())
        assert _wait_for(lambda: "without a valid record" in tracker.status().last_error, 3.0)
        assert _wait_for(lambda: tracker.status().reconnects >= 1, 5.0)
        assert _collect(tracker, 0.4)


def test_stall_then_resume(emulator):
    with open_device(f"fastrak://{emulator.path}", supervision=FAST) as tracker:
        assert _collect(tracker, 0.3)
        emulator.inject("stall", 0.8)
        time.sleep(0.2)
        _collect(tracker, 0.3)
        assert _wait_for(lambda: bool(_collect(tracker, 0.2)), 3.0)


def test_nothing_on_the_port_fails_to_open_with_a_clear_error(tmp_path):
    silent = FastrakEmulator(still_source)  # never started: nobody answers
    try:
        with open_device(f"fastrak://{silent.port.path}", supervision=FAST) as tracker:
            assert _wait_for(lambda: tracker.status().errors > 0, 5.0)
            message = tracker.status().last_error
    finally:
        silent.close()
    assert "no '2' reply" in message and "baud" in message


def test_bad_url_options_are_named():
    with pytest.raises(DeviceUrlError, match="stations"):
        open_device("fastrak:///dev/ttyUSB0?stations=5")
    with pytest.raises(DeviceUrlError, match="baud"):
        open_device("fastrak:///dev/ttyUSB0?baud=1234")

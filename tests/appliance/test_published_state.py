"""Fault latching in the published state: starting devices, sustained overruns, the log."""

from __future__ import annotations

import logging

from pymodbus.client import ModbusTcpClient

from appliance.estimator import OutputSpec
from appliance.outputs.state import FaultBit, PublishedState, build_catalogue
from appliance.snapshot import ApplianceState, Snapshot, SystemStatus
from drivers.base import HEALTHY_STATES, DeviceState, DeviceStatus
from drivers.samples import DeviceKind
from tests.firmware_bridge.conftest import output, running, wait_for

RATE = 30.0
SPEC = OutputSpec("x", "m", "float32", 0, 10, "x")


def _snapshot(tick: int, devices: dict[str, tuple[DeviceState, int]], overruns: int = 0) -> Snapshot:
    """Tick ``tick`` at RATE; ``devices``: name -> (state, samples delivered so far)."""
    statuses = tuple(DeviceStatus(name, "sim://", DeviceKind.CAMERA, state, samples, 0, 0, "", 0.0)
                     for name, (state, samples) in devices.items())
    degraded = any(s.state not in HEALTHY_STATES for s in statuses)
    system = SystemStatus(ApplianceState.DEGRADED if degraded else ApplianceState.RUNNING, tick,
                          tick / RATE, RATE, RATE, 1.0, 1.0, 0.1, overruns, 0, 0, statuses, ())
    return Snapshot(tick, 1.7e9 + tick / RATE, system, {}, {})


def _state(devices: tuple[str, ...] = ("cam", "rig")) -> PublishedState:
    return PublishedState(build_catalogue({"est": ("illumination", (SPEC,))}, devices, {}))


def test_a_slow_start_latches_nothing_once_every_device_is_up(caplog):
    state = _state()
    caplog.set_level(logging.INFO, "fieldsense.faults")
    # the rig takes 40 s to deliver its first sample, well past the start grace (reads STALLED)
    for tick in range(int(40 * RATE)):
        rig = DeviceState.STARTING if tick < 10 * RATE else DeviceState.STALLED
        state.publish(_snapshot(tick, {"cam": (DeviceState.OK, tick + 1), "rig": (rig, 0)}))
    for tick in range(int(40 * RATE), int(45 * RATE)):
        state.publish(_snapshot(tick, {"cam": (DeviceState.OK, tick + 1),
                                       "rig": (DeviceState.OK, tick)}))
    assert state.state.faults == 0
    assert "every device is up" in caplog.text
    assert "fault latched" not in caplog.text


def test_a_device_pulled_later_latches_and_the_log_says_why(caplog):
    state = _state(("cam",))
    caplog.set_level(logging.INFO, "fieldsense.faults")
    for tick in range(60):
        state.publish(_snapshot(tick, {"cam": (DeviceState.OK, tick + 1)}))
    assert state.state.faults == 0
    for tick in range(60, 90):  # pulled: no more samples, then failed
        state.publish(_snapshot(tick, {"cam": (DeviceState.FAILED, 60)}))
    for tick in range(90, 120):  # back
        state.publish(_snapshot(tick, {"cam": (DeviceState.OK, tick)}))
    assert state.state.faults == FaultBit.DEVICE_NOT_OK | FaultBit.DEGRADED
    assert "fault latched: device not ok (cam failed)" in caplog.text
    assert "fault latched: degraded (cam failed)" in caplog.text


def test_acknowledge_is_logged_with_what_it_cleared(caplog):
    state = _state(("cam",))
    caplog.set_level(logging.INFO, "fieldsense.faults")
    state.publish(_snapshot(1, {"cam": (DeviceState.OK, 1)}))
    state.publish(_snapshot(2, {"cam": (DeviceState.STALLED, 1)}))
    state.publish(_snapshot(3, {"cam": (DeviceState.OK, 2)}))
    assert state.submit([("command.acknowledge_faults", 1)]) is None
    state.publish(_snapshot(4, {"cam": (DeviceState.OK, 3)}))
    assert state.state.faults == 0
    assert "faults acknowledged: cleared device not ok, degraded; still present: none" in caplog.text


def _run_with_overruns(every: int, seconds: float = 60.0) -> PublishedState:
    """``seconds`` of ticks at RATE with one overrun every ``every`` ticks."""
    state = _state(("cam",))
    overruns = 0
    for tick in range(int(seconds * RATE)):
        if tick and tick % every == 0:
            overruns += 1
        state.publish(_snapshot(tick, {"cam": (DeviceState.OK, tick + 1)}, overruns))
    return state


def test_isolated_overruns_do_not_latch(caplog):
    caplog.set_level(logging.INFO, "fieldsense.faults")
    # one late tick a second (3 % of the ticks) for a minute; the daemon's own rate was one a minute
    assert not _run_with_overruns(every=30).state.faults & FaultBit.OVERRUN
    assert "fault latched" not in caplog.text


def test_sustained_overruns_latch_and_say_how_many(caplog):
    caplog.set_level(logging.INFO, "fieldsense.faults")
    state = _run_with_overruns(every=10)  # 10 % of the ticks late
    assert state.state.faults & FaultBit.OVERRUN
    assert "fault latched: overrun (16 ticks late in the last 10 s, over 5% of its 300 ticks)" \
        in caplog.text


def test_a_fresh_appliance_reads_fault_flags_zero_over_modbus():
    with running("[outputs.modbus_tcp]\nport = 0\n") as appliance:
        port = wait_for(lambda: output(appliance, "ModbusTcpOutput").address, what="listening")[1]
        wait_for(lambda: all(d.status().samples > 0 for d in appliance.devices.values()),
                 what="every device up")
        executed = appliance.loop.executed
        wait_for(lambda: appliance.loop.executed > executed + 3, what="a few ticks more")
        client = ModbusTcpClient("127.0.0.1", port=port, timeout=3)
        try:
            assert client.connect()
            reply = client.read_input_registers(0, count=4, device_id=1)
            assert not reply.isError()
            version, heartbeat, _state, faults = reply.registers
            assert version == 1 and heartbeat > 0  # a published tick, not the empty image
            assert faults == 0  # system.fault_flags
        finally:
            client.close()

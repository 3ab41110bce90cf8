"""The soak machinery on short simulated runs (the long soak is run by hand, not in tests)."""

from __future__ import annotations

import json
import math
import threading

from appliance import config as config_module
from appliance.clock import SimClock
from appliance.commands.soak import report, verdict
from appliance.estimator import OutputSpec, Result, Status
from appliance.harness.soak.check import compare, decode
from appliance.harness.soak.run import soak, soak_figures
from appliance.snapshot import ApplianceState, Snapshot, SystemStatus
from firmware_bridge.encode import Encoder, Published, estimator_values
from firmware_bridge.regmap import build_map

CONFIG = """
[loop]
rate_hz = 10
[devices.cam]
url = "sim://testcard?fps=10&cycle=8"
[devices.rig]
url = "sim://testcard-stereo?fps=5"
[estimators.scene_stats]
camera = "cam"
[outputs.jsonl]
path = "{path}"
system_interval_s = 10.0
[outputs.modbus_tcp]
port = 0
"""


def test_soak_reports_growth_drift_counts_and_register_checks(tmp_path):
    path = tmp_path / "results.jsonl"
    config = config_module.loads(CONFIG.format(path=path))
    figures = soak(config, hours=120 / 3600, sample_minutes=0.5, check_s=5.0)
    assert figures["ticks"] == 1200
    assert len(figures["windows"]) >= 4
    assert figures["estimator_errors"] == 0 and figures["overruns"] == 0
    assert figures["lockstep_timeouts"] == 0
    assert figures["rss_end_mb"] > 0 and "tick_drift_pct" in figures
    registers = figures["registers"]
    assert registers["checks"] >= 20 and registers["blocks_read"] == 2 * registers["checks"]
    assert registers["mismatches"] == registers["heartbeat_errors"] == registers["map_id_changes"] == 0
    assert registers["live_torn"] == registers["read_errors"] == 0
    assert figures["devices"]["cam"]["samples"] >= 1195  # every frame delivered, in lockstep
    assert figures["devices"]["rig"]["samples"] >= 595
    assert figures["estimators"]["scene_stats"]["runs"] == 1200
    assert figures["jsonl_lines"] > 0
    figures.update(max_growth_mb=20.0, problems=verdict(figures, 20.0))
    assert figures["problems"] == []
    json.dumps(figures)
    assert any("registers:" in line for line in report(figures))


def test_register_comparison_finds_a_value_that_differs_from_the_published_one():
    outputs = (OutputSpec("level", "", "float32", 0, 1, "a level"),
               OutputSpec("count", "", "uint16", 0, 9, "a count"))
    reg_map = build_map({"thing": ("scene_stats", outputs)}, ["cam"])
    block = reg_map.block("thing")
    result = Result({"level": 0.1, "count": 7}, Status.VALID, 0.5, 1_767_225_600.25)
    wanted = estimator_values(result, 42)
    # the registers the real encoder writes for this result at sequence 42
    image = Encoder(reg_map).image(Published(_snapshot(result), {"thing": 42}))
    registers = image[block.base:block.base + block.size]
    assert compare(block, registers, wanted, reg_map.word_order) == []
    level = next(f for f in block.fields if f.key == "value:level")
    assert math.isclose(decode(registers, level, block.base, "ABCD"), 0.1, rel_tol=1e-7)
    registers[level.address - block.base + 1] ^= 1  # one bit of the float's low word
    assert [w.split(":")[0] for w in compare(block, registers, wanted, "ABCD")] == ["thing.level"]


def _snapshot(result: Result) -> Snapshot:
    system = SystemStatus(state=ApplianceState.RUNNING, ticks_run=42, uptime_s=4.2, rate_hz=10.0,
                          target_rate_hz=10.0, worst_tick_ms=1.0, p99_tick_ms=1.0, jitter_p99_ms=0.0,
                          overruns=0, skipped_ticks=0, estimator_errors=0, devices=(), estimators=())
    return Snapshot(42, 1_767_225_604.2, system, {"thing": result}, {"thing": result})


def test_the_built_in_soak_site_runs_every_device_estimator_and_output():
    figures = soak_figures(None, hours=60 / 3600, sample_minutes=0.25, check_s=10.0)
    assert set(figures["estimators"]) == {"scene_stats", "illumination", "shadow", "eye", "egomotion",
                                          "gesture"}
    assert all(e["runs"] >= 3 and e["errors"] == 0 for e in figures["estimators"].values())
    assert {d["kind"] for d in figures["devices"].values()} == {"camera", "stereo", "tracker"}
    assert all(d["samples"] > 0 for d in figures["devices"].values())
    assert {"JsonlOutput", "ModbusTcpOutput"} <= set(figures["outputs"])
    assert figures["jsonl_lines"] > 0
    registers = figures["registers"]
    assert registers["checks"] >= 5 and registers["mismatches"] == 0 and registers["live_torn"] == 0


def test_simulated_clock_wakes_a_participant_only_when_its_deadline_falls_due():
    clock = SimClock()
    clock.owner = threading.get_ident()
    woke_at = []

    def device() -> None:
        clock.join()
        try:
            clock.sleep_until(1.0)
            woke_at.append(clock.now())
            clock.sleep_until(100.0, stop)
        finally:
            clock.leave()

    stop = threading.Event()
    thread = threading.Thread(target=device)
    thread.start()
    try:
        for step in range(1, 21):  # the owner ticks every 0.1 s up to 2 s
            clock.sleep_until(step / 10)
            assert woke_at == ([] if step < 10 else [1.0])
        assert clock.handoffs == 1 and clock.lockstep_timeouts == 0
    finally:
        stop.set()
        thread.join()

"""The fault-injection suite in CI: one run of the light site on the simulated clock with every
field fault; each must be detected through the Modbus registers and the log and recovered from,
and the JSON-lines file must keep every published result as a whole line."""

from __future__ import annotations

import json

from appliance.harness.faults.suite import JSONL_NAME, FaultRun

FAULTS = {"camera disappears and returns", "tracker cable pulled", "tracker garbage on the line",
          "stereo rig stalls", "modbus client floods requests",
          "modbus client sends malformed frames", "JSON-lines disk full", "clock step (NTP)",
          "modbus client pipelines requests", "modbus client bursts 64 KiB and leaves",
          "modbus slowloris clients", "modbus idle connections hold every slot"}


def test_every_fault_is_detected_reported_and_recovered_in_one_run(tmp_path):
    run = FaultRun(workdir=tmp_path)
    records = run.run()
    by_fault = {r["fault"]: r for r in records}
    assert set(by_fault) >= FAULTS
    for name in FAULTS:
        record = by_fault[name]
        assert record["ok"], record
        assert record["detected_after_s"] is not None and record["recovered_after_s"] is not None
        assert record["detected_after_s"] <= record["recovered_after_s"]
        assert record["register_evidence"]["detected"] and record["log"]
    assert by_fault["integrity: published results kept"]["ok"], by_fault["integrity: published results kept"]

    # read the file back here too: whole lines only, every result published before each fault
    data = (tmp_path / JSONL_NAME).read_bytes()
    assert data.endswith(b"\n")
    rows = [json.loads(line) for line in data.splitlines()]
    written = {(r["tick"], r["estimator"]) for r in rows if r["type"] == "result"}
    assert len(written) == len(rows)  # nothing written twice
    for name in FAULTS:
        injected = by_fault[name]["published_before"]
        assert set(run.published[:injected]) <= written
    assert set(run.published) == written

"""``fieldsense bench fleet`` with two nodes for a second: one row with sane figures, nothing left."""

import argparse

from appliance.harness.bench import BENCHES
from appliance.harness.bench import fleet as bench


def test_bench_fleet_reports_a_row_per_size():
    assert BENCHES["fleet"] == "appliance.harness.bench.fleet"
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    args = parser.parse_args(["--nodes", "2", "--seconds", "1.5", "--interval", "0.25",
                              "--tick-hz", "8"])
    figures = bench.run(args)
    (row,) = figures["rows"]
    assert row["nodes"] == 2 and row["problem"] == ""
    assert row["ddata_heard"] > 0 and row["latency_p50_ms"] > 0
    assert row["latency_p99_ms"] >= row["latency_p50_ms"]
    assert any(line.startswith("nodes") for line in figures["report"])

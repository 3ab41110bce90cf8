"""The stall figures of ``bench appliance`` (``appliance/harness/bench/appliance.py``)."""

import gc

from appliance.harness.bench.appliance import GcPauses


class _Node:
    pass


def test_collector_pauses_are_counted_by_generation_while_attached():
    with GcPauses() as pauses:
        node = _Node()
        node.self = node
        del node
        gc.collect()
        gc.collect(0)
    gc.collect()  # after detaching: not counted
    figures = pauses.figures()
    assert figures["gen2"]["collections"] == 1 and figures["gen0"]["collections"] >= 1
    assert figures["gen2"]["total_ms"] >= figures["gen2"]["longest_ms"] > 0
    assert figures["gen2"]["longest_cpu_ms"] >= 0
    assert figures["threshold"] == gc.get_threshold()

"""Benchmarks (``fieldsense bench NAME``): figures, not tests. Each reports what it measured."""

# bench name -> module with ``add_arguments(parser)`` and ``run(args) -> dict``
BENCHES: dict[str, str] = {
    "bridge": "appliance.harness.bench.bridge",
    "loop": "appliance.harness.bench.loop",
    "gesture": "appliance.harness.bench.gesture",
    "egomotion": "appliance.harness.bench.egomotion",
    "illumination": "appliance.harness.bench.illumination",
    "eye": "appliance.harness.bench.eye",
    "shadow": "appliance.harness.bench.shadow",
    "faults": "appliance.harness.bench.faults",
    "appliance": "appliance.harness.bench.appliance",
    "fleet": "appliance.harness.bench.fleet",
}

"""Benchmarks (``fieldsense bench NAME``): figures, not tests. Each reports what it measured."""

# bench name -> module with ``add_arguments(parser)`` and ``run(args) -> dict``
BENCHES: dict[str, str] = {
    "bridge": "appliance.bench.bridge",
    "loop": "appliance.bench.loop",
    "gesture": "appliance.bench.gesture",
    "egomotion": "appliance.bench.egomotion",
    "illumination": "appliance.bench.illumination",
    "eye": "appliance.bench.eye",
    "shadow": "appliance.bench.shadow",
    "faults": "appliance.bench.faults",
    "appliance": "appliance.bench.appliance",
}

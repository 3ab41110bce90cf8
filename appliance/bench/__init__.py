"""Benchmarks (``fieldsense bench NAME``): figures, not tests. Each reports what it measured."""

# bench name -> module with ``add_arguments(parser)`` and ``run(args) -> dict``
BENCHES: dict[str, str] = {
    "loop": "appliance.bench.loop",
    "shadow": "appliance.bench.shadow",
}

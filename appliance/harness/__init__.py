"""Verification tools apart from the runtime: benchmarks, the fault suite, the soak.

The runtime (daemon, loop, workers, estimators, outputs, bridge) never imports this package.
"""

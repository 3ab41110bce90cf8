"""Loop figures: ticks per second sustained with ``scene_stats`` on a simulated camera, the
loop's own overhead per tick (tick time minus estimator time), and jitter at 30 Hz."""

from __future__ import annotations

import argparse
import os
import statistics
import time
from typing import Any

import numpy as np

from appliance import config as config_module
from appliance.clock import RealClock
from appliance.daemon import Appliance

CONFIG = """
[site]
name = "bench"
[loop]
rate_hz = {rate}
[devices.cam]
url = "sim://testcard?seed=1&fps=30"
[estimators.scene_stats]
camera = "cam"
"""


class FreeRunClock(RealClock):
    """The real clock with sleeping removed: the loop ticks as fast as it can."""

    def sleep_until(self, deadline: float, stop: Any = None) -> None:
        return None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=5.0, help="length of each run (s)")


def _free_run(seconds: float) -> dict[str, float]:
    config = config_module.loads(CONFIG.format(rate=1000), source="bench")
    with Appliance(config, clock=FreeRunClock()) as appliance:
        appliance.devices["cam"].read(timeout=10.0)
        loop = appliance.loop
        overhead, ticks = [], []
        runner = loop.runners[0]
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            runs = runner.runs
            t0 = time.perf_counter()
            loop.tick(t0)
            tick = time.perf_counter() - t0
            loop.slot += 1
            estimator = runner.latencies[-1] if runner.runs > runs else 0.0
            ticks.append(tick)
            overhead.append(tick - estimator)
        cpu0, wall0 = time.process_time(), time.perf_counter()
        executed0 = loop.executed
        loop.run(duration=seconds)
        wall = time.perf_counter() - wall0
        rate = (loop.executed - executed0) / wall
        cpu = (time.process_time() - cpu0) / wall
    us = np.array(overhead) * 1e6
    return {
        "ticks_per_s": rate,
        "cpu_cores": cpu,
        "tick_median_us": statistics.median(ticks) * 1e6,
        "overhead_median_us": float(np.median(us)),
        "overhead_p99_us": float(np.percentile(us, 99)),
        "estimator_fresh_frame_us": _estimator_cost(appliance) * 1e6,
    }


def _estimator_cost(appliance: Appliance, repeats: int = 200) -> float:
    """Median seconds scene_stats takes on a fresh 640x480 frame (free-run ticks mostly see none)."""
    from dataclasses import replace

    runner = appliance.loop.runners[0]
    frame = appliance.devices["cam"].read(timeout=10.0)
    times = []
    for i in range(repeats):
        fresh = replace(frame, sequence=frame.sequence + 1000 + i)
        t0 = time.perf_counter()
        runner.estimator.step({"camera": fresh}, float(i))
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _at_rate(seconds: float, rate: float) -> dict[str, float]:
    config = config_module.loads(CONFIG.format(rate=rate), source="bench")
    with Appliance(config) as appliance:
        appliance.devices["cam"].read(timeout=10.0)
        cpu0, wall0 = time.process_time(), time.perf_counter()
        appliance.run(duration=seconds)
        cpu = (time.process_time() - cpu0) / (time.perf_counter() - wall0)
        system = appliance.loop.system_status()
        jit = np.array(appliance.loop.jitters) * 1e3
    return {"rate_hz": system.rate_hz, "p99_tick_ms": system.p99_tick_ms,
            "jitter_median_ms": float(np.median(jit)), "jitter_p99_ms": float(np.percentile(jit, 99)),
            "overruns": system.overruns, "cpu_cores": cpu}


def run(args: argparse.Namespace) -> dict[str, Any]:
    free = _free_run(args.seconds)
    paced = _at_rate(args.seconds, 30.0)
    report = [
        f"machine: {os.cpu_count()} cores; runs of {args.seconds:g} s each",
        f"free-running loop, scene_stats on sim://testcard 640x480: "
        f"{free['ticks_per_s']:.0f} ticks/s ({free['cpu_cores']:.2f} cores busy)",
        f"per tick: median {free['tick_median_us']:.0f} us, of which loop overhead "
        f"median {free['overhead_median_us']:.0f} us, p99 {free['overhead_p99_us']:.0f} us "
        f"(scene_stats runs only on fresh frames, 30/s: {free['estimator_fresh_frame_us']:.0f} us each)",
        f"at 30 Hz: measured {paced['rate_hz']:.2f} Hz, p99 tick {paced['p99_tick_ms']:.2f} ms, "
        f"jitter median {paced['jitter_median_ms']:.3f} ms p99 {paced['jitter_p99_ms']:.3f} ms, "
        f"overruns {paced['overruns']}, {paced['cpu_cores']:.2f} cores busy",
    ]
    return {"free_run": free, "at_30hz": paced, "report": report}

"""The site's CPU budget: CPU per step of each estimator and per frame of each simulated device,
and the cores each needs at its declared rate (``fieldsense bench budget``).

CPU time (user + system of the whole process, so OpenCV's own threads count) is what the
machine's load hardly changes, unlike the wall-clock figures of ``bench appliance``:

- **devices**: each ``sim://`` camera or stereo rig of the config renders ``--frames`` frames at
  its own rate, one device at a time; CPU ms per frame times its frame rate is its share.
- **estimators**: the site runs on the simulated clock (every device in lockstep, so every frame
  falls due and every estimator runs at its declared rate) with every estimator inline, for
  ``--seconds`` simulated seconds after ``--warmup``; the process's CPU time around each step is
  that step's CPU. In lockstep the device readers are asleep while the tick runs, so it is the
  estimator's alone. Worker processes add the transfer of the inputs (pickled frames), which is
  not counted here.

The total is the sum of the shares: a lower bound of what ``bench appliance`` measures (it adds
the loop, the outputs, the tracker's emulator and driver and the worker transfers).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from appliance import config as config_module
from appliance.blas import one_blas_thread
from appliance.clock import SimClock
from appliance.config import Config
from appliance.daemon import Appliance
from drivers.frames import parse_time

SIM_CAMERAS = ("camera", "stereo")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, default=None,
                        help="site config (default: the built-in simulated site)")
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated seconds measured")
    parser.add_argument("--warmup", type=float, default=5.0, help="simulated seconds run first")
    parser.add_argument("--frames", type=int, default=60, help="frames rendered per simulated device")
    parser.add_argument("--start", default="2026-06-21T10:00:00Z",
                        help="simulated wall time (the outdoor scene's sun follows it; default: noon)")


def _inline(config: Config) -> Config:
    """``config`` with every estimator inline and the outputs dropped (no ports, no files)."""
    estimators = {name: dataclasses.replace(spec, worker="inline")
                  for name, spec in config.estimators.items()}
    return dataclasses.replace(config, estimators=estimators, outputs={})


class StepCpu:
    """Process CPU seconds of each call of a wrapped step, once ``armed``."""

    def __init__(self) -> None:
        self.armed = False
        self.costs: list[float] = []

    def wrap(self, step: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            began = time.process_time()
            try:
                return step(*args, **kwargs)
            finally:
                if self.armed:
                    self.costs.append(time.process_time() - began)
        return timed


def estimator_costs(config: Config, seconds: float, warmup: float, start: str) -> dict[str, Any]:
    """CPU ms per step of each estimator, the site run inline on the simulated clock."""
    clock = SimClock(epoch=parse_time(start))
    appliance = Appliance(_inline(config), clock=clock)
    cpu = {runner.name: StepCpu() for runner in appliance.loop.runners}
    for runner in appliance.loop.runners:
        runner.estimator.step = cpu[runner.name].wrap(runner.estimator.step)  # type: ignore[method-assign]  # timed on this instance
    with appliance:
        appliance.run(duration=warmup)
        for meter in cpu.values():
            meter.armed = True
        appliance.run(duration=seconds)
        statuses = {r.name: (r.last_result.status.name if r.last_result else "NO_DATA")
                    for r in appliance.loop.runners}
    figures = {}
    for runner in appliance.loop.runners:
        costs = np.array(cpu[runner.name].costs) * 1e3
        rate = appliance.loop.rate_hz / runner.divisor
        mean = float(costs.mean()) if costs.size else 0.0
        figures[runner.name] = {
            "type": runner.estimator.type_name, "declared_rate_hz": rate, "steps": int(costs.size),
            "cpu_ms_mean": mean, "cpu_ms_p90": float(np.percentile(costs, 90)) if costs.size else 0.0,
            "cores": mean * rate / 1e3, "status": statuses[runner.name],
            "worker_in_site": config.estimators[runner.name].worker,
        }
    return figures


def device_costs(config: Config, frames: int, start: str) -> dict[str, Any]:
    """CPU ms per frame of each simulated camera and stereo rig, rendered at its frame rate."""
    from drivers import open_device

    figures = {}
    epoch = parse_time(start)
    for name, spec in config.devices.items():
        if not spec.url.startswith("sim://") or spec.kind is None or spec.kind.value not in SIM_CAMERAS:
            continue
        # on this thread, so process_time holds the render's CPU (render=process would move it
        # to a child); the frames are the same either way
        device = open_device(spec.url.replace("render=process", "render=thread"), name=name)
        scene = device.scene  # type: ignore[attr-defined]  # sim:// devices have a scene
        if getattr(scene, "live_start", False):
            scene.start_epoch = epoch
        prepare = getattr(scene, "prepare", None)
        if prepare is not None:
            prepare()
        scene.render(0.0, 0)  # first-frame set-up is not a frame's cost
        began = time.process_time()
        for index in range(1, frames + 1):
            rendered = scene.render(index / scene.fps, index)
        spent = (time.process_time() - began) / frames
        image = rendered[0] if isinstance(rendered, tuple) else rendered
        figures[name] = {"url": spec.url, "kind": spec.kind.value, "fps": scene.fps,
                         "size": f"{image.shape[1]}x{image.shape[0]}", "frames": frames,
                         "cpu_ms_per_frame": spent * 1e3, "cores": spent * scene.fps}
    return figures


def run(args: argparse.Namespace) -> dict[str, Any]:
    one_blas_thread()  # as the daemon does: the devices render before any Appliance is built
    config = config_module.load(args.config)
    devices = device_costs(config, args.frames, args.start)
    estimators = estimator_costs(config, args.seconds, args.warmup, args.start)
    total = sum(d["cores"] for d in devices.values()) + sum(e["cores"] for e in estimators.values())
    figures = {"config": config.source, "start": args.start, "simulated_s": args.seconds,
               "devices": devices, "estimators": estimators, "total_cores": total,
               "cores_by_part": {**{f"device {n}": d["cores"] for n, d in devices.items()},
                                 **{f"estimator {n}": e["cores"] for n, e in estimators.items()}}}
    figures["report"] = report(figures)
    return figures


def report(f: dict[str, Any]) -> list[str]:
    lines = [f"{f['config']}: CPU time (process, all threads) at {f['start']}; estimators over "
             f"{f['simulated_s']:g} simulated s, inline, on the simulated clock",
             f"{'part':26s} {'rate Hz':>8s} {'CPU ms':>8s} {'p90 ms':>8s} {'cores':>6s}"]
    for name, d in f["devices"].items():
        lines.append(f"{'device ' + name:26s} {d['fps']:8.1f} {d['cpu_ms_per_frame']:8.2f} "
                     f"{'-':>8s} {d['cores']:6.3f}  {d['size']}")
    for name, e in f["estimators"].items():
        lines.append(f"{'estimator ' + name:26s} {e['declared_rate_hz']:8.1f} {e['cpu_ms_mean']:8.2f} "
                     f"{e['cpu_ms_p90']:8.2f} {e['cores']:6.3f}  {e['steps']} steps, {e['status']}")
    worst = max(f["cores_by_part"].items(), key=lambda kv: kv[1])
    lines.append(f"total {f['total_cores']:.2f} cores (largest: {worst[0]} {worst[1]:.2f})")
    return lines

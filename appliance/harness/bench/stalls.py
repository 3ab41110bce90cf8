"""Stall figures of ``bench appliance`` that other work on the machine changes less than ages:
the longest gap between a camera's frames, and the cyclic garbage collector's pauses."""

from __future__ import annotations

import gc
import time
from collections.abc import Mapping
from typing import Any

from appliance.snapshot import Snapshot
from drivers.base import Device
from drivers.samples import Frame, StereoFrame


class FrameGaps:
    """Tick hook: the longest time between two frames (or pairs) of each camera, from the
    frames' own timestamps (the reader's wall time). Frames that came between two ticks are
    not seen one by one, so after a stall and a burst the gap runs to the burst's last frame."""

    def __init__(self, devices: Mapping[str, Device]) -> None:
        self.devices = devices
        self.last: dict[str, tuple[int, float]] = {}
        self.longest: dict[str, float] = {}

    def on_tick(self, snapshot: Snapshot) -> None:
        for name, device in self.devices.items():
            if device.kind.value not in ("camera", "stereo"):
                continue
            sample = device.sample_for("bench")  # cameras: the newest frame, no cursor moved
            if not isinstance(sample, Frame | StereoFrame):
                continue
            previous = self.last.get(name)
            if previous is None or previous[0] != sample.sequence:
                if previous is not None:
                    gap = sample.timestamp - previous[1]
                    self.longest[name] = max(self.longest.get(name, 0.0), gap)
                self.last[name] = (sample.sequence, sample.timestamp)


class GcPauses:
    """Every collection of Python's cyclic garbage collector in this process while attached:
    count, longest and total pause per generation, in wall ms and in CPU ms of the thread that
    collected (a collection holds the GIL: every thread of the process waits for it)."""

    def __init__(self) -> None:
        self.pauses: list[tuple[int, float, float]] = []  # (generation, wall s, CPU s)
        self._began = (0.0, 0.0)

    def __enter__(self) -> GcPauses:
        gc.callbacks.append(self._callback)
        return self

    def __exit__(self, *exc: object) -> None:
        gc.callbacks.remove(self._callback)

    def _callback(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._began = (time.perf_counter(), time.thread_time())
        else:
            wall, cpu = self._began
            self.pauses.append((info["generation"], time.perf_counter() - wall, time.thread_time() - cpu))

    def figures(self) -> dict[str, Any]:
        result: dict[str, Any] = {"frozen_objects": gc.get_freeze_count(), "threshold": gc.get_threshold()}
        for generation in range(3):
            walls = [w for g, w, _ in self.pauses if g == generation]
            cpus = [c for g, _, c in self.pauses if g == generation]
            result[f"gen{generation}"] = {
                "collections": len(walls), "longest_ms": max(walls, default=0.0) * 1e3,
                "longest_cpu_ms": max(cpus, default=0.0) * 1e3, "total_ms": sum(walls) * 1e3}
        return result

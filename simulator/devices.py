"""``sim://<scenario>`` devices: the scenario file says the kind; options pick seed, rate,
faults and transport.

    sim://testcard?seed=3&fps=30
    sim://testcard?transport=depthai           # frames travel through a host-only depthai pipeline
    sim://testcard-stereo?faults=disconnect@5:2
"""

from __future__ import annotations

import time
from collections import deque
from typing import Any

import numpy as np

from appliance.errors import DeviceOpenError, DeviceReadError, DeviceUrlError, SimulatorError
from drivers.base import Camera, Device, StereoCamera
from drivers.pacing import Pacer
from drivers.samples import DeviceKind, Frame, StereoFrame
from drivers.url import DeviceUrl, Option, choice, non_negative_int, positive_float
from simulator.faults import FaultPlan, parse_faults
from simulator.scenario import Scenario, load_scenario, scene_class
from simulator.tracker import SimTracker


def _iso_start(text: str) -> str:
    """``text`` when it is a time: ISO-8601 with an offset, or epoch seconds (ValueError otherwise)."""
    from drivers.frames import parse_time

    parse_time(text)
    return text


SIM_OPTIONS = {
    "seed": Option(non_negative_int, 0, "random seed: the same seed gives the same frames"),
    "fps": Option(positive_float, None, "frames per second (default: the scenario's)"),
    "faults": Option(parse_faults, (), "kind@start_s:duration_s,... (stall, disconnect, garbage)"),
    "transport": Option(choice("direct", "depthai"), "direct",
                        "direct, or through a host-only depthai pipeline like an OAK"),
    "route": Option(str, None, "route of a scene that offers several (stereo: motorway, lab, pole)"),
    "width": Option(non_negative_int, None, "image width (px) for scenes that take it (eye, stereo)"),
    "height": Option(non_negative_int, None, "image height (px) for scenes that take it (eye, stereo)"),
    "start": Option(_iso_start, None, "scene start, ISO-8601 with offset, e.g. 2026-06-21T10:00:00Z "
                    "(outdoor: the sun's date and time; default: the scenario's)"),
    "render": Option(choice("thread", "process"), "thread",
                     "where cameras and stereo rigs render: on the reader thread, or in a child "
                     "process of their own (frames from outside the daemon's interpreter, as a real "
                     "camera's come)"),
    "cycle": Option(non_negative_int, 0, "re-serve a cycle of this many rendered frames (0: render "
                    "every frame); a cheap source for long soaks"),
}


RENDER_WINDOW = 4096  # renders whose times are kept (over two minutes at 30 frames/s)


class SimulatedDevice:
    """Mixin: the scenario, its scene renderer, the fault plan and the scene clock."""

    scenario: Scenario
    options: dict[str, Any]
    OPTIONS = SIM_OPTIONS
    clock_paced = True

    def __init__(self, url: DeviceUrl, scenario: Scenario, **kwargs: Any) -> None:
        super().__init__(url, **kwargs)  # type: ignore[call-arg]  # a mixin: the device class it is mixed into takes url
        self._setup_sim(scenario)

    def _open(self) -> None:
        restart = getattr(self.scene, "restart", None)  # render=process: a child that died
        if restart is not None:
            restart()
        self._sim_open()

    @property
    def render_pid(self) -> int | None:
        """The render process's id with ``render=process`` while it runs (None otherwise)."""
        return getattr(self.scene, "pid", None)

    def _prepare(self) -> None:
        for hook in ("prepare", "start"):  # e.g. the outdoor scene's ray casts, then its cast-ahead
            method = getattr(self.scene, hook, None)
            if method is not None:
                method()

    def _release(self) -> None:
        close = getattr(self.scene, "close", None)  # e.g. the outdoor scene's cast-ahead thread
        if close is not None:
            close()
        close_process = getattr(self.scene, "close_process", None)  # render=process: the child
        if close_process is not None:
            close_process()
        super()._release()  # type: ignore[misc]  # the device class it is mixed into has _release

    def _setup_sim(self, scenario: Scenario) -> None:
        self.scenario = scenario
        overrides = {"fps": self.options["fps"]} if self.options["fps"] else {}
        if self.options["route"]:
            overrides["route"] = self.options["route"]
        for size in ("width", "height"):
            if self.options.get(size):
                overrides[size] = self.options[size]
        if self.options["start"]:
            overrides["start"] = self.options["start"]
        if self.options.get("render") == "process":
            from simulator.render_process import SceneProcess

            self.scene = SceneProcess(scenario, self.options["seed"], overrides)
        else:
            self.scene = scene_class(scenario.scene)(scenario, self.options["seed"], **overrides)
        self.faults = FaultPlan(self.clock, self.options["faults"])  # type: ignore[attr-defined]  # clock: the mixed-in Device's
        self.pacer = Pacer(self.clock, self.scene.fps)  # type: ignore[attr-defined]  # as above
        self.frame_index = 0
        self._t0: float | None = None
        self._cycle: dict[int, Any] = {}  # frame slot -> rendered image(s), with ``cycle``
        self.render_times: deque[tuple[float, float]] = deque(maxlen=RENDER_WINDOW)  # (wall s, CPU s)

    def inject(self, kind: str, duration_s: float) -> None:
        """Start a fault now: stall, disconnect or garbage, for ``duration_s`` seconds."""
        self.faults.inject(kind, duration_s)

    def scene_time(self) -> float:
        now = self.clock.now()  # type: ignore[attr-defined]  # as above
        if self._t0 is None:
            self._t0 = now
        return now - self._t0

    def _sim_open(self) -> None:
        self.faults.begin()
        t = self.scene_time()
        if getattr(self.scene, "live_start", False):  # a scene that plays "now": the device clock's now
            self.scene.start_epoch = self.clock.wall() - t  # type: ignore[attr-defined]  # as above
        if self.faults.active("disconnect"):
            raise DeviceOpenError("simulated device unplugged")

    def _sim_gate(self) -> bool:
        """Apply faults before a frame; False when no frame is due (stall or pacing)."""
        if self.faults.active("disconnect"):
            raise DeviceReadError("simulated cable pulled")
        if not self.pacer.ready(self._stop):  # type: ignore[attr-defined]  # _stop: the mixed-in Device's
            return False
        return not self.faults.active("stall")

    def scene_counters(self) -> dict[str, float]:
        """The scene's own counters where it has them (the outdoor scene's shadow casts)."""
        counters = getattr(self.scene, "counters", None)
        return counters() if counters is not None else {}

    def render_figures(self) -> dict[str, Any]:
        """The renders in ``render_times`` (the last RENDER_WINDOW): count, p99 and longest, in
        wall ms and in CPU ms of the reader thread (which other work on the machine hardly
        changes)."""
        times = np.array(self.render_times, float).reshape(-1, 2) * 1e3
        figures: dict[str, Any] = {"renders": len(times)}
        for column, unit in ((0, "ms"), (1, "cpu_ms")):
            values = times[:, column]
            figures[f"p99_render_{unit}"] = float(np.percentile(values, 99)) if len(values) else 0.0
            figures[f"longest_render_{unit}"] = float(values.max()) if len(values) else 0.0
        return figures

    def _render(self) -> Any:
        """The scene at this frame: rendered now, or with ``cycle=N`` the rendering of slot
        ``frame_index % N`` (rendered once, at that slot's scene time, then re-served); its
        wall and thread CPU time go to ``render_times``."""
        child = hasattr(self.scene, "last_render_cpu_s")  # render=process: the child's CPU too
        if child:
            self.scene.last_render_cpu_s = 0.0  # stays 0 for a frame re-served with ``cycle``
        wall, cpu = time.perf_counter(), time.thread_time()
        rendered = self._render_frame()
        elsewhere = self.scene.last_render_cpu_s if child else 0.0
        self.render_times.append((time.perf_counter() - wall, time.thread_time() - cpu + elsewhere))
        return rendered

    def _render_frame(self) -> Any:
        cycle = self.options["cycle"]
        if not cycle:
            return self.scene.render(self.scene_time(), self.frame_index)
        slot = (self.frame_index - 1) % cycle
        if slot not in self._cycle:
            rendered = self.scene.render(slot / self.scene.fps, slot + 1)
            for image in rendered if isinstance(rendered, tuple) else (rendered,):
                image.flags.writeable = False  # re-served: a consumer must not draw on it
            self._cycle[slot] = rendered
        return self._cycle[slot]

    def _garbage(self) -> np.ndarray:
        rng = np.random.default_rng(self.frame_index)
        return rng.integers(0, 256, 1000, dtype=np.uint8)  # a truncated buffer


class SimCamera(SimulatedDevice, Camera):
    def _read(self) -> Frame | None:
        if not self._sim_gate():
            return None
        self.frame_index += 1
        image = self._garbage() if self.faults.active("garbage") else self._render()
        return Frame(image, self.clock.wall(), self.frame_index, self.scene.intrinsics,
                     f"sim://{self.scenario.name}")


class SimStereo(SimulatedDevice, StereoCamera):
    def _read(self) -> StereoFrame | None:
        if not self._sim_gate():
            return None
        self.frame_index += 1
        left, right = self._render()
        if self.faults.active("garbage"):
            right = self._garbage()
        return StereoFrame(left, right, self.clock.wall(), self.frame_index,
                           self.scene.calibration, f"sim://{self.scenario.name}")


# kind -> (direct class, module and class of the depthai-transport class)
KIND_CLASSES: dict[DeviceKind, tuple[type[Device], tuple[str, str] | None]] = {
    DeviceKind.CAMERA: (SimCamera, ("simulator.oak", "SimOakCamera")),
    DeviceKind.STEREO: (SimStereo, ("simulator.oak", "SimOakStereo")),
    DeviceKind.TRACKER: (SimTracker, None),
}


def open_sim(url: DeviceUrl, **kwargs: Any) -> Device:
    """Build the simulated device a ``sim://`` URL names."""
    try:
        scenario = load_scenario(url.target.strip("/"))
    except SimulatorError as exc:
        raise DeviceUrlError(f"device URL {url.text!r}: {exc}") from exc
    if scenario.kind not in KIND_CLASSES:
        raise DeviceUrlError(f"device URL {url.text!r}: no simulated {scenario.kind} device yet")
    direct, via_depthai = KIND_CLASSES[scenario.kind]
    if url.query.get("transport", "direct") == "depthai":
        if via_depthai is None:
            raise DeviceUrlError(f"device URL {url.text!r}: {scenario.kind} has no depthai transport")
        if url.query.get("render", "thread") == "process":  # its host node renders, not a reader
            raise DeviceUrlError(f"device URL {url.text!r}: render=process works with "
                                 "transport=direct only")
        import importlib

        module, name = via_depthai
        return getattr(importlib.import_module(module), name)(url, scenario, **kwargs)
    return direct(url, scenario, **kwargs)

"""The whole appliance at camera rate: the built-in site (or ``--config``) on the real clock.

Reports the tick rate, p99 and worst tick time (every tick of the run), jitter, overruns and
skipped ticks, each estimator's milliseconds (mean over the run; p99 over its last 1000 runs at
most), runs, achieved rate, busy skips, result ages (the longest any of its results stayed the
newest, against two of its periods, and the age of the data a result was about), and CPU use
(CPU seconds per wall second of the process, its child processes, and per thread from
``/proc/self/task/*/stat``); each device's delivered rate and frame size (a tracker's records a
second); resident memory of the process and its children at the start and end of the measured
run and its fitted slope. Simulated devices render in this process or, with ``render=process``,
in a child whose CPU and memory are counted with the workers' (``process render-<device>``).
``run()`` builds its dict from sections (``SECTIONS``):
each takes the parsed arguments and the figures so far and returns its own part.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import gc
import os
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from appliance import config as config_module
from appliance.clock import RealClock
from appliance.config import Config
from appliance.daemon import Appliance
from appliance.harness.memory import rss_mb
from appliance.loop import Loop, percentile
from appliance.snapshot import Snapshot
from drivers.base import Device, Tracker
from drivers.samples import Frame, StereoFrame

CLOCK_TICKS = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
AGE_PERIODS = 2.0  # no result may stay the newest for longer than this many of its periods



# ---- stall figures: what other work on the machine changes less than ages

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


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, default=None,
                        help="site config (default: the built-in simulated site)")
    parser.add_argument("--seconds", type=float, default=60.0, help="measured run length (s)")
    parser.add_argument("--warmup", type=float, default=5.0,
                        help="seconds run before measuring (first frames, estimator warm-up)")
    parser.add_argument("--wall-offset-h", type=float, default=0.0,
                        help="run with the wall clock moved this many hours (e.g. to daylight at the "
                             "site: the simulated outdoor scene and the sun follow the wall clock)")
    parser.add_argument("--wall-time", type=_utc_time_of_day, default=None, metavar="HH:MM",
                        help="run with the wall clock moved to this UTC time of day, today (replaces "
                             "--wall-offset-h; e.g. 11:30 for the sun near its highest at the built-in "
                             "site, whenever the bench is run)")
    parser.add_argument("--modbus-port", type=int, default=0,
                        help="Modbus TCP port for the run (default 0: any free port, so a running "
                             "daemon on 5020 does not collide; -1: keep the config's)")
    parser.add_argument("--soak-hours", type=float, default=1.0,
                        help="simulated hours of the built-in soak site (`fieldsense soak`; 0: skip)")
    parser.add_argument("--no-faults", action="store_true",
                        help="skip the fault suite (`fieldsense bench faults`) on the site")


def _utc_time_of_day(text: str) -> float:
    """Seconds after UTC midnight of ``HH:MM``."""
    try:
        hours, minutes = (int(part) for part in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not HH:MM") from None
    if not (0 <= hours < 24 and 0 <= minutes < 60):
        raise argparse.ArgumentTypeError(f"{text!r} is not a time of day (00:00-23:59)")
    return hours * 3600.0 + minutes * 60.0


def wall_offset_h(args: argparse.Namespace, now: float | None = None) -> float:
    """The hours the wall clock is moved: to ``--wall-time`` today (UTC) when given, else
    ``--wall-offset-h``."""
    if args.wall_time is None:
        return args.wall_offset_h
    now = time.time() if now is None else now
    return (args.wall_time - now % 86400.0) / 3600.0


def load_config(path: Path | None, modbus_port: int) -> Config:
    """The config to run, with the Modbus TCP port replaced unless ``modbus_port`` is -1 (and
    the page's port, then, by any free one)."""
    config = config_module.load(path)
    if modbus_port < 0:
        return config
    outputs = dict(config.outputs)
    if "modbus_tcp" in outputs:
        outputs["modbus_tcp"] = dataclasses.replace(outputs["modbus_tcp"], port=modbus_port)
    if "web" in outputs:
        outputs["web"] = dataclasses.replace(outputs["web"], port=0)
    return dataclasses.replace(config, outputs=outputs)


class TickRecorder:
    """Every tick's duration and lateness (s), not just the loop's last-1000 window."""

    def __init__(self, loop: Loop, devices: dict[str, Device] | None = None) -> None:
        self.loop = loop
        self.devices = devices or {}
        self.times: list[float] = []
        self.jitters: list[float] = []
        self._tick = loop.tick
        loop.tick = self._timed  # type: ignore[method-assign]  # timed on this instance

    def _timed(self, due: float) -> Any:
        snapshot = self._tick(due)
        self.times.append(self.loop.tick_times[-1])
        self.jitters.append(self.loop.jitters[-1])
        return snapshot

    def detach(self) -> None:
        self.loop.tick = self._tick  # type: ignore[method-assign]  # put back


def _stat_cpu(stat: Path) -> float | None:
    """User + system CPU seconds from a /proc .../stat file (None when it is gone)."""
    try:
        fields = stat.read_text().rsplit(")", 1)[1].split()
    except OSError:  # the thread or process ended meanwhile
        return None
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS  # utime, stime


def thread_cpu() -> dict[int, float]:
    """CPU seconds of each thread of this process, by native thread id."""
    result = {}
    for task in Path("/proc/self/task").glob("*"):
        seconds = _stat_cpu(task / "stat")
        if seconds is not None:
            result[int(task.name)] = seconds
    return result


def child_pids(loop: Loop, devices: dict[str, Device] | None = None) -> dict[str, int]:
    """The live child processes: ``loop``'s process workers (``process estimator-<name>``) and
    the render processes of simulated devices with ``render=process`` (``process
    render-<device>``), by name."""
    pids = {f"process estimator-{r.name}": r.worker.pid for r in loop.runners}
    for name, device in (devices or {}).items():
        pids[f"process render-{name}"] = getattr(device, "render_pid", None)
    return {name: pid for name, pid in pids.items() if pid is not None}


def child_cpu(loop: Loop, devices: dict[str, Device] | None = None) -> dict[str, float]:
    """CPU seconds of each live child process (``child_pids``), by name."""
    result = {}
    for name, pid in child_pids(loop, devices).items():
        seconds = _stat_cpu(Path(f"/proc/{pid}/stat"))
        if seconds is not None:
            result[name] = seconds
    return result


def _thread_names() -> dict[int, str]:
    return {t.native_id: t.name for t in threading.enumerate() if t.native_id is not None}


class RunWatch:
    """Tick hook over the measured run: how long each estimator's newest result stayed the
    newest (s between publications on the loop's schedule, slot x period, from the start of
    the run and to its end), the age of
    the data each result was about (wall time minus its ``data_time``), and resident memory of
    this process and the loop's worker processes about once a second."""

    def __init__(self, loop: Loop, devices: dict[str, Device] | None = None) -> None:
        self.loop = loop
        self.devices = devices or {}
        self.started = loop.slot * loop.period
        self.published: dict[str, float] = {r.name: self.started for r in loop.runners}
        self.longest: dict[str, float] = dict.fromkeys(self.published, 0.0)
        self.data_age: dict[str, float] = dict.fromkeys(self.published, 0.0)
        self.memory: list[tuple[float, float, float]] = []  # (clock s, own MiB, workers MiB)
        self._next_sample = self.started

    def on_tick(self, snapshot: Snapshot) -> None:
        # ages on the loop's schedule (slot x period): the tick's own lateness is the jitter and
        # tick-time figures, reported beside these, not counted twice
        now = snapshot.slot * self.loop.period
        for name, result in snapshot.published.items():
            self.longest[name] = max(self.longest[name], now - self.published[name])
            self.published[name] = now
            if result.data_time is not None:
                self.data_age[name] = max(self.data_age[name], snapshot.wall - result.data_time)
        if now >= self._next_sample:
            self._next_sample = now + 1.0
            self.sample_memory(now)

    def sample_memory(self, now: float) -> None:
        workers = [rss_mb(pid) for pid in child_pids(self.loop, self.devices).values()]
        self.memory.append((now - self.started, rss_mb() or 0.0, sum(m for m in workers if m)))

    def finish(self) -> None:
        now = self.loop.slot * self.loop.period
        for name, at in self.published.items():
            self.longest[name] = max(self.longest[name], now - at)
        self.sample_memory(now)


def _counters(loop: Loop) -> dict[str, Any]:
    return {"executed": loop.executed, "overruns": loop.overruns, "skipped": loop.skipped,
            "runners": {r.name: (r.runs, r.total_time, r.busy_skips, r.errors) for r in loop.runners}}


def measure(config: Config, seconds: float, warmup: float = 0.0,
            wall_offset_s: float = 0.0,
            around: Callable[[Appliance], contextlib.AbstractContextManager[Any]] | None = None,
            ) -> dict[str, Any]:
    """Run ``config`` on the real clock (its wall clock moved by ``wall_offset_s``); figures of
    the measured ``seconds`` after ``warmup``. ``around(appliance)``, when given, is entered
    before the warm-up and left after the measured run (clients of the page, say)."""
    clock = RealClock(wall_offset_s)
    with Appliance(config, clock=clock) as appliance, \
            (around(appliance) if around else contextlib.nullcontext()):
        loop = appliance.loop
        if warmup > 0:
            appliance.run(duration=warmup)
        devices = appliance.devices
        recorder, watch, gaps = TickRecorder(loop), RunWatch(loop, devices), FrameGaps(devices)
        loop.tick_hooks += [watch.on_tick, gaps.on_tick]
        before, threads0, children0 = _counters(loop), thread_cpu(), child_cpu(loop, appliance.devices)
        devices0 = _device_counts(appliance.devices)
        for device in appliance.devices.values():  # renders of simulated devices, from here on
            getattr(device, "render_times", []).clear()
        scenes0 = _scene_counters(appliance.devices)
        cpu0, wall0 = time.process_time(), time.perf_counter()
        with GcPauses() as pauses:
            appliance.run(duration=seconds)
        wall = time.perf_counter() - wall0
        cpu = time.process_time() - cpu0
        threads1, names, children1 = thread_cpu(), _thread_names(), child_cpu(loop, appliance.devices)
        after = _counters(loop)
        watch.finish()
        loop.tick_hooks.remove(watch.on_tick)
        loop.tick_hooks.remove(gaps.on_tick)
        recorder.detach()
        estimators = _estimator_figures(loop, before["runners"], after["runners"], wall)
        _add_result_ages(estimators, watch)
        stale = sorted(name for name, e in estimators.items() if e["enabled"] and not e["result_age_ok"])
        figures = {
            "seconds": wall,
            **_tick_figures(recorder, after["executed"] - before["executed"], wall),
            "overruns": after["overruns"] - before["overruns"],
            "skipped_ticks": after["skipped"] - before["skipped"],
            "result_ages_ok": not stale, "stale_results": stale,
            "estimators": estimators,
            "cpu": _cpu_figures(cpu, wall, threads0, threads1, names, children0, children1),
            "devices": _device_figures(appliance.devices, devices0, wall, gaps, scenes0),
            "memory": _memory_figures(watch.memory),
            "gc": pauses.figures(),
        }
        _add_worker_cpu(figures["estimators"], figures["cpu"]["threads_cores"], wall)
    return figures


def _device_counts(devices: dict[str, Device]) -> dict[str, tuple[int, int]]:
    """Samples delivered, and records for trackers, of each device so far."""
    return {name: (device.status().samples,
                   device.records_received() if isinstance(device, Tracker) else 0)
            for name, device in devices.items()}


def _scene_counters(devices: dict[str, Device]) -> dict[str, dict[str, float]]:
    """The counters of each simulated device's scene (the outdoor scene's shadow casts)."""
    return {name: device.scene_counters() for name, device in devices.items()
            if hasattr(device, "scene_counters")}


def _device_figures(devices: dict[str, Device], before: dict[str, tuple[int, int]],
                    wall: float, gaps: FrameGaps,
                    scenes0: dict[str, dict[str, float]]) -> dict[str, dict[str, Any]]:
    """Each device's state, delivered rate over the measured run (frames, pairs or tracker
    batches a second; a tracker's records too), frame size (width x height), the longest gap
    between its frames and, for simulated devices, their render times and the scene's
    counters over the run (``render``)."""
    figures = {}
    for name, device in devices.items():
        status, (samples0, records0) = device.status(), before[name]
        latest = device.sample_for("bench")  # a consumer of its own: moves no estimator's cursor
        image = latest.image if isinstance(latest, Frame) else \
            latest.left if isinstance(latest, StereoFrame) else None
        entry: dict[str, Any] = {
            "kind": status.kind.value, "state": status.state.name, "samples": status.samples,
            "errors": status.errors,
            "rate_hz": (status.samples - samples0) / wall if wall > 0 else 0.0,
            "size": f"{image.shape[1]}x{image.shape[0]}" if image is not None else None,
        }
        if isinstance(device, Tracker):
            entry["records_per_s"] = (device.records_received() - records0) / wall if wall > 0 else 0.0
        if name in gaps.longest:
            entry["longest_frame_gap_ms"] = gaps.longest[name] * 1e3
        render = getattr(device, "render_figures", None)
        if render is not None and getattr(device, "render_times", None):
            entry["render"] = render()
            for key, value in _scene_counters({name: device}).get(name, {}).items():
                entry["render"][key] = value - scenes0.get(name, {}).get(key, 0.0)
        figures[name] = entry
    return figures


def _add_result_ages(estimators: dict[str, dict[str, Any]], watch: RunWatch) -> None:
    for name, e in estimators.items():
        limit = AGE_PERIODS / e["declared_rate_hz"]
        e["max_result_age_ms"] = watch.longest[name] * 1e3
        e["max_data_age_ms"] = watch.data_age[name] * 1e3
        e["result_age_limit_ms"] = limit * 1e3
        e["result_age_ok"] = watch.longest[name] <= limit + 1e-6  # slots x period: float sums


def _memory_figures(samples: list[tuple[float, float, float]]) -> dict[str, Any]:
    """Resident memory (MiB) at the start and end of the measured run and the fitted slope
    (MiB a minute), for this process and for the worker processes together; ``series`` holds
    the samples (s into the run, this process, the workers)."""
    data = np.array(samples, float).reshape(-1, 3)
    figures: dict[str, Any] = {"samples": len(data),
                               "series": [[round(v, 2) for v in row] for row in data.tolist()]}
    for column, key in ((1, "rss"), (2, "workers_rss")):
        values = data[:, column]
        slope = float(np.polyfit(data[:, 0] / 60.0, values, 1)[0]) if len(data) > 2 else 0.0
        figures.update({f"{key}_start_mb": float(values[0]) if len(values) else 0.0,
                        f"{key}_end_mb": float(values[-1]) if len(values) else 0.0,
                        f"{key}_slope_mb_per_min": slope})
    return figures


def _tick_figures(recorder: TickRecorder, ticks: int, wall: float) -> dict[str, Any]:
    times = np.array(recorder.times) * 1e3
    jitter = np.array(recorder.jitters) * 1e3
    return {"ticks": ticks, "tick_rate_hz": ticks / wall if wall > 0 else 0.0,
            "mean_tick_ms": float(times.mean()) if times.size else 0.0,
            "p99_tick_ms": percentile(times, 99), "worst_tick_ms": float(times.max()) if times.size else 0.0,
            "ticks_over_33ms": int((times > 1e3 / 30).sum()),
            "jitter_median_ms": percentile(jitter, 50), "jitter_p99_ms": percentile(jitter, 99)}


def _estimator_figures(loop: Loop, before: dict[str, tuple], after: dict[str, tuple],
                       wall: float) -> dict[str, dict[str, Any]]:
    figures = {}
    for runner in loop.runners:
        runs0, total0, busy0, errors0 = before[runner.name]
        runs1, total1, busy1, errors1 = after[runner.name]
        runs = runs1 - runs0
        recent = np.array(list(runner.latencies)[-runs:]) * 1e3 if runs else np.zeros(0)
        figures[runner.name] = {
            "type": runner.estimator.type_name,
            "worker": runner.worker.kind, "enabled": runner.enabled,
            "declared_rate_hz": loop.rate_hz / runner.divisor, "rate_rule": runner.rate_rule,
            "runs": runs, "achieved_rate_hz": runs / wall if wall > 0 else 0.0,
            "mean_ms": (total1 - total0) / runs * 1e3 if runs else 0.0,
            "p99_ms": percentile(recent, 99),
            "busy_skips": busy1 - busy0, "errors": errors1 - errors0,
            "status": runner.last_result.status.name if runner.last_result else "NO_DATA",
        }
    return figures


def _add_worker_cpu(estimators: dict[str, dict[str, Any]], busy: dict[str, float], wall: float) -> None:
    """CPU ms per run of estimators with a worker of their own (a figure the machine's load
    hardly changes, unlike the wall-clock ms): the worker thread's or process's CPU time."""
    for name, e in estimators.items():
        cores = busy.get(f"process estimator-{name}" if e["worker"] == "process" else f"estimator-{name}_0")
        e["cpu_ms_per_run"] = cores * wall / e["runs"] * 1e3 if cores is not None and e["runs"] else None


def _cpu_figures(cpu: float, wall: float, threads0: dict[int, float], threads1: dict[int, float],
                 names: dict[int, str], children0: dict[str, float],
                 children1: dict[str, float]) -> dict[str, Any]:
    """Cores busy: the process, its children (process workers, render processes of simulated
    devices), and each thread or child.
    Threads Python does not know (OpenCV's pool, ...) are named by native id."""
    per_thread: dict[str, float] = {}
    for tid, seconds in threads1.items():
        name = names.get(tid, f"native-{tid}")
        per_thread[name] = per_thread.get(name, 0.0) + (seconds - threads0.get(tid, 0.0)) / wall
    children = {name: (seconds - children0.get(name, 0.0)) / wall for name, seconds in children1.items()}
    busy = {k: round(v, 4) for k, v in sorted({**per_thread, **children}.items(), key=lambda kv: -kv[1])
            if v >= 0.005}
    own = cpu / wall if wall > 0 else 0.0
    return {"process_cores": own, "children_cores": sum(children.values()),
            "total_cores": own + sum(children.values()), "machine_cores": os.cpu_count(),
            "available_cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
            else os.cpu_count(),
            "load_average": os.getloadavg(), "threads_cores": busy}


def _site_section(args: argparse.Namespace, figures: dict[str, Any]) -> dict[str, Any]:
    config = load_config(args.config, args.modbus_port)
    hours = wall_offset_h(args)
    offset = hours * 3600.0
    return {"config": config.source, "warmup_s": args.warmup, "wall_offset_h": hours,
            **measure(config, args.seconds, args.warmup, offset)}


# section name -> function(args, figures so far) -> its figures; the site's are merged at the top
def _soak_section(args: argparse.Namespace, figures: dict[str, Any]) -> dict[str, Any]:
    """The built-in soak site for ``--soak-hours`` on the simulated clock (``fieldsense soak``)."""
    from appliance.commands.soak import report, verdict
    from appliance.harness.soak.run import soak_figures

    if args.soak_hours <= 0:
        return {"skipped": True, "report": ["skipped (--soak-hours 0)"]}
    soaked = soak_figures(None, args.soak_hours)
    soaked["max_growth_mb"] = bound = 20.0
    soaked["problems"] = verdict(soaked, bound)
    soaked["passed"] = not soaked["problems"]
    soaked["report"] = report(soaked)
    return soaked


def _faults_section(args: argparse.Namespace, figures: dict[str, Any]) -> dict[str, Any]:
    """Every field fault in one simulated-clock run of the site (``fieldsense bench faults``)."""
    from appliance.harness.bench.faults import section

    if args.no_faults:
        return {"skipped": True, "report": ["skipped (--no-faults)"]}
    return section(config_module.load(args.config))


SECTIONS: dict[str, Callable[[argparse.Namespace, dict[str, Any]], dict[str, Any]]] = {
    "site": _site_section,
    "soak": _soak_section,
    "faults": _faults_section,
}


def run(args: argparse.Namespace) -> dict[str, Any]:
    figures: dict[str, Any] = {}
    for name, section in SECTIONS.items():
        part = section(args, figures)
        if name == "site":
            figures.update(part)
        else:
            figures[name] = part
    figures["report"] = report(figures)
    return figures


def report(f: dict[str, Any]) -> list[str]:
    lines = [
        f"{f['config']}: {f['seconds']:.1f} s on the real clock after {f.get('warmup_s', 0):g} s warm-up"
        + (f" (wall clock moved {f['wall_offset_h']:+g} h)" if f.get("wall_offset_h") else "") + "; "
        f"{f['cpu']['machine_cores']} cores ({f['cpu']['available_cores']} available), "
        f"load average {f['cpu']['load_average'][0]:.2f} "
        "(other work on the machine makes these figures noisy)",
        f"ticks: {f['tick_rate_hz']:.2f} Hz, mean {f['mean_tick_ms']:.2f} ms, p99 {f['p99_tick_ms']:.2f} ms, "
        f"worst {f['worst_tick_ms']:.2f} ms, {f['ticks_over_33ms']} over 33 ms; jitter median "
        f"{f['jitter_median_ms']:.2f} ms p99 {f['jitter_p99_ms']:.2f} ms; overruns {f['overruns']}, "
        f"skipped ticks {f['skipped_ticks']}",
        f"{'estimator':14s} {'worker':7s} {'rate':>6s} {'achieved':>8s} {'runs':>5s} {'mean ms':>8s} "
        f"{'p99 ms':>8s} {'cpu ms':>7s} {'busy':>5s} {'errors':>6s} status",
    ]
    for name, e in f["estimators"].items():
        cpu_ms = f"{e['cpu_ms_per_run']:7.1f}" if e.get("cpu_ms_per_run") is not None else f"{'-':>7s}"
        lines.append(f"{name:14s} {e['worker']:7s} {e['declared_rate_hz']:6.1f} {e['achieved_rate_hz']:8.2f} "
                     f"{e['runs']:5d} {e['mean_ms']:8.2f} {e['p99_ms']:8.2f} {cpu_ms} {e['busy_skips']:5d} "
                     f"{e['errors']:6d} {e['status']}")
    lines += _age_device_memory_lines(f)
    cpu = f["cpu"]
    lines.append(f"CPU: {cpu['total_cores']:.2f} cores busy (CPU s per wall s: this process "
                 f"{cpu['process_cores']:.2f}, worker processes {cpu['children_cores']:.2f}); by thread: "
                 + ", ".join(f"{k} {v:.2f}" for k, v in cpu["threads_cores"].items()))
    for name, part in f.items():  # sections added to SECTIONS bring their own report lines
        if isinstance(part, dict) and isinstance(part.get("report"), list):
            lines += [f"{name}:", *(f"  {line}" for line in part["report"])]
    return lines


def _age_device_memory_lines(f: dict[str, Any]) -> list[str]:
    ages = ", ".join(f"{name} {e['max_result_age_ms']:.0f}/{e['result_age_limit_ms']:.0f}"
                     for name, e in f["estimators"].items())
    verdict = "all within" if f["result_ages_ok"] else "TOO OLD: " + ", ".join(f["stale_results"])
    lines = [f"result ages (longest ms a result stayed the newest / {AGE_PERIODS:g} periods): "
             f"{ages}; {verdict}"]
    lines += [f"lower rate: {name}: {e['rate_rule']}" for name, e in f["estimators"].items()
              if e["rate_rule"]]
    lines.append("devices: " + ", ".join(
        f"{name} {d['rate_hz']:.2f}/s" + (f" {d['size']}" if d["size"] else "")
        + (f" ({d['records_per_s']:.0f} records/s)" if "records_per_s" in d else "")
        for name, d in f["devices"].items()))
    lines += [f"stalls: {name} longest gap between frames {d['longest_frame_gap_ms']:.0f} ms"
              + (f", longest render {d['render']['longest_render_ms']:.1f} ms (CPU "
                 f"{d['render']['longest_render_cpu_ms']:.1f} ms), p99 {d['render']['p99_render_ms']:.1f} "
                 f"ms (CPU {d['render']['p99_render_cpu_ms']:.1f})" if "render" in d else "")
              + (f"; shadow casts {d['render']['casts_inline']} on its thread, "
                 f"{d['render']['casts_ahead_taken']} taken from ahead, {d['render']['cast_wait_ms']:.0f} ms "
                 "spent on them there" if "casts_inline" in d.get("render", {}) else "")
              for name, d in f["devices"].items() if "longest_frame_gap_ms" in d]
    if "gc" in f:
        g = f["gc"]
        lines.append("garbage collector: " + ", ".join(
            f"gen{n} {g[f'gen{n}']['collections']}x longest {g[f'gen{n}']['longest_ms']:.1f} ms "
            f"(CPU {g[f'gen{n}']['longest_cpu_ms']:.1f})" for n in range(3))
            + f"; {g['frozen_objects']} objects frozen at start-up")
    m = f["memory"]
    lines.append(f"memory: this process {m['rss_start_mb']:.1f} -> {m['rss_end_mb']:.1f} MiB "
                 f"({m['rss_slope_mb_per_min']:+.2f} MiB/min), children {m['workers_rss_start_mb']:.1f} "
                 f"-> {m['workers_rss_end_mb']:.1f} MiB ({m['workers_rss_slope_mb_per_min']:+.2f} MiB/min)")
    return lines

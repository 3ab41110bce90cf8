"""What ``fieldsense record`` keeps of the built-in site (or --config): per image channel the
frames, the seconds spanned and the frame rate beside the rate its device's URL asks for; the
tracker's records a second beside the emulator's 120; calibrations; and the recorder's cost
(CPU of this process a second, bytes, chunks), beside the peer: the same devices in the same
process with nothing recorded."""

from __future__ import annotations

import argparse
import math
import os
import resource
import tempfile
import time
from pathlib import Path
from typing import Any

from appliance import config as config_module
from appliance.recording.mcap_file import Recording
from appliance.recording.recorder import Recorder
from drivers.url import DeviceUrl

TRACKER_RATE_HZ = 120.0  # sim://tracker's emulator (simulator.fastrak.CYCLE_HZ)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, default=None,
                        help="site config (default: the built-in simulated site)")
    parser.add_argument("--seconds", type=float, default=10.0, help="--duration of the recording")
    parser.add_argument("--png", action="store_true", help="record PNG images instead of raw")
    parser.add_argument("--no-replay", action="store_true",
                        help="skip the two lockstep replays (--speed 0) compared byte for byte")
    parser.add_argument("--out", type=Path, default=None,
                        help="keep the recording here (default: a temporary file, removed)")
    parser.add_argument("--daemon", action="store_true",
                        help="instead: the running daemon (the site without its outputs) for "
                             "--seconds without recording, --seconds recording by the record "
                             "command, and --seconds without again: loop rate, p99 tick, CPU "
                             "of the process and of the recording's writer thread, drops")


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def channel_figures(recording: Recording) -> dict[str, dict[str, Any]]:
    """Per topic: messages, seconds from the first to the last log time, and the rate (first
    stamp's batch left out: a tracker's records share the stamp of the read they came in)."""
    times: dict[str, list[int]] = {}
    for message in recording.messages():
        times.setdefault(message.topic, []).append(message.log_time_ns)
    figures = {}
    for topic, stamps in times.items():
        stamps.sort()
        span = (stamps[-1] - stamps[0]) / 1e9
        after_first = sum(1 for s in stamps if s > stamps[0])
        figures[topic] = {"messages": len(stamps), "seconds": span,
                          "rate_hz": after_first / span if span > 0 else 0.0}
    return figures


def declared_rate(url: str, kind: str) -> float | None:
    if kind == "tracker":
        return TRACKER_RATE_HZ if url.startswith("sim://tracker") else None
    fps = DeviceUrl.parse(url).query.get("fps")
    return float(fps) if fps else None


def devices_alone(config: config_module.Config, seconds: float) -> dict[str, float]:
    """The peer: the same devices in this process for ``seconds``, each sample only counted
    (their own tap, nothing written): samples a second per device, first to last timestamp."""
    from drivers import open_device

    stamps: dict[str, list[float]] = {name: [] for name in config.devices}
    devices = []
    for name, spec in config.devices.items():
        device = open_device(spec.url, name=name, supervision=spec.supervision)
        if device.kind == "tracker":
            device.sample_tap = lambda batch, n=name: stamps[n].extend(
                r.timestamp for r in batch.records)
        else:
            device.sample_tap = lambda sample, n=name: stamps[n].append(sample.timestamp)
        devices.append(device.start())
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and not all(stamps.values()):
            time.sleep(0.1)
        time.sleep(seconds)
    finally:
        for device in devices:
            device.close()
    rates = {}
    for name, times in stamps.items():
        times = times[len(times) // 10:]  # the first tenth left out: start-up
        span = times[-1] - times[0] if len(times) > 1 else 0.0
        rates[name] = sum(1 for t in times if t > times[0]) / span if span > 0 else 0.0
    return rates


def run(args: argparse.Namespace) -> dict[str, Any]:
    if args.daemon:
        return run_daemon(args)
    config = config_module.load(args.config)
    alone = devices_alone(config, args.seconds)
    with tempfile.TemporaryDirectory() as folder:
        out = args.out or Path(folder) / "bench.mcap"
        recorder = Recorder(config, out, args.seconds, png=args.png)
        cpu, wall = _cpu_s(), time.monotonic()
        recorder.run()
        cpu, wall = _cpu_s() - cpu, time.monotonic() - wall
        load = os.getloadavg()[0]
        skipped = {name: figures["skipped"] for name, figures in recorder.summary().items()}
        size = out.stat().st_size
        recording = Recording(out)
        channels = channel_figures(recording)
        replays = None if args.no_replay else _replay_twice(out, Path(folder))
    report = [f"recorded {config.source} for --duration {args.seconds:g} s "
              f"({'PNG' if args.png else 'raw'} images, lz4 chunks): {size / 1e6:.1f} MB, "
              f"{recorder.writer.chunks} chunks, {wall:.1f} s wall, this process "
              f"{cpu / wall:.2f} CPU s/s (devices, simulated renders and the recorder); "
              f"machine load {load:.1f} on {os.cpu_count()} CPUs; samples the devices delivered "
              f"that the recorder dropped: {skipped}"]
    figures: dict[str, Any] = {"bytes": size, "chunks": recorder.writer.chunks, "wall_s": wall,
                               "cpu_s_per_s": cpu / wall,
                               "load_average": load, "dropped": skipped, "channels": channels, "devices": {}}
    for name, info in recording.devices.items():
        expected = declared_rate(info["url"], info["kind"])
        for topic in info["topics"]:
            if topic.endswith("/raw") or topic not in channels:
                if topic not in channels:
                    report.append(f"  {topic}: no messages")
                continue
            channel = channels[topic]
            line = f"  {topic}: {channel['messages']} messages over {channel['seconds']:.2f} s"
            if not topic.endswith("calibration"):
                line += f", {channel['rate_hz']:.2f}/s"
                if expected:
                    error = 100.0 * (channel["rate_hz"] - expected) / expected
                    line += f" (asked {expected:g}/s: {error:+.1f} %)"
                    channel["error_percent"] = error
            report.append(line)
        figures["devices"][name] = {"kind": info["kind"], "declared_rate_hz": expected}
    if replays is not None:
        figures["replay"] = replays
        report.append(f"two replays --speed 0: {'identical' if replays['identical'] else 'DIFFER'}"
                      f", {replays['lines']} lines, {replays['seconds']:.1f} s each; results "
                      f"(valid/all) per estimator: {replays['estimators']}")
    report.append("peer, the same devices in this process with nothing recorded (same run), per "
                  "second: " + ", ".join(f"{name} {rate:.2f}" for name, rate in alone.items()))
    figures["devices_alone_rate_hz"] = alone
    figures["report"] = report
    return figures


def _replay_twice(recording: Path, folder: Path) -> dict[str, Any]:
    """Replay in lockstep twice: whether the JSON lines are identical, and each estimator's
    valid results beside all its lines."""
    import json

    from appliance.recording.replay import replay

    outputs, started = [], time.monotonic()
    for index in range(2):
        out = folder / f"replay{index}.jsonl"
        replay(recording, jsonl=str(out), speed=0)
        outputs.append(out.read_bytes())
    estimators: dict[str, list[int]] = {}
    for line in outputs[0].splitlines():
        item = json.loads(line)
        counts = estimators.setdefault(item["estimator"], [0, 0])
        counts[0] += item["status"] == "valid"
        counts[1] += 1
    return {"identical": outputs[0] == outputs[1], "lines": len(outputs[0].splitlines()),
            "seconds": (time.monotonic() - started) / 2,
            "estimators": {name: f"{v}/{n}" for name, (v, n) in estimators.items()}}


def _thread_cpu_s(native_id: int | None) -> float:
    """CPU seconds (user + system) of one thread of this process, from /proc."""
    if native_id is None:
        return 0.0
    try:
        fields = Path(f"/proc/self/task/{native_id}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _phase(appliance: Any, seconds: float, writer: Any) -> dict[str, float]:
    """The loop's figures over ``seconds`` of the running daemon."""
    from appliance.loop import percentile

    loop = appliance.loop
    ticks, overruns, wall, cpu = loop.executed, loop.overruns, time.monotonic(), _cpu_s()
    thread_cpu = _thread_cpu_s(writer.native_id)
    times: list[float] = []
    hook = lambda snapshot: times.append(loop.tick_times[-1] if loop.tick_times else 0.0)  # noqa: E731
    loop.tick_hooks.append(hook)
    time.sleep(seconds)
    loop.tick_hooks.remove(hook)
    wall = time.monotonic() - wall
    return {"rate_hz": (loop.executed - ticks) / wall, "ticks": loop.executed - ticks,
            "p99_tick_ms": percentile(times, 99) * 1e3, "worst_tick_ms": max(times, default=0) * 1e3,
            "overruns": loop.overruns - overruns, "cpu_s_per_s": (_cpu_s() - cpu) / wall,
            "writer_cpu_s_per_s": (_thread_cpu_s(writer.native_id) - thread_cpu) / wall}


def run_daemon(args: argparse.Namespace) -> dict[str, Any]:
    """The daemon without, with and again without a recording by the record command."""
    import dataclasses
    import threading

    from appliance.daemon import Appliance

    config = config_module.load(args.config)
    config = dataclasses.replace(config, outputs={}, record=dataclasses.replace(
        config.record, png=args.png, max_seconds=max(600, int(args.seconds) + 1)))
    saved = os.environ.get("STATE_DIRECTORY")
    with tempfile.TemporaryDirectory() as folder:
        os.environ["STATE_DIRECTORY"] = str(args.out or folder)  # the daemon's state directory
        appliance = Appliance(config)
        runner = threading.Thread(target=appliance.run, name="bench-loop", daemon=True)
        with appliance:
            runner.start()
            deadline = time.monotonic() + 180.0
            while time.monotonic() < deadline and not all(
                    d.status().samples for d in appliance.devices.values()):
                time.sleep(0.2)
            time.sleep(min(5.0, args.seconds))  # past the devices' start-up
            writer = appliance.recorder._thread
            before = _phase(appliance, args.seconds, writer)
            appliance.published.submit([("command.record", math.ceil(args.seconds))])
            time.sleep(0.2)
            during = _phase(appliance, args.seconds, writer)
            status = appliance.recorder.counters()
            appliance.recorder.idle.wait(60.0)
            after = _phase(appliance, args.seconds, writer)
            appliance.stop()
            runner.join(timeout=30.0)
        files = sorted(Path(os.environ["STATE_DIRECTORY"], config.record.folder).glob("*.mcap"))
        size = files[-1].stat().st_size if files else 0
        steps = _steps_figures(files[-1]) if files and not args.no_replay else {}
    if saved is None:
        os.environ.pop("STATE_DIRECTORY")
    else:
        os.environ["STATE_DIRECTORY"] = saved
    load = os.getloadavg()[0]
    phases = {"without": before, "recording": during, "after": after}
    report = [f"daemon of {config.source} (outputs left out), {args.seconds:g} s per phase, "
              f"{'PNG' if args.png else 'raw'} images, lz4; machine load {load:.1f} on "
              f"{os.cpu_count()} CPUs; recording: {size / 1e6:.1f} MB, dropped "
              f"{status['record_dropped']}"]
    for name, got in phases.items():
        report.append(f"  {name:9s}: loop {got['rate_hz']:.2f} Hz ({got['ticks']} ticks), p99 "
                      f"tick {got['p99_tick_ms']:.1f} ms, worst {got['worst_tick_ms']:.1f} ms, "
                      f"overruns {got['overruns']}, this process {got['cpu_s_per_s']:.2f} CPU s/s,"
                      f" the recording's writer thread {got['writer_cpu_s_per_s']:.2f} CPU s/s")
    if steps:
        report.append("replay --steps of the recording (started by command: an estimator with "
                      "state differs until it has rebuilt it): " + "; ".join(
                          f"{name} {f['equal']}+{f['within']}/{f['steps']} equal+within, "
                          f"{f['differ']} differ, {f['missing']} not run"
                          for name, f in steps.items()))
    return {"phases": phases, "bytes": size, "dropped": status["record_dropped"], "steps": steps,
            "load_average": load, "report": report}


def _steps_figures(path: Path) -> dict[str, dict[str, Any]]:
    from appliance.recording.steps import replay_steps

    return {name: {"steps": f.steps, "equal": f.equal, "within": f.within, "differ": f.differ,
                   "missing": f.missing, "first_difference": f.first_difference}
            for name, f in replay_steps(path).items()}

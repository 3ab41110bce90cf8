"""The installer's page's cost and containment: the built-in site measured three times in one run,
with nobody looking, with a viewer on every device's stream and the page's event stream, and
under 200 idle connections, 20 slowloris clients and 3 viewers that never read (a fresh
``GET /api/status`` timed every half second). The clients run in a child process, so their own
CPU is not counted as the page's."""

from __future__ import annotations

import argparse
import contextlib
import multiprocessing
import socket
import statistics
import threading
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from appliance.daemon import Appliance
from appliance.harness.bench.appliance import load_config, measure, wall_offset_h

PHASES = ("quiet", "viewers", "attack")
WEB_THREADS = ("web-server", "web-encode")  # the page's threads (the encoder pool's prefix)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, default=None,
                        help="site config with [outputs.web] (default: the built-in simulated site)")
    parser.add_argument("--seconds", type=float, default=20.0, help="measured length of each phase (s)")
    parser.add_argument("--warmup", type=float, default=5.0, help="seconds run before measuring")
    parser.add_argument("--idle", type=int, default=200, help="idle connections in the attack")
    parser.add_argument("--slowloris", type=int, default=20, help="slow-header clients in the attack")
    parser.add_argument("--stalled", type=int, default=3, help="viewers that never read, in the attack")
    parser.add_argument("--wall-time", default=None, metavar="HH:MM",
                        help="run with the wall clock at this UTC time of day (daylight at the site)")


# ---- the clients (a child process) ------------------------------------------------------------
def _read_stream(url: str, stop: threading.Event, counts: dict[str, int], key: str) -> None:
    with contextlib.suppress(OSError), urllib.request.urlopen(url, timeout=30) as reply:
        while not stop.is_set():
            line = reply.readline()
            if not line:
                return
            if line.lower().startswith(b"content-length:"):
                length = int(line.split(b":")[1])
                reply.readline()
                reply.read(length)
                counts[key] = counts.get(key, 0) + 1


def _hold(port: int, stop: threading.Event, payload: bytes, drip: bytes, small_buffer: bool) -> None:
    """One connection kept open, reopened when the server closes it: ``payload`` once, then
    ``drip`` every 2 s (nothing: an idle client, or a viewer that never reads)."""
    while not stop.is_set():
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=5) as sock:
                if small_buffer:
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
                sock.sendall(payload)
                while not stop.wait(2.0):
                    if drip:
                        sock.sendall(drip)  # a closed connection raises: open another
        except OSError:
            stop.wait(0.2)


def clients(url: str, devices: list[str], mode: str, seconds: float, idle: int, slowloris: int,
            stalled: int, results: Any) -> None:
    """Run ``mode``'s clients for ``seconds``; put figures on ``results``."""
    stop = threading.Event()
    port = int(url.rstrip("/").rsplit(":", 1)[1])
    threads: list[threading.Thread] = []
    counts: dict[str, int] = {}
    latencies: list[float] = []
    if mode == "viewers":
        for device in devices:
            threads.append(threading.Thread(target=_read_stream, args=(f"{url}stream/{device}", stop,
                                                                       counts, device), daemon=True))
        threads.append(threading.Thread(target=_read_stream, args=(f"{url}events", stop, counts, "events"),
                                        daemon=True))
    if mode == "attack":
        jobs = [(b"", b"", False)] * idle + [(b"GET /api/status HTTP/1.1\r\nHost: x\r\n", b"X", False)] \
            * slowloris + [(f"GET /stream/{devices[0]}?quality=100 HTTP/1.1\r\nHost: x\r\n\r\n".encode(),
                            b"", True)] * stalled
        threads += [threading.Thread(target=_hold, args=(port, stop, *job), daemon=True) for job in jobs]
    for thread in threads:
        thread.start()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        t0 = time.perf_counter()
        try:
            with urllib.request.urlopen(f"{url}api/status", timeout=10) as reply:
                reply.read()
            latencies.append(time.perf_counter() - t0)
        except OSError:
            latencies.append(float("inf"))
        time.sleep(0.5)
    stop.set()
    results.put({"counts": counts, "status_s": latencies, "seconds": seconds})


@contextlib.contextmanager
def _clients_around(appliance: Appliance, mode: str, args: argparse.Namespace, total_s: float,
                    out: dict[str, Any]) -> Iterator[None]:
    web = next(o for o in appliance.outputs if type(o).__name__ == "WebOutput")
    context = multiprocessing.get_context("spawn")
    results = context.Queue()
    process = context.Process(target=clients, args=(web.url, list(appliance.devices), mode, total_s,
                                                    args.idle, args.slowloris, args.stalled, results),
                              daemon=True)
    process.start()
    try:
        yield
    finally:
        try:
            out.update(results.get(timeout=total_s + 60))
        finally:
            process.join(30)
            if process.is_alive():
                process.kill()
        out["site"] = {k: v for k, v in (web.site.counters() if web.site else {}).items()}


def _phase(args: argparse.Namespace, mode: str) -> dict[str, Any]:
    config = load_config(args.config, 0)
    if "web" not in config.outputs:
        raise SystemExit("bench web: the config has no [outputs.web]")
    clients_out: dict[str, Any] = {}
    offset = wall_offset_h(argparse.Namespace(wall_time=_seconds_of(args.wall_time), wall_offset_h=0.0))
    around = None if mode == "quiet" else (
        lambda appliance: _clients_around(appliance, mode, args, args.warmup + args.seconds, clients_out))
    figures = measure(config, args.seconds, args.warmup, offset * 3600.0, around)
    web_cores = sum(v for k, v in figures["cpu"]["threads_cores"].items() if k.startswith(WEB_THREADS))
    latencies = [t for t in clients_out.get("status_s", []) if t != float("inf")]
    return {
        "tick_rate_hz": figures["tick_rate_hz"], "p99_tick_ms": figures["p99_tick_ms"],
        "worst_tick_ms": figures["worst_tick_ms"], "overruns": figures["overruns"],
        "total_cores": figures["cpu"]["total_cores"], "web_threads_cores": web_cores,
        "web_threads": {k: v for k, v in figures["cpu"]["threads_cores"].items()
                        if k.startswith(WEB_THREADS)},
        "device_rates_hz": {k: d["rate_hz"] for k, d in figures["devices"].items()},
        "load_average": figures["cpu"]["load_average"][0],
        "frames_per_s": {k: v / clients_out["seconds"] for k, v in clients_out.get("counts", {}).items()
                         if k != "events"} if clients_out else {},
        "status_median_s": statistics.median(latencies) if latencies else None,
        "status_worst_s": max(clients_out.get("status_s", [0.0]), default=None) if clients_out else None,
        "status_failed": sum(t == float("inf") for t in clients_out.get("status_s", [])),
        "server": clients_out.get("site", {}),
    }


def _seconds_of(text: str | None) -> float | None:
    if text is None:
        return None
    hours, minutes = (int(part) for part in text.split(":"))
    return hours * 3600.0 + minutes * 60.0


def run(args: argparse.Namespace) -> dict[str, Any]:
    figures: dict[str, Any] = {"phases": {mode: _phase(args, mode) for mode in PHASES}}
    quiet, viewers = figures["phases"]["quiet"], figures["phases"]["viewers"]
    figures["page_cores"] = viewers["total_cores"] - quiet["total_cores"]
    figures["report"] = report(figures)
    return figures


def report(f: dict[str, Any]) -> list[str]:
    lines = [f"{'phase':8s} {'loop Hz':>8s} {'p99 ms':>7s} {'worst ms':>8s} {'cores':>6s} {'web thr':>7s} "
             f"{'status med/worst s':>19s}  frames/s per stream"]
    for mode, p in f["phases"].items():
        status = (f"{p['status_median_s']:.3f}/{p['status_worst_s']:.3f}" if p["status_median_s"] is not None
                  else "--")
        streams = ", ".join(f"{k} {v:.1f}" for k, v in p["frames_per_s"].items()) or "--"
        lines.append(f"{mode:8s} {p['tick_rate_hz']:8.2f} {p['p99_tick_ms']:7.1f} {p['worst_tick_ms']:8.1f} "
                     f"{p['total_cores']:6.2f} {p['web_threads_cores']:7.3f} {status:>19s}  {streams}"
                     + (f"  (status failed {p['status_failed']})" if p["status_failed"] else ""))
    lines.append(f"the page's cost with a viewer on every stream: {f['page_cores']:+.3f} cores over nobody "
                 f"looking (its own threads {f['phases']['viewers']['web_threads_cores']:.3f}); load average "
                 f"{f['phases']['viewers']['load_average']:.2f} (other work makes these noisy)")
    lines.append(f"the page's threads with viewers (cores): {f['phases']['viewers']['web_threads']}")
    rates = f["phases"]["viewers"]["device_rates_hz"]
    lines.append("the devices delivered meanwhile (samples/s; a tracker's records): "
                 + ", ".join(f"{k} {v:.1f}" for k, v in rates.items()))
    lines.append(f"attack server counters: {f['phases']['attack']['server']}")
    return lines

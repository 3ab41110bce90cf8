"""Fleet figures: N simulated edge nodes publishing Sparkplug B through a local Mosquitto.

Each node is the real ``[outputs.mqtt]`` output (its bridge, points, on-disk store, paho
session and Sparkplug encoding), fed a synthetic tick of a scene_stats site (system block and
one estimator block, values changing every tick) at ``--tick-hz``, publishing every
``--interval`` s: an NDATA and a DDATA per node and interval, as a real site does. Nodes run in
``--procs`` child processes (``--worker``); a subscriber in this process hears every DDATA.

Per fleet size: messages/s heard; end-to-end latency p50/p99 = time heard - the tick's wall
time (``publish`` called; same machine clock, includes waiting for the publisher thread, the
broker and the subscriber); CPU (user+sys) of the broker, of all publisher processes and of the
subscriber, as % of one core, over the measured seconds. Everything shares the machine's cores
(2 here, with other work): figures are pessimistic and loaded.
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

CLK_TCK = os.sysconf("SC_CLK_TCK")
# paho-mqtt (1.6 and 2.x) waits in select(), which takes file descriptors below 1024 only; a node holds
# about six (socket, paho's wake-up pair, the SQLite file and its WAL/SHM)
NODES_PER_PROCESS = 120


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--nodes", default="10,100,300", help="fleet sizes, comma separated")
    parser.add_argument("--seconds", type=float, default=10.0, help="measured seconds per size")
    parser.add_argument("--interval", type=float, default=1.0, help="seconds between a node's data")
    parser.add_argument("--tick-hz", type=float, default=5.0, help="synthetic loop ticks per second")
    parser.add_argument("--procs", type=int, default=0,
                        help=f"publisher processes (0: one per {NODES_PER_PROCESS} nodes, at least 2)")
    parser.add_argument("--worker", nargs=3, metavar=("PORT", "FIRST", "COUNT"), help=argparse.SUPPRESS)


def _cpu_s(pid: int) -> float:
    """user + sys seconds of a process so far (from /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def _broker(directory: Path) -> tuple[subprocess.Popen[bytes], int]:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    config = directory / "mosquitto.conf"
    lines = [f"listener {port} 127.0.0.1", "allow_anonymous true", "persistence false",
             "max_queued_messages 100000"] + (["user root"] if os.geteuid() == 0 else [])
    config.write_text("\n".join(lines) + "\n")
    binary = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
    process = subprocess.Popen([binary, "-c", str(config)], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), 0.2):
                return process, port
        except OSError:
            time.sleep(0.05)
    process.kill()
    raise RuntimeError("mosquitto did not start (apt-get install mosquitto)")


class Listener:
    """A paho subscriber recording (arrival time, payload timestamp) of every DDATA."""

    def __init__(self, port: int) -> None:
        import paho.mqtt.client as mqtt

        from appliance.outputs import sparkplug

        self.arrivals: list[tuple[float, float]] = []
        self.lock = threading.Lock()
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="bench-fleet-listener",
                                  clean_session=True)

        def heard(_c: Any, _u: Any, message: Any) -> None:
            now = time.time()
            decoded = sparkplug.decode(message.topic, message.payload)
            with self.lock:
                self.arrivals.append((now, (decoded.timestamp or 0) / 1000.0))

        subscribed = threading.Event()
        self.client.on_message = heard
        self.client.on_connect = lambda c, u, f, rc, p: c.subscribe("spBv1.0/bench/DDATA/#", qos=1)
        self.client.on_subscribe = lambda *a: subscribed.set()
        self.client.connect("127.0.0.1", port, keepalive=30)
        self.client.loop_start()
        if not subscribed.wait(10):
            raise RuntimeError("the bench subscriber did not subscribe")

    def take(self) -> list[tuple[float, float]]:
        with self.lock:
            got, self.arrivals = self.arrivals, []
        return got

    def close(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()


def run(args: argparse.Namespace) -> dict[str, Any]:
    if args.worker:
        return _worker(args)
    sizes = [int(n) for n in str(args.nodes).split(",") if n.strip()]
    previous = signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # finally: runs then
    directory = Path(tempfile.mkdtemp(prefix="bench-fleet-"))
    broker: subprocess.Popen[bytes] | None = None
    listener: Listener | None = None
    rows = []
    try:
        broker, port = _broker(directory)
        listener = Listener(port)
        for size in sizes:
            rows.append(_phase(size, port, broker.pid, listener, directory, args))
            print(_row_text(rows[-1]), file=sys.stderr, flush=True)
    finally:
        if listener is not None:
            listener.close()
        if broker is not None:
            broker.terminate()
            broker.wait(timeout=10)
        shutil.rmtree(directory, ignore_errors=True)
        signal.signal(signal.SIGTERM, previous)
    header = ("nodes  msgs/s heard (expected)  latency p50 ms  p99 ms  broker CPU %  "
              "publishers CPU %  subscriber CPU %")
    report = [f"machine: {os.cpu_count()} cores shared with other work; Mosquitto "
              f"{_mosquitto_version()}; one NDATA + one DDATA per node every {args.interval:g} s; "
              f"{args.procs or f'one publisher process per {NODES_PER_PROCESS} nodes (at least 2)'}"
              f" publisher processes; {args.seconds:g} s measured per size",
              header] + [_row_text(r) for r in rows]
    return {"rows": rows, "report": report}


def _mosquitto_version() -> str:
    binary = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
    out = subprocess.run([binary, "-h"], capture_output=True, text=True, check=False).stdout
    return out.split("version", 1)[1].split()[0] if "version" in out else "?"


def _row_text(row: dict[str, Any]) -> str:
    return (f"{row['nodes']:>5}  {row['heard_per_s']:>8.1f} ({row['expected_per_s']:>6.1f})     "
            f"{row['latency_p50_ms']:>10.1f}  {row['latency_p99_ms']:>6.1f}  "
            f"{row['broker_cpu_pct']:>12.1f}  {row['publishers_cpu_pct']:>16.1f}  "
            f"{row['subscriber_cpu_pct']:>16.1f}" + (f"  ({row['problem']})" if row["problem"] else ""))


def _phase(size: int, port: int, broker_pid: int, listener: Listener, directory: Path,
           args: argparse.Namespace) -> dict[str, Any]:
    procs = args.procs or max(2, -(-size // NODES_PER_PROCESS))
    procs = max(1, min(procs, size))
    shares = [size // procs + (1 if i < size % procs else 0) for i in range(procs)]
    env = {**os.environ, "FIELDSENSE_BENCH_SECONDS": str(args.seconds + 30),
           "FIELDSENSE_BENCH_BUFFER": str(directory / f"buf-{size}"),
           "FIELDSENSE_BENCH_INTERVAL": str(args.interval), "FIELDSENSE_BENCH_TICK": str(args.tick_hz)}
    workers: list[subprocess.Popen[str]] = []
    try:
        for index, share in enumerate(shares):
            workers.append(subprocess.Popen(
                [sys.executable, "-m", "appliance.cli", "bench", "fleet", "--worker", str(port),
                 str(sum(shares[:index])), str(share)], stdout=subprocess.PIPE,
                stdin=subprocess.PIPE, env=env, text=True))
        return _measure(size, procs, broker_pid, listener, workers, args)
    finally:
        _stop_workers(workers)


def _measure(size: int, procs: int, broker_pid: int, listener: Listener,
             workers: list[subprocess.Popen[str]], args: argparse.Namespace) -> dict[str, Any]:
    failed = ""
    for worker in workers:  # each says "ready" once all its nodes are connected
        line = worker.stdout.readline()  # type: ignore[union-attr]  # started with stdout=PIPE
        if not line.startswith("ready"):
            failed = line.strip() or "a worker exited"
    if failed:  # measured anyway: the row says so
        print(f"fleet of {size}: {failed}", file=sys.stderr, flush=True)
    time.sleep(2 * args.interval)  # let births pass and data settle
    listener.take()
    start_wall, start = time.monotonic(), os.times()
    cpu0 = {"broker": _cpu_s(broker_pid), "pub": sum(_cpu_s(w.pid) for w in workers)}
    time.sleep(args.seconds)
    cpu1 = {"broker": _cpu_s(broker_pid), "pub": sum(_cpu_s(w.pid) for w in workers)}
    end = os.times()
    elapsed = time.monotonic() - start_wall
    arrivals = listener.take()
    latency = np.array([(heard - stamp) * 1000.0 for heard, stamp in arrivals]) if arrivals \
        else np.array([np.nan])
    own = (end.user - start.user) + (end.system - start.system)
    # DDATA heard, and NDATA as many
    return {"nodes": size, "processes": procs, "heard_per_s": 2 * len(arrivals) / elapsed,
            "expected_per_s": 2 * size / args.interval,
            "latency_p50_ms": float(np.percentile(latency, 50)),
            "latency_p99_ms": float(np.percentile(latency, 99)),
            "broker_cpu_pct": 100 * (cpu1["broker"] - cpu0["broker"]) / elapsed,
            "publishers_cpu_pct": 100 * (cpu1["pub"] - cpu0["pub"]) / elapsed,
            "subscriber_cpu_pct": 100 * own / elapsed, "ddata_heard": len(arrivals),
            "problem": failed}


def _stop_workers(workers: list[subprocess.Popen[str]]) -> None:
    """Close their stdin (the signal to stop), wait, kill what does not stop: none is left."""
    for worker in workers:
        if worker.stdin is not None:
            worker.stdin.close()
    for worker in workers:
        try:
            worker.wait(timeout=60)
        except subprocess.TimeoutExpired:
            worker.kill()
            worker.wait()
        if worker.stdout is not None:
            worker.stdout.close()


def _worker(args: argparse.Namespace) -> dict[str, Any]:
    """Child process: COUNT nodes named site<FIRST..>, ticking until stdin closes."""
    from appliance.estimator import Result, Status
    from appliance.estimators.scene_stats import SceneStats
    from appliance.outputs.base import ApplianceInfo
    from appliance.outputs.mqtt import MqttConfig, MqttOutput
    from appliance.snapshot import ApplianceState, EstimatorStats, Snapshot, SystemStatus
    from drivers.base import DeviceState, DeviceStatus
    from drivers.samples import DeviceKind

    port, first, count = (int(v) for v in args.worker)
    interval = float(os.environ["FIELDSENSE_BENCH_INTERVAL"])
    tick_hz = float(os.environ["FIELDSENSE_BENCH_TICK"])
    buffer = os.environ["FIELDSENSE_BENCH_BUFFER"]
    config = MqttConfig(url=f"mqtt://127.0.0.1:{port}", group_id="bench", interval_s=interval,
                        buffer_dir=buffer, reconnect_min_s=0.5, reconnect_max_s=5.0)
    nodes = []
    for index in range(first, first + count):
        info = ApplianceInfo({"scene_stats": ("scene_stats", SceneStats.outputs)}, ("cam",),
                             SimpleNamespace(site=SimpleNamespace(name=f"site{index:05d}"),
                                             outputs={}))
        nodes.append(MqttOutput(config, info))
    rng = np.random.default_rng(first)
    device = DeviceStatus("cam", "sim://testcard", DeviceKind.CAMERA, DeviceState.OK, 0, 0, 0, "",
                          0.0)
    t0 = time.monotonic()

    def snapshot(tick: int) -> Snapshot:
        now = time.time()
        stats = EstimatorStats("scene_stats", True, tick, 0, 1.0, 1.0, 2.0, Status.VALID)
        system = SystemStatus(ApplianceState.RUNNING, tick, time.monotonic() - t0, tick_hz,
                              tick_hz, 3.0, 2.5, 0.5, 0, 0, 0, (device,), (stats,))
        values = {spec.name: float(rng.uniform(spec.low, spec.high)) if spec.dtype == "float32"
                  else int(rng.integers(spec.low, min(spec.high, 1000) + 1))
                  for spec in SceneStats.outputs}
        result = Result(values, Status.VALID, 0.9, now)
        return Snapshot(tick, now, system, {"scene_stats": result}, {"scene_stats": result})

    for node in nodes:
        node.publish(snapshot(0))  # first values: the sessions connect once they have them
        node.start()
    deadline = time.monotonic() + 60
    while not all(n.publisher.connected for n in nodes) and time.monotonic() < deadline:
        time.sleep(0.05)
    up = sum(n.publisher.connected for n in nodes)
    print("ready" if up == len(nodes) else f"{up} of {len(nodes)} nodes connected after 60 s",
          flush=True)
    logging.getLogger("fieldsense.output.mqtt").setLevel(logging.CRITICAL)  # the row says it
    stop = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
    tick, due = 1, time.monotonic()
    limit = time.monotonic() + float(os.environ["FIELDSENSE_BENCH_SECONDS"])
    while not stop.is_set() and time.monotonic() < limit:
        shot = snapshot(tick)
        for node in nodes:
            node.publish(shot)
        tick += 1
        due += 1.0 / tick_hz
        stop.wait(max(0.0, due - time.monotonic()))
    for node in nodes:  # all stop at once, then each is waited for
        node._stop.set()
    for node in nodes:
        node.close()
    return {"report": [], "nodes": count}

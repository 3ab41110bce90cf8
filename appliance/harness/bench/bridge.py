"""Modbus bridge figures: the loop's tick rate and p99 tick time with N TCP clients polling a
full estimator block (ratio to no clients), and the latency from a result being published to a
client reading it.

The appliance (30 Hz loop, scene_stats on sim://testcard every tick, Modbus TCP on a free
port) runs in this process; the clients run in a child process (``--worker``), as remote PLCs
would not share the appliance's interpreter. Both share the machine's cores, which makes the
figures pessimistic. Latency: a probe client polls the block every ``--probe-ms``; for each new
``sequence`` it sees, latency = time it first read it - time ``publish`` was called for that
tick (CLOCK_MONOTONIC, shared by both processes); it includes up to one probe period.

Then hostile clients, ``--hostile-seconds`` each (0: none): pipelining, bursts that leave,
slowloris, an idle horde and a TLS handshake flood, with the server's connection limit at 16.
Meanwhile an honest client polls the scene_stats block at 5 Hz from its own address and opens a
fresh connection every second (TLS flood: a fresh TLS connection with a client certificate).
Figures per attack: the honest client's round trip p50/p99 and failures, fresh connections
served, the most connections in use, the daemon's RSS (peak and after), the loop rate.
Attackers and the honest client run in a child process (``--hostile``).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import ssl
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from appliance import config as config_module
from appliance.daemon import Appliance
from appliance.harness.memory import rss_mb

CONFIG = """
[site]
name = "bench-bridge"
[loop]
rate_hz = {rate}
[devices.cam]
url = "sim://testcard?seed=1&fps=30"
[estimators.scene_stats]
camera = "cam"
rate_hz = {rate}
[outputs.modbus_tcp]
port = 0
max_connections = 64
"""
ATTACKS = ("pipelining", "burst", "slowloris", "idle", "tls-handshake")
LIMIT = 16  # max_connections during the hostile phases (the default)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=10.0, help="length of each phase (s)")
    parser.add_argument("--clients", type=int, default=20, help="polling clients")
    parser.add_argument("--poll-hz", type=float, default=10.0, help="reads per second per client")
    parser.add_argument("--rate", type=float, default=30.0, help="loop rate (Hz)")
    parser.add_argument("--repeats", type=int, default=3, help="no-client / client phase pairs")
    parser.add_argument("--probe-ms", type=float, default=2.0, help="latency probe period (ms)")
    parser.add_argument("--hostile-seconds", type=float, default=10.0,
                        help="length of each hostile-client phase (s; 0: none)")


def _timed(method: Any, times: list[float]) -> Any:
    def timed(snapshot: Any) -> None:
        t0 = time.perf_counter()
        method(snapshot)
        times.append(time.perf_counter() - t0)
    return timed


def _ms(values: Any, q: float) -> float:
    data = np.asarray(list(values), dtype=float)
    return float(np.percentile(data, q) * 1e3) if data.size else float("nan")


def _phase(appliance: Appliance, seconds: float) -> dict[str, float]:
    loop = appliance.loop
    executed0, t0 = loop.executed, time.monotonic()
    time.sleep(seconds)
    executed, elapsed = loop.executed - executed0, time.monotonic() - t0
    ticks = list(loop.tick_times)[-min(executed, len(loop.tick_times)):]
    return {"rate_hz": executed / elapsed, "p99_tick_ms": _ms(ticks, 99),
            "median_tick_ms": _ms(ticks, 50), "ticks": executed, "elapsed_s": elapsed,
            "tick_s": ticks}


def _pooled(phases: list[dict[str, Any]]) -> dict[str, Any]:
    """Phases of one kind taken together: rate over all their time, percentiles of all ticks."""
    ticks = [t for phase in phases for t in phase["tick_s"]]
    executed = sum(phase["ticks"] for phase in phases)
    return {"rate_hz": executed / sum(phase["elapsed_s"] for phase in phases),
            "p99_tick_ms": _ms(ticks, 99), "median_tick_ms": _ms(ticks, 50), "ticks": executed,
            "per_phase_p99_ms": [phase["p99_tick_ms"] for phase in phases]}


def _loaded_phase(appliance: Appliance, port: int, args: argparse.Namespace, clients: int,
                  probe_ms: float) -> tuple[dict[str, float], dict[str, Any]]:
    """Run the worker (``clients`` pollers and a probe every ``probe_ms``; -1: back to back)."""
    command = [sys.executable, "-m", "appliance.harness.bench.bridge", "--worker", str(port),
               str(clients), str(args.poll_hz), str(args.seconds), str(probe_ms)]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    try:
        time.sleep(1.0)  # connections up
        figures = _phase(appliance, args.seconds - 1.5)
        out, _ = process.communicate(timeout=args.seconds + 60)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    return figures, json.loads(out)


def make_pki(directory: Path) -> dict[str, Path] | None:
    """A CA, a server and a client certificate made with the openssl CLI (None without it)."""
    def openssl(*args: str) -> None:
        subprocess.run(["openssl", *args], cwd=directory, check=True, capture_output=True,
                       timeout=60)

    curve = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")
    try:
        openssl("req", "-x509", *curve, "-keyout", "ca.key", "-out", "ca.pem", "-days", "2",
                "-subj", "/CN=bench-ca")
        for name, usage in (("server", "serverAuth"), ("client", "clientAuth")):
            openssl("req", *curve, "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj",
                    f"/CN={name}")
            (directory / f"{name}.ext").write_text(f"extendedKeyUsage={usage}\n")
            openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
                    "-CAcreateserial", "-out", f"{name}.pem", "-days", "2", "-extfile",
                    f"{name}.ext")
    except (OSError, subprocess.SubprocessError):
        return None
    return {n: directory / n for n in ("ca.pem", "server.pem", "server.key", "client.pem",
                                       "client.key")}


def run_attack(appliance: Any, servers: list[Any], attack: str, tcp_port: int, tls_port: int,
               pki: Path | None, seconds: float) -> dict[str, Any]:
    """One hostile phase; the gates of ``servers`` are sampled every 50 ms."""
    for server in servers:
        server.gate.max_connections = LIMIT
    command = [sys.executable, "-m", "appliance.harness.bench.bridge", "--hostile", attack, str(tcp_port),
               str(tls_port), str(pki or ""), str(seconds)]
    rss0, most, peak = rss_mb() or 0.0, 0, 0.0
    executed0, t0 = appliance.loop.executed, time.monotonic()
    process = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    while process.poll() is None:
        most = max(most, max(s.gate.active for s in servers))
        peak = max(peak, rss_mb() or 0.0)
        time.sleep(0.05)
    rate = (appliance.loop.executed - executed0) / (time.monotonic() - t0)
    out = json.loads(process.stdout.read() if process.stdout else "{}")
    time.sleep(1.0)
    return {**out, "attack": attack, "most_connections": most, "rss_before_mb": rss0,
            "rss_peak_mb": peak, "rss_after_mb": rss_mb() or 0.0, "loop_rate_hz": rate,
            "slots_after": max(s.gate.active for s in servers)}


def report_line(f: dict[str, Any]) -> str:
    return (f"{f['attack']:>13}: honest client p50 {f['rtt_median_ms']:.1f} ms, p99 "
            f"{f['rtt_p99_ms']:.1f} ms, {f['failures']} of {f['reads'] + f['failures']} reads "
            f"failed; fresh connections served {f['fresh_served']}/{f['fresh_tried']}; at most "
            f"{f['most_connections']} connections (limit {LIMIT}), {f['slots_after']} after; RSS "
            f"{f['rss_before_mb']:.0f} -> peak {f['rss_peak_mb']:.0f} -> {f['rss_after_mb']:.0f} MB;"
            f" loop {f['loop_rate_hz']:.2f} ticks/s; attacker {f['attacker']}")


def temporary_pki() -> tuple[tempfile.TemporaryDirectory[str], dict[str, Path] | None]:
    directory = tempfile.TemporaryDirectory(prefix="fieldsense-bench-pki-")
    return directory, make_pki(Path(directory.name))


TLS = """
[outputs.modbus_tls]
port = 0
cert = "{cert}"
key = "{key}"
ca = "{ca}"
"""


def run(args: argparse.Namespace) -> dict[str, Any]:
    pki_dir, pki = temporary_pki()
    with pki_dir:
        return _run(args, pki)


def _run(args: argparse.Namespace, pki: dict[str, Any] | None) -> dict[str, Any]:
    tls = TLS.format(cert=pki["server.pem"], key=pki["server.key"], ca=pki["ca.pem"]) if pki else ""
    config = config_module.loads(CONFIG.format(rate=args.rate) + tls, source="bench")
    published: dict[int, float] = {}
    with Appliance(config) as appliance:
        server = next(o for o in appliance.outputs if type(o).__name__ == "ModbusTcpOutput")
        server.bridge.publish_hook = lambda s: published.setdefault(s.system.ticks_run & 0xFFFF,
                                                                    time.monotonic())
        publish_times: list[float] = []
        server.publish = _timed(server.publish, publish_times)  # what the loop pays per tick
        thread = threading.Thread(target=appliance.run, name="bench-loop", daemon=True)
        thread.start()
        try:
            port = server.address[1]
            time.sleep(2.0)
            idles, loads, polls = [], [], []
            for _ in range(args.repeats):  # alternate, so the machine's other load hits both
                idles.append(_phase(appliance, args.seconds))
                loaded_phase, poll = _loaded_phase(appliance, port, args, args.clients, 0)
                loads.append(loaded_phase)
                polls.append(poll)
            idle, loaded = _pooled(idles), _pooled(loads)
            clients = {"reads": sum(p["reads"] for p in polls),
                       "reads_per_s": sum(p["reads_per_s"] for p in polls) / len(polls),
                       "errors": sum(p["errors"] for p in polls),
                       "rtt_median_ms": float(np.median([p["rtt_median_ms"] for p in polls])),
                       "rtt_p99_ms": max(p["rtt_p99_ms"] for p in polls)}
            gate = server.gate
            limit, total = gate.max_requests_per_s, gate.max_total_requests_per_s
            gate.max_requests_per_s = gate.max_total_requests_per_s = 0.0  # the probe polls fast
            published.clear()
            probed, probe = _loaded_phase(appliance, port, args, args.clients, args.probe_ms)
            flood_free, flood_free_client = _loaded_phase(appliance, port, args, 0, -1)
            gate.max_requests_per_s, gate.max_total_requests_per_s = limit, total
            flood, flood_client = _loaded_phase(appliance, port, args, 0, -1)
            attacks = _hostile_phases(appliance, args, pki)
        finally:
            appliance.stop()
            thread.join(timeout=10)
        encode_times = []
        for _ in range(200):
            t0 = time.perf_counter()
            server.bridge.encoder.image(server.bridge.state)
            encode_times.append(time.perf_counter() - t0)
    latencies = [seen - published[seq] for seq, seen in probe["first_seen"][1:]  # 1st: mid-tick
                 if seq in published and seen >= published[seq]]
    latency = {"median_ms": _ms(latencies, 50), "p99_ms": _ms(latencies, 99),
               "samples": len(latencies)}
    report = [
        f"machine: {os.cpu_count()} cores (shared); loop {args.rate:g} Hz with scene_stats on "
        f"sim://testcard; phases of {args.seconds:g} s, no-client and client phases alternated "
        f"{args.repeats} times",
        f"no clients: {idle['rate_hz']:.2f} ticks/s, p99 tick {idle['p99_tick_ms']:.2f} ms "
        f"(median {idle['median_tick_ms']:.2f} ms) over {idle['ticks']} ticks; per phase p99 "
        + ", ".join(f"{v:.2f}" for v in idle["per_phase_p99_ms"]) + " ms",
        f"{args.clients} clients x {args.poll_hz:g} Hz reading the 16-register scene_stats block: "
        f"{loaded['rate_hz']:.2f} ticks/s, p99 tick {loaded['p99_tick_ms']:.2f} ms over "
        f"{loaded['ticks']} ticks (per phase "
        + ", ".join(f"{v:.2f}" for v in loaded["per_phase_p99_ms"]) + " ms); ratios "
        f"rate {loaded['rate_hz'] / idle['rate_hz']:.3f}, p99 tick "
        f"{loaded['p99_tick_ms'] / idle['p99_tick_ms']:.2f}",
        f"clients: {clients['reads']} reads ({clients['reads_per_s']:.0f}/s), {clients['errors']} "
        f"errors, round trip median {clients['rtt_median_ms']:.2f} ms p99 {clients['rtt_p99_ms']:.2f} ms",
        f"publish -> readable (probe every {args.probe_ms:g} ms, alongside the {args.clients} "
        f"clients): median {latency['median_ms']:.2f} ms, p99 {latency['p99_ms']:.2f} ms "
        f"over {latency['samples']} results; loop then {probed['rate_hz']:.2f} ticks/s, "
        f"p99 tick {probed['p99_tick_ms']:.2f} ms",
        f"cost per tick: publish() in the loop thread median {_ms(publish_times, 50) * 1e3:.0f} us, "
        f"p99 {_ms(publish_times, 99) * 1e3:.0f} us; register image encoding (server thread, "
        f"once per tick read) median {_ms(encode_times, 50) * 1e3:.0f} us",
        f"one client flooding back to back, no rate limit: {flood_free_client['reads_per_s']:.0f} "
        f"reads/s served; loop {flood_free['rate_hz']:.2f} ticks/s, p99 tick "
        f"{flood_free['p99_tick_ms']:.2f} ms",
        f"the same flood with max_requests_per_s = {limit:g} (total {total:g}): "
        f"{flood_client['reads_per_s']:.0f} reads/s served; loop {flood['rate_hz']:.2f} ticks/s, "
        f"p99 tick {flood['p99_tick_ms']:.2f} ms",
    ]
    if attacks:
        report.append(f"hostile clients, {args.hostile_seconds:g} s each, max_connections "
                      f"{LIMIT}, honest client polling 5 Hz from its own address:")
        report += ["  " + report_line(a) for a in attacks]
    for phase in (probed, flood_free, flood):
        phase.pop("tick_s")
    return {"idle": idle, "loaded": loaded, "clients": clients, "probed": probed,
            "flood_unlimited": {**flood_free, "reads_per_s": flood_free_client["reads_per_s"]},
            "flood_limited": {**flood, "reads_per_s": flood_client["reads_per_s"]},
            "latency": latency, "rate_ratio": loaded["rate_hz"] / idle["rate_hz"],
            "hostile": attacks,
            "p99_ratio": loaded["p99_tick_ms"] / idle["p99_tick_ms"], "report": report}


def _hostile_phases(appliance: Appliance, args: argparse.Namespace,
                    pki: dict[str, Any] | None) -> list[dict[str, Any]]:
    if args.hostile_seconds <= 0:
        return []
    servers = [o for o in appliance.outputs if type(o).__name__ in ("ModbusTcpOutput",
                                                                     "ModbusTlsOutput")]
    tcp = next(o for o in servers if type(o).__name__ == "ModbusTcpOutput").address[1]
    tls = next((o.address[1] for o in servers if type(o).__name__ == "ModbusTlsOutput"), 0)
    folder = next(iter(pki.values())).parent if pki else None
    return [run_attack(appliance, servers, attack, tcp, tls, folder, args.hostile_seconds)
            for attack in ATTACKS if tls or attack != "tls-handshake"]


async def _poll(port: int, period: float, phase: float, end: float, rtts: list[float],
                errors: list[int], seen: dict[int, float] | None) -> None:
    from pymodbus.client import AsyncModbusTcpClient

    client = AsyncModbusTcpClient("127.0.0.1", port=port, timeout=2, retries=0)
    await client.connect()
    due = time.monotonic() + phase  # clients spread over the period, as independent PLCs are
    await asyncio.sleep(phase)
    try:
        while time.monotonic() < end:
            t0 = time.monotonic()
            try:
                reply = await client.read_input_registers(100, count=16, device_id=1)
                now = time.monotonic()
                if reply.isError():
                    errors.append(1)
                else:
                    rtts.append(now - t0)
                    if seen is not None:
                        seen.setdefault(reply.registers[5], now)
            except Exception:  # a failed read is counted, the poller goes on
                errors.append(1)
            due = max(due + period, time.monotonic() - 1.0)  # a slow server is not caught up
            await asyncio.sleep(max(0.0, due - time.monotonic()))
    finally:
        client.close()


async def _worker(port: int, clients: int, hz: float, seconds: float, probe_ms: float) -> dict:
    end = time.monotonic() + seconds
    rtts: list[float] = []
    errors: list[int] = []
    seen: dict[int, float] = {}
    tasks = [_poll(port, 1.0 / hz, i / (hz * clients), end, rtts, errors, None)
             for i in range(clients)]
    if probe_ms > 0:
        tasks.append(_poll(port, probe_ms / 1e3, 0.0, end, [], errors, seen))
    flood: list[float] = []
    if probe_ms < 0:
        tasks.append(_poll(port, 0.0, 0.0, end, flood, errors, None))
    await asyncio.gather(*tasks)
    rtts = rtts or flood
    return {"reads": len(rtts), "reads_per_s": len(rtts) / seconds, "errors": len(errors),
            "rtt_median_ms": _ms(rtts, 50), "rtt_p99_ms": _ms(rtts, 99),
            "first_seen": sorted(seen.items(), key=lambda item: item[1])}


# ---- the hostile phases' child process: the attacker and the honest client

def _honest(port: int, end: float, rtts: list[float], failures: list[int]) -> None:
    from pymodbus.client import ModbusTcpClient

    client = ModbusTcpClient("127.0.0.1", port=port, timeout=2.0, retries=0,
                             source_address=("127.0.0.9", 0))
    client.connect()
    due = time.monotonic()
    while time.monotonic() < end:
        began = time.monotonic()
        try:
            reply = client.read_input_registers(100, count=16, device_id=1)
            if reply.isError():
                failures.append(1)
            else:
                rtts.append(time.monotonic() - began)
        except Exception:  # a failed read is counted; reconnect and go on
            failures.append(1)
            client.close()
            client.connect()
        due += 0.2
        time.sleep(max(0.0, due - time.monotonic()))
    client.close()


def _fresh(port: int, pki: str, tls: bool) -> bool:
    """One fresh connection reads one register (TLS with a client certificate)."""
    import socket

    request = bytes.fromhex("000100000006010400010001")
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=2.0,
                                      source_address=("127.0.0.10", 0)) as raw:
            sock: Any = raw
            if tls:
                context = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
                context.check_hostname = False
                context.load_verify_locations(f"{pki}/ca.pem")
                context.load_cert_chain(f"{pki}/client.pem", f"{pki}/client.key")
                sock = context.wrap_socket(raw)
            sock.sendall(request)
            return len(sock.recv(64)) == 11
    except (OSError, ssl.SSLError):
        return False


def hostile_child(attack: str, tcp_port: int, tls_port: int, pki: str, seconds: float) -> dict[str, Any]:
    from simulator import hostile

    kinds = {"pipelining": (hostile.Pipeliner, {"batch": 200}),
             "burst": (hostile.Burst, {"clients": 4}),
             "slowloris": (hostile.Slowloris, {"connections": 16, "interval_s": 0.8}),
             "idle": (hostile.IdleHorde, {"connections": 200}),
             "tls-handshake": (hostile.HandshakeFlood, {"connections": 1500})}
    make, options = kinds[attack]
    tls = attack == "tls-handshake"
    attacker = make("127.0.0.1", tls_port if tls else tcp_port, seconds, "127.0.0.3", 1, **options)
    end = time.monotonic() + seconds
    rtts: list[float] = []
    failures: list[int] = []
    honest = threading.Thread(target=_honest, args=(tcp_port, end, rtts, failures), daemon=True)
    attacker.start()
    honest.start()
    tried = served = 0
    time.sleep(1.0)
    while time.monotonic() < end - 0.5:
        tried += 1
        served += _fresh(tls_port if tls else tcp_port, pki, tls)
        time.sleep(1.0)
    honest.join()
    attacker.join()
    data = np.asarray(rtts) * 1e3
    return {"reads": len(rtts), "failures": len(failures),
            "rtt_median_ms": float(np.median(data)) if data.size else float("nan"),
            "rtt_p99_ms": float(np.percentile(data, 99)) if data.size else float("nan"),
            "fresh_tried": tried, "fresh_served": served, "attacker": attacker.figures}


if __name__ == "__main__" and sys.argv[1:2] == ["--worker"]:
    port_, clients_, hz_, seconds_, probe_ = sys.argv[2:7]
    result = asyncio.run(_worker(int(port_), int(clients_), float(hz_), float(seconds_),
                                 float(probe_)))
    print(json.dumps(result))
elif __name__ == "__main__" and sys.argv[1:2] == ["--hostile"]:
    name_, tcp_, tls_, pki_, seconds_ = sys.argv[2:7]
    print(json.dumps(hostile_child(name_, int(tcp_), int(tls_), pki_, float(seconds_))))

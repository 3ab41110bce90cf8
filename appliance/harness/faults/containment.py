"""Containment faults on the real clock (``fieldsense bench faults``, its containment section):
what a hostile client or a careless installer does to the outputs, with the loop's figures
while it happens.

- OPC UA: one client declares a 4 GiB Hello and streams zeros for ``attack_s``; another opens
  1,100 connections; the loop's rate and the memory of all the daemon's processes meanwhile, and
  whether an honest client is still served.
- Modbus RTU: the serial port (a socat pty pair) vanishes and returns; seconds until it answers.
- MQTT spool on a full disk (a 192 KiB tmpfs): records stored against rows in the file.
- SIGTERM 0.3 s after ``fieldsense run`` starts, five times: exit codes and tracebacks.

Each part needs its tools (socat, mbpoll, mount); one that cannot run says why and is skipped.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import re
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from appliance import config as config_module
from appliance.daemon import Appliance
from appliance.harness.memory import family_rss_mb

SITE = """
[site]
name = "containment"
[loop]
rate_hz = 30.0
[devices.cam]
url = "sim://testcard?seed=1&fps=30&width=320&height=240"
[estimators.scene_stats]
camera = "cam"
rate_hz = 30.0
"""


@contextlib.contextmanager
def _running(text: str) -> Iterator[Appliance]:
    appliance = Appliance(config_module.loads(SITE + text, source="containment"))
    thread = threading.Thread(target=appliance.run, name="containment-loop", daemon=True)
    try:
        appliance.start()
        thread.start()
        yield appliance
    finally:
        appliance.stop()
        thread.join(timeout=10.0)
        appliance.close()


def _loop_during(appliance: Appliance, seconds: float,
                 attack: Callable[[threading.Event], None]) -> dict[str, Any]:
    """Run ``attack`` in a thread for ``seconds``; the loop's rate per second and memory growth."""
    loop, stop = appliance.loop, threading.Event()
    rss0 = family_rss_mb()
    worker = threading.Thread(target=attack, args=(stop,), daemon=True)
    worker.start()
    rates, peak = [], rss0
    for _ in range(int(seconds)):
        ticks, t0 = loop.executed, time.perf_counter()
        time.sleep(1.0)
        rates.append((loop.executed - ticks) / (time.perf_counter() - t0))
        peak = max(peak, family_rss_mb())
    stop.set()
    worker.join(30)
    return {"loop_hz_min": min(rates), "loop_hz_mean": sum(rates) / len(rates),
            "memory_growth_mb": peak - rss0}


def _stream_oversized(port: int) -> Callable[[threading.Event], None]:
    def attack(stop: threading.Event) -> None:
        while not stop.is_set():
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=5) as s:
                s.sendall(b"HELF" + (2**32 - 1).to_bytes(4, "little"))
                while not stop.is_set():
                    s.sendall(b"\0" * 65536)
    return attack


def _open_many(port: int, count: int, held: list[socket.socket]) -> Callable[[threading.Event], None]:
    def attack(stop: threading.Event) -> None:
        for _ in range(count):
            if stop.is_set():
                break
            with contextlib.suppress(OSError):
                held.append(socket.create_connection(("127.0.0.1", port), timeout=5))
        stop.wait()
    return attack


def _honest_read(port: int) -> bool:
    from asyncua import Client

    async def read() -> bool:
        client = Client(f"opc.tcp://127.0.0.1:{port}", timeout=10)
        async with client:
            return await client.nodes.server_state.read_value() is not None
    try:
        return asyncio.run(read())
    except Exception:
        return False


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def opcua_part(attack_s: float) -> dict[str, Any]:
    port = _free_port()
    section = (f'[outputs.opcua]\nendpoint = "opc.tcp://127.0.0.1:{port}"\nsecurity_policies = ["None"]\n'
               "allow_anonymous = true\n")
    with _running(section) as appliance:
        opcua = next(o for o in appliance.outputs if type(o).__name__ == "OpcuaOutput")
        opcua.listening.wait(120)
        time.sleep(2.0)
        oversized = _loop_during(appliance, attack_s, _stream_oversized(port))
        oversized["honest_client_served"] = _honest_read(port)
        held: list[socket.socket] = []
        flood = _loop_during(appliance, 5.0, _open_many(port, 1100, held))
        flood["connections_opened"] = len(held)
        flood["honest_client_served"] = _honest_read(port)
        flood["open_files"] = len(os.listdir("/proc/self/fd"))
        for sock in held:
            sock.close()
        return {"oversized": oversized, "flood": flood, "counters": opcua.counters()}


@contextlib.contextmanager
def _pty_pair(folder: Path) -> Iterator[tuple[Path, Path]]:
    a, b = folder / "ttyV0", folder / "ttyV1"
    process = subprocess.Popen(["socat", f"pty,raw,echo=0,link={a}", f"pty,raw,echo=0,link={b}"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 10
        while not (a.exists() and b.exists()) and time.monotonic() < deadline:
            time.sleep(0.02)
        yield a, b
    finally:
        process.terminate()
        process.wait(10)


def _rtu_answers(client_side: Path) -> bool:
    done = subprocess.run(["mbpoll", "-q", "-m", "rtu", "-b", "19200", "-P", "none", "-a", "1", "-0",
                           "-1", "-o", "1", "-t", "3", "-r", "1", str(client_side)],
                          capture_output=True, timeout=30)
    return done.returncode == 0


def rtu_part() -> dict[str, Any]:
    missing = [t for t in ("socat", "mbpoll") if shutil.which(t) is None]
    if missing:
        return {"skipped": f"needs {', '.join(missing)}"}
    with tempfile.TemporaryDirectory() as folder, contextlib.ExitStack() as adapter:
        server_side, client_side = adapter.enter_context(_pty_pair(Path(folder)))
        section = f'[outputs.modbus_rtu]\nport = "{server_side}"\nbaud = 19200\nparity = "N"\n'
        with _running(section) as appliance:
            rtu = next(o for o in appliance.outputs if type(o).__name__ == "ModbusRtuOutput")
            deadline = time.monotonic() + 30
            while not _rtu_answers(client_side) and time.monotonic() < deadline:
                time.sleep(0.2)
            adapter.close()
            time.sleep(3.0)  # unplugged for 3 s
            with _pty_pair(Path(folder)) as (_, again):
                back = time.monotonic()
                while not _rtu_answers(again) and time.monotonic() - back < 30:
                    time.sleep(0.1)
                answered_after = time.monotonic() - back
            return {"answered_after_s": answered_after, "reopens": rtu.thread.reopens}


def spool_part() -> dict[str, Any]:
    from appliance.outputs.spool import Spool

    with tempfile.TemporaryDirectory() as folder:
        disk = Path(folder) / "disk"
        disk.mkdir()
        mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=192k", "tmpfs", str(disk)],
                                 capture_output=True, text=True)
        if mounted.returncode != 0:
            return {"skipped": f"cannot mount a tmpfs ({mounted.stderr.strip() or 'not root'})"}
        try:
            spool = Spool(disk / "mqtt.sqlite", max_records=100_000)
            offered, failed = 0, 0
            while failed < 5:
                batch = [{"n": offered + i, "pad": "x" * 400} for i in range(10)]
                offered += 10
                try:
                    spool.append(batch)
                except sqlite3.Error:
                    failed += 1
            with contextlib.closing(sqlite3.connect(disk / "mqtt.sqlite")) as db:
                rows = db.execute("SELECT COUNT(*) FROM records").fetchone()[0]
            figures = {"records_offered": offered, "records_counted": len(spool), "rows_in_file": rows,
                       "failed_commits": failed, "deleted_by_the_bound": spool.dropped}
            spool.close()
            return figures
        finally:
            subprocess.run(["umount", "-l", str(disk)], check=False)


def sigterm_part(times: int = 5, delay_s: float = 0.3) -> dict[str, Any]:
    codes, tracebacks = [], 0
    with tempfile.TemporaryDirectory() as folder:
        config = Path(folder) / "site.toml"
        config.write_text(SITE)
        for _ in range(times):
            process = subprocess.Popen([sys.executable, "-m", "appliance.cli", "run", "--config", str(config),
                                        "--status", "off"], stdout=subprocess.DEVNULL,
                                       stderr=subprocess.PIPE, text=True)
            time.sleep(delay_s)
            process.send_signal(signal.SIGTERM)
            _, err = process.communicate(timeout=120)
            codes.append(process.returncode)
            tracebacks += len(re.findall("Traceback", err))
    return {"delay_s": delay_s, "exit_codes": codes, "tracebacks": tracebacks}


PARTS: dict[str, Callable[[float], dict[str, Any]]] = {
    "opcua": opcua_part,
    "modbus_rtu": lambda _: rtu_part(),
    "mqtt_spool": lambda _: spool_part(),
    "sigterm": lambda _: sigterm_part(),
}


def containment(attack_s: float = 15.0) -> dict[str, Any]:
    figures = {name: part(attack_s) for name, part in PARTS.items()}
    figures["report"] = report(figures)
    return figures


def report(f: dict[str, Any]) -> list[str]:
    lines = []
    o, flood = f["opcua"]["oversized"], f["opcua"]["flood"]
    lines.append(f"opcua oversized Hello streamed: loop min {o['loop_hz_min']:.1f} Hz, mean "
                 f"{o['loop_hz_mean']:.1f} Hz, memory +{o['memory_growth_mb']:.0f} MiB (all processes), "
                 f"honest client served {o['honest_client_served']}")
    lines.append(f"opcua {flood['connections_opened']} connections: loop min {flood['loop_hz_min']:.1f} Hz, "
                 f"honest client served {flood['honest_client_served']}, open files {flood['open_files']} "
                 f"(the attacker's sockets are in this process too); counters {f['opcua']['counters']}")
    r = f["modbus_rtu"]
    lines.append("modbus rtu: " + (r["skipped"] if "skipped" in r else
                                   f"answered {r['answered_after_s']:.2f} s after the port returned "
                                   f"({r['reopens']} reopens)"))
    s = f["mqtt_spool"]
    lines.append("mqtt spool on a full disk: " + (s["skipped"] if "skipped" in s else
                 f"{s['records_counted']} counted = {s['rows_in_file']} rows in the file, "
                 f"{s['failed_commits']} failed commits, {s['deleted_by_the_bound']} deleted by the bound"))
    t = f["sigterm"]
    lines.append(f"SIGTERM {t['delay_s']} s after start: exit codes {t['exit_codes']}, "
                 f"tracebacks {t['tracebacks']}")
    return lines

"""``bench bridge`` phases with hostile clients (issue 22): pipelining, bursts that leave,
slowloris, an idle horde and a TLS handshake flood, each for ``--seconds``, with the server's
connection limit at 16. Meanwhile an honest client polls the scene_stats block at 5 Hz from its
own address and opens a fresh connection every second (TLS flood: a fresh TLS connection with a
client certificate). Figures per attack: the honest client's round trip p50/p99 and failures,
fresh connections served, the most connections in use, the daemon's RSS (peak and after), the
loop rate. Attackers and the honest client run in a child process (``--hostile``)."""

from __future__ import annotations

import json
import ssl
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ATTACKS = ("pipelining", "burst", "slowloris", "idle", "tls-handshake")
LIMIT = 16  # max_connections during the hostile phases (the default)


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


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def run_attack(appliance: Any, servers: list[Any], attack: str, tcp_port: int, tls_port: int,
               pki: Path | None, seconds: float) -> dict[str, Any]:
    """One hostile phase; the gates of ``servers`` are sampled every 50 ms."""
    for server in servers:
        server.gate.max_connections = LIMIT
    command = [sys.executable, "-m", "appliance.harness.bench.hostile", attack, str(tcp_port),
               str(tls_port), str(pki or ""), str(seconds)]
    rss0, most, peak = _rss_mb(), 0, 0.0
    executed0, t0 = appliance.loop.executed, time.monotonic()
    process = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    while process.poll() is None:
        most = max(most, max(s.gate.active for s in servers))
        peak = max(peak, _rss_mb())
        time.sleep(0.05)
    rate = (appliance.loop.executed - executed0) / (time.monotonic() - t0)
    out = json.loads(process.stdout.read() if process.stdout else "{}")
    time.sleep(1.0)
    return {**out, "attack": attack, "most_connections": most, "rss_before_mb": rss0,
            "rss_peak_mb": peak, "rss_after_mb": _rss_mb(), "loop_rate_hz": rate,
            "slots_after": max(s.gate.active for s in servers)}


def report_line(f: dict[str, Any]) -> str:
    return (f"{f['attack']:>13}: honest client p50 {f['rtt_median_ms']:.1f} ms, p99 "
            f"{f['rtt_p99_ms']:.1f} ms, {f['failures']} of {f['reads'] + f['failures']} reads "
            f"failed; fresh connections served {f['fresh_served']}/{f['fresh_tried']}; at most "
            f"{f['most_connections']} connections (limit {LIMIT}), {f['slots_after']} after; RSS "
            f"{f['rss_before_mb']:.0f} -> peak {f['rss_peak_mb']:.0f} -> {f['rss_after_mb']:.0f} MB;"
            f" loop {f['loop_rate_hz']:.2f} ticks/s; attacker {f['attacker']}")


# ---- the child process: the attacker and the honest client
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


def child(attack: str, tcp_port: int, tls_port: int, pki: str, seconds: float) -> dict[str, Any]:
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


def temporary_pki() -> tuple[tempfile.TemporaryDirectory[str], dict[str, Path] | None]:
    directory = tempfile.TemporaryDirectory(prefix="fieldsense-bench-pki-")
    return directory, make_pki(Path(directory.name))


if __name__ == "__main__":
    name, tcp, tls_port_, pki_, seconds_ = sys.argv[1:6]
    print(json.dumps(child(name, int(tcp), int(tls_port_), pki_, float(seconds_))))

"""A real Mosquitto broker on a free port for the MQTT tests, and mosquitto_sub to listen."""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

from tests.system_tools import need_tool


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


need = need_tool  # mosquitto, mosquitto_sub, mosquitto_pub: skipped (CI: failed) when missing


class Broker:
    """``mosquitto`` with a config written to ``directory``; ``tls``: (ca, cert, key) paths for
    an mqtts listener that requires client certificates signed by ``ca``."""

    def __init__(self, directory: Path, port: int | None = None,
                 tls: tuple[Path, Path, Path] | None = None, password_file: Path | None = None,
                 persistent: bool = False) -> None:
        self.directory = directory
        self.port = port or free_port()
        self.tls = tls
        self.password_file = password_file
        self.persistent = persistent  # keep queued messages of persistent sessions across restarts
        self.process: subprocess.Popen[bytes] | None = None
        self.log = directory / f"mosquitto-{self.port}.log"

    def config(self) -> str:
        lines = [f"listener {self.port} 127.0.0.1", f"log_dest file {self.log}", "log_type all"]
        if os.geteuid() == 0:
            lines += ["user root"]  # else it drops to user mosquitto, who cannot write here
        if self.persistent:
            # queue_qos0_messages: a persistent subscriber that reconnects after the output still
            # gets the births, which Sparkplug sends at QoS 0
            lines += ["persistence true", f"persistence_location {self.directory}/",
                      f"persistence_file mosquitto-{self.port}.db", "queue_qos0_messages true"]
        else:
            lines += ["persistence false"]
        if self.password_file:
            lines += ["allow_anonymous false", f"password_file {self.password_file}"]
        else:
            lines += ["allow_anonymous true"]
        if self.tls:
            ca, cert, key = self.tls
            lines += [f"cafile {ca}", f"certfile {cert}", f"keyfile {key}",
                      "require_certificate true", "tls_version tlsv1.2"]
        return "\n".join(lines) + "\n"

    def start(self) -> Broker:
        path = self.directory / f"mosquitto-{self.port}.conf"
        path.write_text(self.config())
        self.process = subprocess.Popen([need("mosquitto"), "-c", str(path)],
                                        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"mosquitto exited: {self.process.stderr.read().decode()}")  # type: ignore[union-attr]  # started with stderr=PIPE
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", self.port), 0.2):
                return self
            time.sleep(0.05)
        raise RuntimeError("mosquitto did not listen within 10 s")

    def stop(self) -> None:
        if self.process is None:
            return
        self.process.terminate()
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        if self.process.stderr is not None:
            self.process.stderr.close()
        self.process = None

    @property
    def url(self) -> str:
        return f"{'mqtts' if self.tls else 'mqtt'}://127.0.0.1:{self.port}"


@contextlib.contextmanager
def broker(directory: Path, **kwargs: object) -> Iterator[Broker]:
    running = Broker(directory, **kwargs).start()  # type: ignore[arg-type]  # the keywords are Broker's
    try:
        yield running
    finally:
        running.stop()


PROBE = "fieldsense-test/probe"


class Subscriber:
    """``mosquitto_sub -v`` on a topic filter, writing each message (topic, payload as hex) to a
    file; ``messages()`` reads what arrived so far."""

    def __init__(self, port: int, topic: str, out: Path, *extra: str, session: str = "") -> None:
        self.out = out
        self.handle = out.open("ab")
        persistent = ("-c", "-i", session) if session else ()  # queued for it while away
        self.process = subprocess.Popen(
            [need("mosquitto_sub"), "-h", "127.0.0.1", "-p", str(port), "-t", topic, "-t", PROBE,
             "-F", "%t %x", "-q", "1", *persistent, *extra], stdout=self.handle,
            stderr=subprocess.DEVNULL)
        self.port = port
        self.extra = extra

    def wait_subscribed(self, timeout: float = 10.0) -> None:
        """Publish probes until mosquitto_sub shows one (then its subscription is in place)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            subprocess.run([need("mosquitto_pub"), "-h", "127.0.0.1", "-p", str(self.port), "-t",
                            PROBE, "-m", "probe", *self.extra], check=False, timeout=10,
                           capture_output=True)
            time.sleep(0.05)
            self.handle.flush()
            if any(t == PROBE for t, _ in self._read()):
                return
        raise RuntimeError("mosquitto_sub did not subscribe within 10 s")

    def messages(self) -> list[tuple[str, bytes]]:
        return [(t, p) for t, p in self._read() if t != PROBE]

    def _read(self) -> list[tuple[str, bytes]]:
        found = []
        # only whole lines: a half-written last line can still be valid hex, cut short
        for line in self.out.read_bytes().decode().split("\n")[:-1]:
            topic, _, payload = line.partition(" ")
            try:
                found.append((topic, bytes.fromhex(payload)))
            except ValueError:
                continue
        return found

    def close(self) -> None:
        self.process.terminate()
        self.process.wait(timeout=10)
        self.handle.close()


@contextlib.contextmanager
def subscribed(port: int, topic: str, out: Path, *extra: str,
               session: str = "") -> Iterator[Subscriber]:
    sub = Subscriber(port, topic, out, *extra, session=session)
    try:
        sub.wait_subscribed()
        yield sub
    finally:
        sub.close()

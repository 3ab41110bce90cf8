"""Hostile Modbus TCP clients for the fault suite and ``bench bridge``, each in a thread for a
number of real seconds: pipelining, a burst that leaves, slowloris, an idle horde, and a TLS
handshake flood. Each connects from its own loopback address (``source``), as a client on
another machine would, so per-address rates apply to it alone."""

from __future__ import annotations

import socket
import struct
import threading
import time


def read_request(tid: int, unit: int = 1, address: int = 0, count: int = 10) -> bytes:
    """MBAP + read input registers."""
    return struct.pack(">HHHBBHH", tid & 0xFFFF, 0, 6, unit, 4, address, count)


def _connect(host: str, port: int, source: str, timeout: float = 3.0) -> socket.socket:
    sock = socket.socket()
    sock.settimeout(timeout)
    sock.bind((source, 0))
    sock.connect((host, port))
    return sock


class Hostile:
    """Base: ``start()``, ``done()``, ``join()``; ``_attack()`` runs in the thread until
    ``seconds`` have passed; ``figures`` says what happened."""

    name = "hostile"

    def __init__(self, host: str, port: int, seconds: float, source: str, unit: int = 1) -> None:
        self.host, self.port, self.seconds, self.source, self.unit = host, port, seconds, source, unit
        self.figures: dict[str, float | int | bool] = {}
        self._thread = threading.Thread(target=self._run, name=f"hostile-{self.name}", daemon=True)
        self._end = 0.0

    def start(self) -> Hostile:
        self._end = time.monotonic() + self.seconds
        self._thread.start()
        return self

    def done(self) -> bool:
        return not self._thread.is_alive()

    def join(self) -> None:
        self._thread.join(timeout=self.seconds + 30.0)

    def _run(self) -> None:
        try:
            self._attack()
        except OSError as exc:
            self.figures["error"] = str(exc)  # type: ignore[assignment]  # the one text figure

    def _attack(self) -> None:
        raise NotImplementedError

    def _left(self) -> float:
        return self._end - time.monotonic()


class Pipeliner(Hostile):
    """Writes ``batch`` requests in one write, reads every reply, again until time is up;
    counts replies and whether they came in order, one each."""

    name = "pipelining"

    def __init__(self, *args: object, batch: int = 200, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]  # Hostile's own arguments
        self.batch = batch

    def _attack(self) -> None:
        sent = answered = batches = 0
        in_order = True
        with _connect(self.host, self.port, self.source, timeout=30.0) as sock:
            while self._left() > 0 or batches == 0:
                tids = [(sent + i) & 0xFFFF for i in range(self.batch)]
                sock.sendall(b"".join(read_request(t, self.unit) for t in tids))
                sent += self.batch
                got = _replies(sock, self.batch)
                answered += len(got)
                in_order &= got == tids
                batches += 1
        self.figures = {"sent": sent, "answered": answered, "in_order": in_order,
                        "batches": batches}


def _replies(sock: socket.socket, count: int) -> list[int]:
    buffer, tids = b"", []
    while len(tids) < count:
        chunk = sock.recv(65536)
        if not chunk:
            break
        buffer += chunk
        while len(buffer) >= 6 and len(buffer) >= 6 + struct.unpack(">H", buffer[4:6])[0]:
            tids.append(struct.unpack(">H", buffer[:2])[0])
            buffer = buffer[6 + struct.unpack(">H", buffer[4:6])[0]:]
    return tids


class Burst(Hostile):
    """``clients`` connections that each write ``size`` bytes of requests at once and leave."""

    name = "burst"

    def __init__(self, *args: object, clients: int = 4, size: int = 65536, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]  # Hostile's own arguments
        self.clients, self.size = clients, size

    def _attack(self) -> None:
        payload = b"".join(read_request(t, self.unit) for t in range(self.size // 12))
        for index in range(self.clients):
            source = self.source.rsplit(".", 1)[0] + f".{int(self.source.rsplit('.', 1)[1]) + index}"
            with _connect(self.host, self.port, source) as sock:
                sock.sendall(payload)
        self.figures = {"clients": self.clients, "bytes_each": len(payload)}
        time.sleep(max(0.0, self._left()))


class Slowloris(Hostile):
    """``connections`` connections dribbling one byte of a request every ``interval_s``,
    reopened when the server closes them; counts the server's closings."""

    name = "slowloris"

    def __init__(self, *args: object, connections: int = 16, interval_s: float = 0.8,
                 **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]  # Hostile's own arguments
        self.connections, self.interval_s = connections, interval_s

    def _attack(self) -> None:
        frame = read_request(1, self.unit)
        socks: list[tuple[socket.socket | None, int]] = [(None, 0)] * self.connections
        closed = opened = refused = 0
        while self._left() > 0:
            for index, (sock, at) in enumerate(socks):
                try:
                    if sock is None:
                        sock, at = _connect(self.host, self.port, self.source), 0
                        opened += 1
                    sock.sendall(frame[at % len(frame):at % len(frame) + 1])
                    socks[index] = (sock, at + 1)
                except OSError:
                    if sock is not None:
                        sock.close()
                        closed += 1
                    else:
                        refused += 1
                    socks[index] = (None, 0)
            time.sleep(min(self.interval_s, max(0.0, self._left())))
        for sock, _ in socks:
            if sock is not None:
                sock.close()
        self.figures = {"opened": opened, "closed_by_server": closed, "refused": refused}


class IdleHorde(Hostile):
    """Opens ``connections`` connections that say nothing and holds them; counts those the
    server closed (evicted) or refused."""

    name = "idle"

    def __init__(self, *args: object, connections: int = 200, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]  # Hostile's own arguments
        self.connections = connections

    def _attack(self) -> None:
        socks, failed = [], 0
        for _ in range(self.connections):
            try:
                socks.append(_connect(self.host, self.port, self.source))
            except OSError:
                failed += 1
        time.sleep(max(0.0, self._left()))
        closed = 0
        for sock in socks:
            sock.setblocking(False)
            try:
                closed += sock.recv(1) == b""
            except BlockingIOError:
                pass
            except OSError:
                closed += 1
            sock.close()
        self.figures = {"opened": len(socks), "connect_failed": failed, "closed_by_server": closed}


class HandshakeFlood(IdleHorde):
    """Bare TCP connections to a TLS port that never start a handshake."""

    name = "tls-handshake"

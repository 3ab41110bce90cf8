"""The publisher thread of ``[outputs.mqtt]``: the broker session, births, the store, the death.

paho-mqtt's network thread (``loop_start``, VERSION2 callbacks) only turns broker events into
items of the publisher's inbox; everything else (store, sequence numbers, what to send next)
happens in the publisher thread, in the order the inbox gives, so no state is shared between
threads. A new paho client is made for every connection, with the will (NDEATH) of that
connection's ``bdSeq``: each CONNECT takes the next bdSeq (0..255, wrapping), kept in the store
across restarts.

QoS (Sparkplug 3.0): NBIRTH and DBIRTH at 0, the NDEATH will (and the NDEATH of a clean close) at
1, NDATA/DDATA (and JSON mode's messages) at the configured ``qos``. A stored record leaves the
store when paho reports every message of it published: at QoS 1 that is the broker's PUBACK, so a
record is kept until the broker has it; at QoS 0 (what Sparkplug 3.0 asks for NDATA/DDATA) it is
when paho has written it to the socket, and a connection that breaks meanwhile loses it.
Records stored while the broker was away (a connection lost or not yet made after a failed
attempt) and records left from an earlier run are sent with ``is_historical``.
"""

from __future__ import annotations

import json
import logging
import queue
import random
import sqlite3
import ssl
import time
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from appliance import strict_json
from appliance.errors import OutputError
from appliance.outputs.spool import Spool
from appliance.statedir import state_path

log = logging.getLogger("fieldsense.output.mqtt")
INFLIGHT = 100  # messages sent and not yet acknowledged, at most
FLUSH_S = 3.0  # on close: time given to stored records and the death to go out
CONNACK_S = 10.0  # a connection not accepted within this long is given up and retried
BIRTH_QOS = 0  # NBIRTH and DBIRTH (Sparkplug 3.0: tck-id-topics-nbirth-mqtt, -dbirth-mqtt)
DEATH_QOS = 1  # the NDEATH will (tck-id-payloads-ndeath-will-message-qos)


def parse_url(url: str) -> tuple[str, int, bool]:
    """``mqtt://host[:port]`` or ``mqtts://host[:port]`` -> (host, port, tls)."""
    parts = urlsplit(url)
    if parts.scheme not in ("mqtt", "mqtts") or not parts.hostname:
        raise ValueError(f"url: {url!r} is not mqtt://host:port or mqtts://host:port")
    if parts.path not in ("", "/") or parts.query:
        raise ValueError(f"url: {url!r}: no path or query allowed")
    tls = parts.scheme == "mqtts"
    try:
        port = parts.port or (8883 if tls else 1883)
    except ValueError as exc:
        raise ValueError(f"url: {url!r}: bad port") from exc
    return parts.hostname, port, tls


class Backoff:
    """Reconnect delays: doubling from ``low`` to ``high``, each drawn at random from its upper
    half (jitter, so a fleet does not reconnect all at once after a broker restart)."""

    def __init__(self, low: float, high: float) -> None:
        self.low, self.high, self.failures = low, high, 0

    def next(self) -> float:
        delay = min(self.high, self.low * 2 ** min(self.failures, 30))
        self.failures += 1
        return random.uniform(delay / 2, delay)

    def reset(self) -> None:
        self.failures = 0


class Publisher:
    """One edge node's broker session. ``inbox`` items: ("record", r) from the loop, and
    ("connack", failed, why), ("ack", mid), ("gone", why), ("message", topic, payload) from paho."""

    def __init__(self, config: Any, edge: str, points: Any, inbox: queue.SimpleQueue,
                 stop: Any) -> None:
        self.config = config
        self.edge = edge
        self.points = points
        self.inbox = inbox
        self.stop = stop
        self.host, self.port, self.tls = parse_url(config.url)
        self.sparkplug = config.mode == "sparkplug"
        self.backoff = Backoff(config.reconnect_min_s, config.reconnect_max_s)
        self.spool: Spool | None = None
        self.client: Any = None
        self.connected = False
        self.next_attempt = 0.0
        self.current: dict[str, dict[str, Any]] = {}  # block -> latest {"v", "s", "d"}
        self.inflight: dict[int, int] = {}  # mid -> spool row (0: a birth or death)
        self.remaining: dict[int, int] = {}  # spool row -> messages not yet acknowledged
        self.sent_upto = 0
        self.restored_upto = 0  # spool rows left by an earlier run: sent as historical
        self.seq = 0
        self.bd_seq = 0
        self.attempts = 0
        self.generation = 0
        self.connect_started = 0.0
        self.connections = 0
        self.sent = 0
        self.password = ""

    # ---- setup
    def open(self) -> None:
        path = state_path(self.config.buffer_dir) / f"{self.config.group_id}-{self.edge}.sqlite"
        self.spool = Spool(path, self.config.buffer_max_messages)
        self.restored_upto = self.spool.last_id()
        if self.config.password_file:
            try:
                self.password = Path(self.config.password_file).read_text("utf-8").strip()
            except OSError as exc:
                raise OutputError(f"outputs.mqtt.password_file: cannot read "
                                  f"{self.config.password_file}: {exc.strerror}") from exc
        if self.tls:
            self._tls_context()  # a bad CA or certificate is a start error, not a retry

    def _tls_context(self) -> ssl.SSLContext:
        context = ssl.create_default_context(cafile=self.config.ca or None)
        if self.config.cert:
            try:
                context.load_cert_chain(self.config.cert, self.config.key)
            except (OSError, ssl.SSLError) as exc:
                raise OutputError(f"outputs.mqtt.cert: cannot load {self.config.cert} / "
                                  f"{self.config.key}: {exc}") from exc
        return context

    # ---- the thread
    def run(self) -> None:
        while not self.stop.is_set():
            try:
                self._step()
            except Exception:  # a bug here must not end publishing for good
                log.exception("mqtt: publisher error; reconnecting")
                self._drop_client()
                self.next_attempt = time.monotonic() + self.backoff.next()
        try:
            self._finish()
        finally:
            if self.spool is not None:
                self.spool.close()

    def _step(self) -> None:
        if self.client is None and self.current and time.monotonic() >= self.next_attempt:
            self._connect()  # once the first values are in: births carry values
        elif self.client is not None:
            self._watch()
        timeout = 0.5 if self.client is not None else max(
            0.01, min(0.5, self.next_attempt - time.monotonic()))
        self._handle_events(timeout)
        if self.connected:
            self._send()

    def _handle_events(self, timeout: float) -> None:
        try:
            item = self.inbox.get(timeout=timeout)
        except queue.Empty:
            return
        records = []
        while True:
            if item[0] == "record":
                records.append(item[1])
            else:
                self._store(records)
                records = []
                self._event(item)
            try:
                item = self.inbox.get_nowait()
            except queue.Empty:
                break
        self._store(records)

    def _broker_away(self) -> bool:
        """Not connected after a connection was lost or an attempt failed (start-up is not)."""
        return not self.connected and (self.connections > 0 or self.backoff.failures > 0)

    def _store(self, records: list[dict[str, Any]]) -> None:
        away = self._broker_away()
        for record in records:
            for name, block in record["b"].items():
                self.current[name] = block
            if away:
                record["h"] = True
        assert self.spool is not None
        try:
            self.spool.append(records)
        except sqlite3.Error as exc:  # disk full, file gone: these records are lost, counted
            self.spool.dropped += len(records)
            if self.spool.dropped == len(records) or self.spool.dropped % 1000 < len(records):
                log.error("mqtt: cannot store records in %s (%s): %d dropped so far",
                          self.spool.path, exc, self.spool.dropped)

    def _event(self, item: tuple[Any, ...]) -> None:
        kind, generation, *args = item
        if generation != self.generation:
            return  # from a client already dropped
        if kind == "ack":
            row = self.inflight.pop(args[0], 0)
            if row:
                self.remaining[row] -= 1
                if self.remaining[row] == 0:
                    del self.remaining[row]
                    assert self.spool is not None
                    self.spool.remove([row])
        elif kind == "connack":
            self._connack(args[0], args[1])
        elif kind == "gone":
            self._gone(args[0])
        elif kind == "message":
            self._command(args[0], args[1])

    # ---- connection
    def _client_id(self) -> str:
        return self.config.client_id or f"fieldsense-{self.config.group_id}-{self.edge}"

    def _connect(self) -> None:
        import paho.mqtt.client as mqtt

        client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=self._client_id(),
                             clean_session=True, protocol=mqtt.MQTTv311)
        client.enable_logger(logging.getLogger("fieldsense.output.mqtt.paho"))
        self.generation += 1  # events of an earlier client are ignored
        gen, put = self.generation, self.inbox.put
        client.on_connect = lambda c, u, f, rc, p: put(("connack", gen, rc.is_failure, str(rc)))
        client.on_disconnect = lambda c, u, f, rc, p: put(("gone", gen, str(rc)))
        client.on_publish = lambda c, u, mid, rc, p: put(("ack", gen, mid))
        client.on_message = lambda c, u, m: put(("message", gen, m.topic, m.payload))
        client.max_inflight_messages_set(INFLIGHT)
        if self.config.username:
            client.username_pw_set(self.config.username, self.password or None)
        if self.tls:
            client.tls_set_context(self._tls_context())
        self._next_bd_seq()
        topic, payload, retain = self._will()
        client.will_set(topic, payload, qos=DEATH_QOS, retain=retain)
        self.attempts += 1
        try:
            client.connect(self.host, self.port, keepalive=self.config.keepalive_s)
        except (OSError, ssl.SSLError, ValueError) as exc:
            assert self.spool is not None  # no CONNECT went out: the next one takes this bdSeq
            self.spool.set_setting("bdSeq", str(self.bd_seq))
            self._failed(f"cannot connect to {self.host}:{self.port}: {exc}")
            return
        self.client = client
        self.connect_started = time.monotonic()
        client.loop_start()

    def _watch(self) -> None:
        """Give up a connection whose network thread died (an SSLError after the handshake can
        end it: a TLS 1.3 broker refusing our certificate) or that had no CONNACK."""
        thread = getattr(self.client, "_thread", None)  # paho's loop_start thread
        dead = thread is not None and not thread.is_alive()
        late = not self.connected and time.monotonic() - self.connect_started > CONNACK_S
        if dead or late:
            was = self.connected
            self._drop_client()
            self._failed(f"connection to {self.host}:{self.port} "
                         + ("ended by an error in its network thread (see above)" if dead
                            else f"not accepted within {CONNACK_S:.0f} s")
                         + ("" if not was else "; storing records meanwhile"))

    def _will(self) -> tuple[str, bytes, bool]:
        if self.sparkplug:
            from appliance.outputs import sparkplug

            return (sparkplug.topic(self.config.group_id, "NDEATH", self.edge),
                    sparkplug.node_death(self.bd_seq), False)
        return self._json_topic("online"), json.dumps({"online": False}).encode(), True

    def _failed(self, why: str) -> None:
        delay = self.backoff.next()
        self.next_attempt = time.monotonic() + delay
        if self.backoff.failures <= 3 or self.backoff.failures % 30 == 0:
            log.error("mqtt: %s; retrying in %.1f s (%d failures in a row, %d records held)",
                      why, delay, self.backoff.failures, len(self.spool or ()))

    def _next_bd_seq(self) -> None:
        """This CONNECT's bdSeq: the stored one, and the store keeps the next (0..255)."""
        assert self.spool is not None
        self.bd_seq = int(self.spool.setting("bdSeq", "0")) % 256
        self.spool.set_setting("bdSeq", str((self.bd_seq + 1) % 256))

    def _connack(self, failed: bool, why: str) -> None:
        if failed:
            self._drop_client()
            self._failed(f"broker refused the connection: {why}")
            return
        self.connected = True
        self.connections += 1
        self.backoff.reset()
        self.inflight.clear()
        self.remaining.clear()
        self.sent_upto = 0
        log.info("mqtt: connected to %s:%d as %s (%s, bdSeq %d, %d records stored)", self.host,
                 self.port, self._client_id(), self.config.mode, self.bd_seq, len(self.spool or ()))
        if self.sparkplug:
            from appliance.outputs import sparkplug

            self.client.subscribe(sparkplug.topic(self.config.group_id, "NCMD", self.edge), qos=1)
        self._births()

    def _gone(self, why: str) -> None:
        was = self.connected
        self._drop_client()
        if was:
            delay = self.backoff.next()
            self.next_attempt = time.monotonic() + delay
            log.warning("mqtt: connection to %s:%d lost (rc %s); reconnecting in %.1f s, storing "
                        "records meanwhile", self.host, self.port, why, delay)
        else:
            self._failed(f"connection to {self.host}:{self.port} closed before it was accepted")

    def _drop_client(self) -> None:
        client, self.client, self.connected = self.client, None, False
        self.generation += 1
        if client is not None:
            client.disconnect()
            client.loop_stop()

    # ---- sending
    def _publish(self, topic: str, payload: bytes, row: int, retain: bool = False,
                 qos: int | None = None) -> None:
        """Send; ``row``: the spool row it belongs to (0: none); ``qos``: None is the data QoS."""
        info = self.client.publish(topic, payload, qos=self.config.qos if qos is None else qos,
                                   retain=retain)
        self.inflight[info.mid] = row
        self.sent += 1
        if row:
            self.remaining[row] = self.remaining.get(row, 0) + 1

    def _next_seq(self) -> int:
        seq, self.seq = self.seq, (self.seq + 1) % 256
        return seq

    def _births(self) -> None:
        now = round(time.time() * 1000)
        if not self.sparkplug:
            self._publish(self._json_topic("online"),
                          json.dumps({"online": True, "time": now / 1000}).encode(), 0, retain=True)
            return
        from appliance.outputs import sparkplug

        group = self.config.group_id
        self.seq = 0
        system = self.current.get("system", {})
        self._publish(sparkplug.topic(group, "NBIRTH", self.edge),
                      sparkplug.node_birth(now, self.bd_seq, self.points["system"],
                                           system.get("v", {})), 0, qos=BIRTH_QOS)
        self._next_seq()
        for name, pts in self.points.items():
            if name == "system":
                continue
            block = self.current.get(name, {})
            self._publish(sparkplug.topic(group, "DBIRTH", self.edge, name),
                          sparkplug.device_birth(now, self._next_seq(), pts, block.get("v", {}),
                                                 block.get("d")), 0, qos=BIRTH_QOS)

    def _send(self) -> None:
        assert self.spool is not None
        while len(self.inflight) < INFLIGHT:
            rows = self.spool.head(min(50, INFLIGHT - len(self.inflight)), after=self.sent_upto)
            if not rows:
                return
            for row, record in rows:
                self._send_record(row, record)
                self.sent_upto = row

    def _send_record(self, row: int, record: dict[str, Any]) -> None:
        historical = bool(record.get("h")) or row <= self.restored_upto
        for name, block in record["b"].items():
            if name not in self.points:
                continue  # stored by an earlier configuration
            if self.sparkplug:
                self._sparkplug_data(row, record["t"], name, block, historical)
            else:
                body = {"site": self.edge, "block": name, "time": record["t"] / 1000,
                        "status": block["s"], "data_time": block["d"] / 1000 if block["d"] else None,
                        "values": block["v"], **({"historical": True} if historical else {})}
                self._publish(self._json_topic(name), strict_json.dumps(body, None).encode(), row,
                              retain=True)
        if row not in self.remaining:  # nothing of it is sent any more
            self.spool.remove([row])  # type: ignore[union-attr]  # the spool is open while rows are sent

    def _sparkplug_data(self, row: int, stamp: int, name: str, block: dict[str, Any],
                        historical: bool) -> None:
        from appliance.outputs import sparkplug

        by_name = {p.name: p for p in self.points[name]}
        when = stamp if name == "system" else (block["d"] or stamp)
        metrics = [sparkplug.metric(by_name[k], block["v"].get(k), when, historical)
                   for k in block["c"] if k in by_name]
        if not metrics:
            return
        kind, device = ("NDATA", "") if name == "system" else ("DDATA", name)
        self._publish(sparkplug.topic(self.config.group_id, kind, self.edge, device),
                      sparkplug.data(kind, stamp, self._next_seq(), metrics), row)

    def _json_topic(self, block: str) -> str:
        return f"{self.config.group_id}/{self.edge}/{block}"

    def _command(self, topic: str, payload: bytes) -> None:
        from appliance.outputs import sparkplug

        try:
            decoded = sparkplug.decode(topic, payload)
        except ValueError as exc:
            log.warning("mqtt: ignoring a bad command on %s: %s", topic, exc)
            return
        if decoded.metrics.get(sparkplug.REBIRTH) is True:
            log.info("mqtt: rebirth requested")
            self._births()
        else:
            log.warning("mqtt: ignoring NCMD metrics %s (only %s is understood)",
                        sorted(decoded.metrics), sparkplug.REBIRTH)

    # ---- closing
    def _finish(self) -> None:
        """Store what the loop queued, give stored records and the death FLUSH_S to go out."""
        self._handle_events(0.0)
        if not self.connected:
            self._drop_client()
            return
        deadline = time.monotonic() + FLUSH_S
        while self.connected and (self.inflight or (self.spool and self.spool.head(1, self.sent_upto))) \
                and time.monotonic() < deadline:
            self._send()
            self._handle_events(0.05)
        if self.connected:
            topic, payload, retain = self._will()
            self._publish(topic, payload, 0, retain, qos=DEATH_QOS)
            while self.connected and self.inflight and time.monotonic() < deadline + 1.0:
                self._handle_events(0.05)
        self._drop_client()
        log.info("mqtt: disconnected; %d records stored for the next start", len(self.spool or ()))

"""``[outputs.mqtt]``: the site's values to an MQTT broker, as Sparkplug B or as plain JSON.

The loop's ``publish`` only compares this tick's values (the catalogue's, see ``points``)
with the last ones queued and puts the changes in a bounded in-memory queue, at most once per
``interval_s``. A publisher thread moves them into the on-disk store (``Spool``) and sends
them from there in order; a record leaves the store when the broker has acknowledged every
message of it (PUBACK, at the default QoS 1), so nothing within ``buffer_max_messages`` is lost
while the broker is away or across a restart; beyond it the oldest are dropped and counted.

Sparkplug B (``spBv1.0/<group_id>/...``): the edge node is the site; NBIRTH carries the system
block's metrics, ``bdSeq`` and ``Node Control/Rebirth``; each estimator instance is a device
with a DBIRTH of its outputs (units, ranges, labels as properties); NDATA/DDATA carry the
metrics that changed (report by exception); NDEATH with the session's ``bdSeq`` is the will,
and is also sent on a clean close. ``seq`` runs 0..255 from each NBIRTH; ``bdSeq`` (Int64) counts
connections, kept in the store across restarts. Births go at QoS 0, the death at QoS 1, data at
``qos`` (see ``mqtt_session``). Records stored while the broker was away, or left by an earlier
run, are sent with ``is_historical``. An NCMD ``Node Control/Rebirth`` makes the node publish its
births again.

JSON (``mode = "json"``): one retained topic per block, ``<group_id>/<edge_node>/<block>``
(``system`` and each estimator), holding its latest values, and ``<group_id>/<edge_node>/online``
(retained; the will sets it false).
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

from appliance.errors import ConfigError
from appliance.outputs.base import ApplianceInfo, Output
from appliance.outputs.mqtt_session import Publisher, parse_url
from appliance.outputs.points import BlockValues, block_values, points
from appliance.outputs.state import state_for
from appliance.snapshot import Snapshot
from appliance.validate import bounded

QUEUE = 10000  # records waiting for the publisher thread


def _check_name(key: str, value: str) -> None:
    if not value or any(c in value for c in "/+#") or value != value.strip():
        raise ValueError(f"{key}: {value!r} must be a non-empty name without '/', '+', '#' "
                         "or spaces at its ends")


@dataclass(frozen=True, slots=True)
class MqttConfig:
    """``url``: the broker; ``mode``: ``sparkplug`` or ``json``; ``group_id``; ``edge_node``
    (empty: the site name); ``client_id`` (empty: ``fieldsense-<group_id>-<edge_node>``);
    ``username`` with ``password_file`` (a file holding the password); ``ca`` (PEM CA of the
    broker for mqtts, empty: the system's), ``cert``/``key`` (client certificate); ``qos`` of
    NDATA/DDATA and JSON messages (1: a record leaves the store on the broker's PUBACK; 0 is what
    Sparkplug 3.0 asks for data, a record then counts sent once written to the socket; births
    are always QoS 0, the will QoS 1); ``interval_s``: values are compared and sent at most
    this often (0: every tick); ``buffer_dir``: where the store-and-forward file is kept (a
    relative path is under the state directory: $STATE_DIRECTORY, /var/lib/fieldsense under
    systemd, else ~/.local/state/fieldsense; appliance/statedir.py)."""

    url: str = "mqtt://127.0.0.1:1883"
    mode: Literal["sparkplug", "json"] = "sparkplug"
    group_id: str = "fieldsense"
    edge_node: str = ""
    client_id: str = ""
    username: str = ""
    password_file: str = ""
    ca: str = ""
    cert: str = ""
    key: str = ""
    qos: Literal[0, 1] = 1
    interval_s: float = bounded(1.0, low=0.0, high=3600.0, help="seconds between data messages")
    keepalive_s: int = bounded(30, low=5, high=3600, help="MQTT keep-alive, s")
    reconnect_min_s: float = bounded(1.0, low=0.05, high=3600.0, help="first reconnect delay, s")
    reconnect_max_s: float = bounded(60.0, low=0.05, high=3600.0, help="longest reconnect delay, s")
    buffer_dir: str = "mqtt-buffer"
    buffer_max_messages: int = bounded(100_000, low=10, high=100_000_000,
                                       help="records kept while the broker is away")

    def __post_init__(self) -> None:
        parse_url(self.url)
        _check_name("group_id", self.group_id)
        if self.edge_node:
            _check_name("edge_node", self.edge_node)
        if bool(self.cert) != bool(self.key):
            raise ValueError("cert and key: give both or neither")
        if self.password_file and not self.username:
            raise ValueError("password_file: needs username")
        if self.reconnect_max_s < self.reconnect_min_s:
            raise ValueError("reconnect_max_s: below reconnect_min_s")


class MqttOutput(Output):
    """See the module docstring. ``counters()`` feeds the status registers."""

    def __init__(self, config: MqttConfig, info: ApplianceInfo) -> None:
        super().__init__(config, info)
        self.edge = config.edge_node or info.site
        try:
            _check_name("edge_node (the site name)", self.edge)
        except ValueError as exc:
            raise ConfigError(f"outputs.mqtt.{exc}") from exc
        self.state, self._owns_state = state_for(info)  # latched faults, block sequences
        self.points = points(self.state.catalogue)
        self.inbox: queue.SimpleQueue[tuple[Any, ...]] = queue.SimpleQueue()
        self._queued: dict[str, Mapping[str, Any]] = {}
        self._due = float("-inf")  # uptime (s) of the next record
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.publisher: Publisher | None = None
        self.dropped_in_memory = 0

    def counters(self) -> dict[str, int]:
        spool = self.publisher.spool if self.publisher is not None else None
        held = self.inbox.qsize() + (len(spool) if spool is not None else 0)
        dropped = self.dropped_in_memory + (spool.dropped if spool is not None else 0)
        return {"mqtt_records_held": held, "mqtt_records_dropped": dropped}

    def start(self) -> None:
        self.publisher = Publisher(self.config, self.edge, self.points, self.inbox, self._stop)
        try:
            self.publisher.open()
        except BaseException:
            if self.publisher.spool is not None:
                self.publisher.spool.close()
            raise
        self._thread = threading.Thread(target=self.publisher.run, name="mqtt-publisher",
                                        daemon=True)
        self._thread.start()

    def publish(self, snapshot: Snapshot) -> None:
        if self._owns_state:
            self.state.publish(snapshot)
        now = snapshot.system.uptime_s
        if now < self._due:
            return
        interval = self.config.interval_s  # keep the phase (due += interval) unless far behind
        self._due = self._due + interval if now - self._due < interval else now + interval
        record = self._record(snapshot, block_values(self.state.state, self.state.catalogue,
                                                     self.points, self.state.map_id))
        if record is None:
            return
        if self.inbox.qsize() < QUEUE:
            self.inbox.put(("record", record))
        else:
            self.dropped_in_memory += 1
            if self.dropped_in_memory in (1, 10, 100) or self.dropped_in_memory % 1000 == 0:
                self.log.error("mqtt: publisher thread behind, %d records dropped", self.dropped_in_memory)

    def _record(self, snapshot: Snapshot, now: dict[str, BlockValues]) -> dict[str, Any] | None:
        """The blocks whose values changed since the last record: full values and the names
        that changed (``c``), with status and data time (ms)."""
        blocks = {}
        for name, block in now.items():
            before = self._queued.get(name, {})
            changed = [k for k, v in block.values.items() if k not in before or before[k] != v]
            if not changed:
                continue
            self._queued[name] = block.values
            blocks[name] = {"v": dict(block.values), "c": changed,
                            "s": block.status.name.lower() if block.status is not None else None,
                            "d": round(block.data_time * 1000) if block.data_time else None}
        if not blocks:
            return None
        return {"t": round(snapshot.wall * 1000), "b": blocks}

    def close(self) -> None:
        """Send what is stored (a few seconds at most) and the death, then disconnect."""
        if self._thread is None:
            return
        self._stop.set()
        self._thread.join(timeout=15.0)
        if self._thread.is_alive():
            self.log.error("mqtt: publisher thread did not stop")
        self._thread = None

"""The fleet seen through an MQTT broker: one line per site from its Sparkplug B or JSON messages.

    fieldsense fleet status --broker mqtt://broker.example:1883
    fieldsense fleet status --broker mqtts://broker:8883 --ca ca.pem --cert me.pem --key me.key --json

Listens for ``--wait`` seconds. Sparkplug births are not retained, so a site heard only by its
data is asked for its births (NCMD ``Node Control/Rebirth``; ``--no-rebirth`` to only listen);
a site is online from its NBIRTH (or data) and offline from an NDEATH of the same bdSeq.
JSON-mode sites are read from their retained topics, offline ones included. Sparkplug sites
that died before the listening started are not seen (a Sparkplug host keeps that state).
Exit status: 0 every site seen is online, 1 some are offline, 2 broker unreachable or no site.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from appliance.commands.dialect import add_format, output_format, print_json
from appliance.estimator import Status
from appliance.snapshot import ApplianceState
from firmware_bridge.regmap import FaultBit

OK, OFFLINE, UNREACHABLE = 0, 1, 2
FAULT_NAMES = {bit: name.lower() for name, bit in vars(FaultBit).items()
               if isinstance(bit, int) and not name.startswith("_")}


DESCRIPTION = """\
Every site on an MQTT broker, one line each, from its Sparkplug B or JSON messages. It
listens for --wait seconds; a site heard only by its data is asked for its births (unless
--no-rebirth). A site is online from its birth (or data) and offline from its death message.
Exit status: 0 every site seen is online, 1 some are offline, 2 broker unreachable or no site.

examples:
  fieldsense fleet status --broker mqtt://broker.example:1883
  fieldsense fleet status --broker mqtts://broker:8883 --ca ca.pem --cert me.pem --key me.key --json
"""


@dataclass
class Site:
    """What is known of one edge node."""

    group: str
    name: str
    mode: str
    online: bool = False
    bd_seq: int | None = None
    born: bool = False
    system: dict[str, Any] = field(default_factory=dict)
    estimators: dict[str, dict[str, Any]] = field(default_factory=dict)
    last_seen: float = 0.0

    def summary(self) -> dict[str, Any]:
        system = self.system
        state = system.get("appliance_state")
        faults = system.get("fault_flags")
        return {
            "site": self.name, "group": self.group, "mode": self.mode,
            "online": self.online,
            "state": ApplianceState(state).name.lower() if isinstance(state, int) and
            state in ApplianceState._value2member_map_ else state,
            "loop_rate_hz": system.get("loop_rate"), "heartbeat": system.get("heartbeat"),
            "faults": [n for bit, n in FAULT_NAMES.items() if faults and faults & bit],
            "estimators": {name: _status(e.get("status")) for name, e in sorted(self.estimators.items())},
            "last_seen": self.last_seen,
        }


def _status(value: Any) -> Any:
    if isinstance(value, int) and value in Status._value2member_map_:
        return Status(value).name.lower()
    return value


class FleetView:
    """Sites from the messages of a broker: ``feed(topic, payload)`` for every message."""

    def __init__(self, group: str) -> None:
        self.group = group
        self.sites: dict[tuple[str, str], Site] = {}
        self.wants_rebirth: list[str] = []  # Sparkplug nodes heard without a birth
        self.bad_messages = 0

    def feed(self, topic: str, payload: bytes, now: float | None = None) -> None:
        now = time.time() if now is None else now
        try:
            if topic.startswith("spBv1.0/"):
                self._sparkplug(topic, payload, now)
            else:
                self._json(topic, payload, now)
        except (ValueError, KeyError, TypeError):
            self.bad_messages += 1

    def _site(self, group: str, name: str, mode: str) -> Site:
        return self.sites.setdefault((group, name), Site(group, name, mode))

    def _sparkplug(self, topic: str, payload: bytes, now: float) -> None:
        from appliance.outputs import sparkplug

        message = sparkplug.decode(topic, payload)
        if message.kind in ("NCMD", "DCMD", "STATE"):
            return
        site = self._site(message.group, message.edge, "sparkplug")
        if message.kind == "NDEATH":
            if site.bd_seq is None or message.metrics.get("bdSeq") == site.bd_seq:
                site.online = False  # a death of an older session is stale (Sparkplug 3.0)
            return
        site.last_seen = now
        if message.kind == "NBIRTH":
            site.online, site.born = True, True
            site.bd_seq = message.metrics.get("bdSeq")
            site.estimators = {}
        elif not site.born and message.edge not in self.wants_rebirth:
            self.wants_rebirth.append(message.edge)
        site.online = True
        current = site.estimators.setdefault(message.device, {}) if message.device else site.system
        if message.kind != "DDEATH":
            current.update({k: v for k, v in message.metrics.items()
                            if not message.historical.get(k)})

    def _json(self, topic: str, payload: bytes, now: float) -> None:
        group, name, block = topic.split("/")
        if group != self.group:
            return
        site = self._site(group, name, "json")
        body = json.loads(payload)
        if block == "online":
            site.online = bool(body["online"])
            return
        site.last_seen = max(site.last_seen, float(body.get("time") or 0))
        if block == "system":
            site.system = dict(body["values"])
        else:
            site.estimators[block] = {"status": body.get("status"), **body["values"]}

    def rows(self) -> list[dict[str, Any]]:
        return [self.sites[key].summary() for key in sorted(self.sites)]


def line(row: dict[str, Any]) -> str:
    """One site as text: name, online, state, loop rate, faults, each estimator's status."""
    rate = row["loop_rate_hz"]
    rate_text = f"{rate:6.1f} Hz" if isinstance(rate, int | float) else "     - Hz"
    estimators = ", ".join(f"{n} {s}" for n, s in row["estimators"].items()) or "-"
    return (f"{row['site']:<20} {'online' if row['online'] else 'OFFLINE':<8} "
            f"{row['state'] or '-':<9} loop {rate_text}  faults {','.join(row['faults']) or 'none'}"
            f"  {estimators}")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="fleet_command", metavar="ACTION")
    sub.required = True
    status = sub.add_parser("status", help="one line per site seen on the broker")
    status.add_argument("--broker", required=True, metavar="URL", help="mqtt://host:port or mqtts://")
    status.add_argument("--group", default="fieldsense", help="Sparkplug group_id / JSON topic root")
    status.add_argument("--wait", type=float, default=3.0, help="seconds to listen")
    status.add_argument("--no-rebirth", action="store_true",
                        help="do not ask sites heard without a birth to publish one")
    add_format(status, ("text", "json"), help_text="text: one line a site (default); json: the sites, "
               "missing values as null")
    for name, text in (("ca", "PEM CA of the broker (mqtts; default: the system's)"),
                       ("cert", "PEM client certificate (mqtts)"), ("key", "its private key"),
                       ("username", "broker user name"),
                       ("password-file", "file holding the broker password")):
        status.add_argument(f"--{name}", default="", metavar="FILE" if name != "username" else "NAME",
                            help=text)


def main(args: argparse.Namespace) -> int:
    from appliance.outputs.mqtt_session import parse_url

    try:
        host, port, tls = parse_url(args.broker)
    except ValueError as exc:
        print(f"fieldsense fleet: --broker {exc}", file=sys.stderr)
        return UNREACHABLE
    view = FleetView(args.group)
    try:
        listen(view, host, port, tls, args)
    except OSError as exc:
        print(f"fieldsense fleet: cannot reach the broker at {host}:{port}: {exc}", file=sys.stderr)
        return UNREACHABLE
    rows = view.rows()
    if output_format(args) == "json":
        print_json(rows)
    else:
        for row in rows:
            print(line(row))
        print(f"{len(rows)} site(s), {sum(r['online'] for r in rows)} online")
    if not rows:
        return UNREACHABLE
    return OK if all(r["online"] for r in rows) else OFFLINE


def listen(view: FleetView, host: str, port: int, tls: bool, args: argparse.Namespace) -> None:
    """Subscribe, feed ``view`` for ``args.wait`` seconds, ask birthless nodes to rebirth."""
    import ssl

    import paho.mqtt.client as mqtt

    from appliance.outputs import sparkplug

    client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="", clean_session=True)
    if args.username:
        password = (Path(args.password_file).read_text("utf-8").strip()
                    if args.password_file else None)
        client.username_pw_set(args.username, password)
    if tls:
        context = ssl.create_default_context(cafile=args.ca or None)
        if args.cert:
            context.load_cert_chain(args.cert, args.key or None)
        client.tls_set_context(context)
    client.on_message = lambda c, u, m: view.feed(m.topic, bytes(m.payload))
    refused: list[str] = []
    client.on_connect = lambda c, u, f, rc, p: refused.append(str(rc)) if rc.is_failure else \
        c.subscribe([(f"spBv1.0/{args.group}/#", 1), (f"{args.group}/+/+", 1)])
    client.connect(host, port, keepalive=30)
    client.loop_start()
    try:
        asked: set[str] = set()
        deadline = time.monotonic() + args.wait
        while time.monotonic() < deadline and not refused:
            time.sleep(0.05)
            for edge in view.wants_rebirth:
                if edge not in asked and not args.no_rebirth:
                    asked.add(edge)
                    client.publish(sparkplug.topic(args.group, "NCMD", edge),
                                   sparkplug.rebirth_command(round(time.time() * 1000)), qos=1)
        if refused:
            raise OSError(f"the broker refused the connection ({refused[0]})")
    finally:
        client.disconnect()
        client.loop_stop()

"""Ask a running daemon how it is, over its Modbus TCP port, and print a summary.

    fieldsense status                         # the built-in site on 127.0.0.1:5020
    fieldsense status --config /etc/fieldsense/site.toml --host 10.0.0.7
    fieldsense status --json

The register map comes from the config (the daemon's own, so the blocks decode by name); a
daemon whose ``map_id`` differs is reported and only its system block is shown. Exit status:
0 running, 1 degraded or not running yet, 2 unreachable or not a fieldsense map.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from datetime import UTC, datetime
from typing import Any

from pymodbus.client import ModbusTcpClient
from pymodbus.exceptions import ModbusException

from appliance import config as config_module
from appliance.commands.dialect import add_config, add_format, config_path, output_format, print_json
from firmware_bridge.decode import decode_block, label
from firmware_bridge.regmap import (
    MAP_VERSION,
    RECORD_ADDRESS,
    Block,
    FaultBit,
    RegisterMap,
    map_for_config,
)

OK, WARNING, UNREACHABLE = 0, 1, 2
HEADER = ("status", "quality", "data_time", "data_time_ms", "sequence")


DESCRIPTION = """\
Ask a running daemon how it is, over its Modbus TCP port, and print a summary: state,
uptime, loop rate and overruns, latched faults, devices, each estimator's latest result, and
the rate rules of the config. Give the daemon's own config, so the blocks decode by name; a
daemon with another register map is reported and only its system block is shown. Exit
status: 0 running, 1 degraded or not running yet, 2 unreachable or not a fieldsense map.

examples:
  fieldsense status
  fieldsense status --config /etc/fieldsense/site.toml --host 10.0.0.7
  fieldsense status --json
"""


class StatusError(Exception):
    """The daemon could not be asked (what and where in the message)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config(parser, "the daemon's config, to decode its blocks by name (default: the built-in site)")
    parser.add_argument("--host", help="daemon address (default: the config's modbus_tcp bind)")
    parser.add_argument("--port", type=int, help="Modbus TCP port (default: the config's)")
    parser.add_argument("--unit", type=int, help="unit id (default: the config's)")
    parser.add_argument("--timeout", type=float, default=3.0, help="seconds per request")
    add_format(parser, ("text", "json"), help_text="text: a summary (default); json: every decoded "
               "register, missing values as null")


def main(args: argparse.Namespace) -> int:
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)  # its errors are reported below
    config = config_module.load(config_path(args), check_devices=False)
    register_map = map_for_config(config)
    host, port, unit = _address(config, args)
    try:
        report = query(host, port, unit, register_map, args.timeout)
    except StatusError as exc:
        print(f"fieldsense status: {exc}", file=sys.stderr)
        return UNREACHABLE
    report["rates"] = rate_rules(config)
    if output_format(args) == "json":
        print_json(report)
    else:
        print(summary(report))
    if not report["map_matches"]:
        return WARNING
    return OK if report["system"]["appliance_state"] == "running" else WARNING


def rate_rules(config: Any) -> dict[str, Any]:
    """The rate rules of the config as they resolve here: ``[loop] cores``, each estimator's
    worker, declared rate, ``rate_hz_at_cores`` table and the rate that runs."""
    return {
        "cores": config.loop.cores, "cores_in_force": config.loop.available_cores(),
        "estimators": {name: {"worker": e.worker, "declared_rate_hz": e.declared_rate_hz,
                              "rate_hz_at_cores": dict(e.rate_hz_at_cores), "rate_hz": e.rate_hz,
                              "rule": e.rate_rule}
                       for name, e in config.estimators.items()},
    }


def _rate_lines(rates: dict[str, Any]) -> list[str]:
    setting = f"[loop] cores = {rates['cores']}" if rates["cores"] else "[loop] cores = 0: detected"
    lines = [f"rate rules of the config with {rates['cores_in_force']} core(s) ({setting}):"]
    for name, e in rates["estimators"].items():
        table = ", ".join(f"{k} core(s): {v:g} Hz" for k, v in e["rate_hz_at_cores"].items())
        lowered = f", lowered from {e['declared_rate_hz']:g} Hz" if e["rule"] else ""
        lines.append(f"  {name}: {e['rate_hz']:g} Hz{lowered}, worker {e['worker']}"
                     + (f"; rate_hz_at_cores {table}" if table else ""))
    return lines


def _address(config: Any, args: argparse.Namespace) -> tuple[str, int, int]:
    tcp = config.outputs.get("modbus_tcp")
    host = args.host or (tcp.bind if tcp and tcp.bind not in ("0.0.0.0", "::") else "127.0.0.1")
    port = args.port if args.port is not None else (tcp.port if tcp else 5020)
    unit = args.unit if args.unit is not None else (tcp.unit_id if tcp else 1)
    return host, port, unit


def query(host: str, port: int, unit: int, register_map: RegisterMap,
          timeout: float = 3.0) -> dict[str, Any]:
    """Read the system block and, when the map matches, every estimator block."""
    where = f"{host}:{port} unit {unit}"
    client = ModbusTcpClient(host, port=port, timeout=timeout, retries=1)
    try:
        if not _connect(client):
            raise StatusError(f"cannot connect to {where} (is the daemon running with "
                              "[outputs.modbus_tcp]?)")
        system_block = register_map.blocks[0]
        system = _read(client, system_block, unit, register_map.word_order, where)
        if system["map_version"] != MAP_VERSION:
            raise StatusError(f"{where} is not a fieldsense register map (map_version "
                              f"{system['map_version']}, expected {MAP_VERSION})")
        matches = system["map_id"] == register_map.identity()
        report: dict[str, Any] = {
            "address": where, "map_matches": matches, "map_id": system["map_id"],
            "expected_map_id": register_map.identity(),
            "system": _named_system(system_block, system, register_map, matches),
            "estimators": {},
        }
        if matches:
            for block in register_map.blocks[1:]:
                values = _read(client, block, unit, register_map.word_order, where)
                report["estimators"][block.name] = _named_estimator(block, values)
            report["recording"] = _recording(client, unit)
        return report
    finally:
        client.close()


def _connect(client: ModbusTcpClient, attempts: int = 3) -> bool:
    """Connect, trying again after a second (a daemon still starting or busy accepting)."""
    for attempt in range(attempts):
        if client.connect():
            return True
        if attempt + 1 < attempts:
            time.sleep(1.0)
    return False


def _read(client: ModbusTcpClient, block: Block, unit: int, word_order: str,
          where: str) -> dict[str, float | int]:
    try:
        reply = client.read_input_registers(block.base, count=block.size, device_id=unit)
    except ModbusException as exc:
        raise StatusError(f"{where}: reading {block.name} (registers {block.base}.."
                          f"{block.base + block.size - 1}) failed: {exc}") from exc
    if reply.isError():
        raise StatusError(f"{where}: reading {block.name} (registers {block.base}.."
                          f"{block.base + block.size - 1}) answered {reply}")
    prefix = f"{block.name}."
    return {name.removeprefix(prefix): v
            for name, v in decode_block(block, reply.registers, word_order).items()}


def _recording(client: ModbusTcpClient, unit: int) -> dict[str, int] | None:
    """The record command's registers: seconds left, messages dropped, MB written (None when
    the daemon does not answer them)."""
    try:
        reply = client.read_holding_registers(RECORD_ADDRESS, count=3, device_id=unit)
    except ModbusException:
        return None
    if reply.isError():
        return None
    left, dropped, megabytes = reply.registers
    return {"seconds_left": left, "dropped": dropped, "megabytes": megabytes}


def _named_system(block: Block, values: dict[str, float | int], register_map: RegisterMap,
                  matches: bool) -> dict[str, Any]:
    fields = {f.name.removeprefix("system."): f for f in block.fields}
    named: dict[str, Any] = {}
    for name, number in values.items():
        if name.startswith("reserved"):
            continue
        if name.startswith("device."):
            if matches:
                named.setdefault("devices", {})[name.split(".")[1]] = label(fields[name], number)
            continue
        named[name] = label(fields[name], number) if fields[name].labels else number
    return named


def _named_estimator(block: Block, values: dict[str, float | int]) -> dict[str, Any]:
    fields = {f.name.removeprefix(f"{block.name}."): f for f in block.fields}
    seconds, ms = values["data_time"], values["data_time_ms"]
    return {
        "type": block.type,
        "status": label(fields["status"], values["status"]),
        "quality": values["quality"] / 1000.0,
        "data_time": seconds + ms / 1000.0 if seconds else None,
        "sequence": values["sequence"],
        "values": {name: label(fields[name], v) if fields[name].labels else v
                   for name, v in values.items() if name not in HEADER},
    }


def summary(report: dict[str, Any]) -> str:
    """The human text: one paragraph for the appliance, a line per device and estimator."""
    s = report["system"]
    wall = datetime.fromtimestamp(s["wall_time"], UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
    lines = [
        f"fieldsense at {report['address']}: {s['appliance_state'].upper()}, up "
        f"{_duration(s['uptime'])}, clock {wall}, heartbeat {s['heartbeat']}",
        f"loop {s['loop_rate']:.1f} Hz (target {s['target_rate']:.1f}), tick p99 "
        f"{s['p99_tick']:.1f} ms, worst {s['worst_tick']:.1f} ms, overruns {s['overruns']}, "
        f"skipped {s['skipped_ticks']}, estimator errors {s['estimator_errors']}",
        f"faults latched: {_faults(s['fault_flags'])}",
    ]
    lines += _extra_counters(s)
    if "rates" in report:
        lines += _rate_lines(report["rates"])
    if not report["map_matches"]:
        lines.append(f"register map id {report['map_id']} is not this config's "
                     f"({report['expected_map_id']}): pass --config with the daemon's config "
                     "to decode devices and estimators")
        return "\n".join(lines)
    recording = report.get("recording")
    if recording is not None:
        lines.append(f"recording: {recording['seconds_left']} s left, {recording['megabytes']} MB, "
                     f"{recording['dropped']} dropped" if recording["seconds_left"] else
                     f"recording: none under way ({recording['dropped']} dropped since start)")
    lines.append("devices: " + ", ".join(f"{n} {state}" for n, state in s.get("devices", {}).items()))
    width = max((len(n) for n in report["estimators"]), default=0)
    for name, e in report["estimators"].items():
        when = (datetime.fromtimestamp(e["data_time"], UTC).strftime("%H:%M:%S.%f")[:-3]
                if e["data_time"] else "--")
        shown = ", ".join(f"{k}={_number(v)}" for k, v in list(e["values"].items())[:6])
        lines.append(f"  {name:<{width}}  {e['status']:<11} q {e['quality']:.2f}  data {when}  {shown}")
    return "\n".join(lines)


KNOWN = {"map_version", "heartbeat", "appliance_state", "fault_flags", "map_id", "device_count",
         "estimator_count", "uptime", "wall_time", "loop_rate", "target_rate", "worst_tick",
         "p99_tick", "overruns", "skipped_ticks", "estimator_errors", "devices"}


def _extra_counters(system: dict[str, Any]) -> list[str]:
    """Counters of the system block not in the paragraph above (e.g. fault counters)."""
    extra = {k: v for k, v in system.items() if k not in KNOWN}
    return ["counters: " + ", ".join(f"{k} {_number(v)}" for k, v in extra.items())] if extra else []


FAULT_NAMES = {bit: name.lower().replace("_", " ") for name, bit in vars(FaultBit).items()
               if isinstance(bit, int) and not name.startswith("_")}


def _faults(flags: int) -> str:
    names = [text for bit, text in FAULT_NAMES.items() if flags & bit]
    unknown = flags & ~sum(FAULT_NAMES)
    if unknown:
        names.append(f"other bits 0x{unknown:04x}")
    return ", ".join(names) or "none"


def _duration(seconds: float) -> str:
    seconds = int(seconds)
    days, rest = divmod(seconds, 86400)
    text = f"{rest // 3600:d} h {rest % 3600 // 60:02d} min {rest % 60:02d} s"
    return f"{days} d {text}" if days else text


def _number(value: Any) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.4g}"
    return str(value)

"""Fault-suite figures (``fieldsense bench faults``): each fault of ``appliance.harness.faults.suite``
injected in one run on the simulated clock, with its detection and recovery time (simulated s).
``section(config)`` is the piece ``fieldsense bench appliance`` can add as its faults section."""

from __future__ import annotations

import argparse
import logging
from typing import Any

from appliance import config as config_module
from appliance.config import Config
from appliance.harness.faults.suite import run_faults


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default=None,
                        help="site to run the faults on (default: the built-in site)")
    parser.add_argument("--light", action="store_true",
                        help="run on the fault suite's light CI site instead")
    parser.add_argument("--speed", type=float, default=1.0,
                        help="simulated time at most this many times real time")
    parser.add_argument("--no-containment", action="store_true",
                        help="skip the containment section (hostile OPC UA clients, a vanishing "
                             "RTU port, a full spool disk, SIGTERM at start-up; real clock)")
    parser.add_argument("--attack-s", type=float, default=15.0,
                        help="seconds the oversized OPC UA message is streamed")


def section(config: Config | None = None, speed: float = 1.0) -> dict[str, Any]:
    """{"faults": records, "all_ok": bool, "report": lines}."""
    # the malformed-frame step's client is answered with exceptions on purpose: its pymodbus
    # decoding complaints are not the suite's findings (the gate's own log lines are)
    client_log = logging.getLogger("pymodbus.logging")
    level = client_log.level
    client_log.setLevel(logging.CRITICAL)
    try:
        records = run_faults(config, speed=speed)
    finally:
        client_log.setLevel(level)
    lines = [f"{'fault':40s} {'injected s':>10s} {'detected s':>10s} {'recovered s':>11s}  ok"]
    for r in records:
        def figure(value: float | None) -> str:
            return "-" if value is None else f"{value:.3f}"

        lines.append(f"{r['fault']:40s} {figure(r['injected_at_s']):>10s} "
                     f"{figure(r['detected_after_s']):>10s} {figure(r['recovered_after_s']):>11s}  "
                     f"{'yes' if r['ok'] else 'NO'}")
        lines.append(f"    detected: {r['how_detected']}")
        lines.append(f"    recovered: {r['register_evidence']['recovered']}")
    return {"faults": records, "all_ok": all(r["ok"] for r in records), "report": lines}


def run(args: argparse.Namespace) -> dict[str, Any]:
    config = None if args.light else config_module.load(args.config)
    figures = section(config, args.speed)
    if not args.no_containment:
        from appliance.harness.faults.containment import containment

        figures["containment"] = contained = containment(args.attack_s)
        figures["report"] += ["", "containment (real clock):", *contained["report"]]
    return figures

"""Run the appliance daemon (the built-in simulated site when no --config is given)."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from types import FrameType

from appliance import config as config_module
from appliance.cli import setup_logging
from appliance.daemon import Appliance
from appliance.sdnotify import Notifier
from appliance.statusline import StatusLine

log = logging.getLogger("fieldsense.run")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="TOML config (default: built-in site)")
    parser.add_argument("--duration", type=float, metavar="SECONDS",
                        help="stop cleanly after this many seconds")
    parser.add_argument("--log-level", default="info",
                        choices=["debug", "info", "warning", "error"])
    parser.add_argument("--log-format", default="text", choices=["text", "json"],
                        help="json: one object per line (for journald or a log shipper)")
    parser.add_argument("--status", choices=["auto", "on", "off"], default="auto",
                        help="live status line on stderr (auto: when stderr is a terminal)")


def main(args: argparse.Namespace) -> int:
    setup_logging(args.log_level, args.log_format)
    config = config_module.load(args.config)
    appliance = Appliance(config)
    notifier = Notifier(appliance.clock)
    show = args.status == "on" or (args.status == "auto" and sys.stderr.isatty())
    if show:
        status = StatusLine(appliance.clock, config.loop.status_interval_s)
        appliance.loop.tick_hooks.append(status.on_tick)
        for handler in logging.getLogger().handlers:
            handler.addFilter(status.filter)
    appliance.loop.tick_hooks.append(notifier.on_tick)

    def stop(signum: int, _frame: FrameType | None) -> None:
        log.info("signal %s: stopping", signal.Signals(signum).name)
        appliance.stop()

    def reopen(_signum: int, _frame: FrameType | None) -> None:
        log.info("SIGHUP: reopening output files")
        appliance.reopen_outputs()

    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    previous[signal.SIGHUP] = signal.signal(signal.SIGHUP, reopen)
    try:
        appliance.start()
        log.info("running %s: %d device(s), %d estimator(s), loop %.3g Hz, %d core(s) (%s)",
                 config.site.name, len(appliance.devices), len(appliance.loop.runners),
                 config.loop.rate_hz, config.loop.available_cores(), config.source)
        notifier.ready()
        appliance.run(duration=args.duration)
    finally:
        notifier.stopping()
        if show:
            status.clear()
        appliance.close()
        notifier.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    system = appliance.loop.system_status()
    log.info("stopped after %d ticks: %d overruns, %d estimator errors",
             system.ticks_run, system.overruns, system.estimator_errors)
    return 0

"""Run the appliance daemon (the built-in simulated site when no --config is given)."""

from __future__ import annotations

import argparse
import logging
import signal
import sys

from appliance import config as config_module
from appliance import stop_signals
from appliance.cli import setup_logging
from appliance.daemon import Appliance
from appliance.sdnotify import Notifier
from appliance.statusline import StatusLine

log = logging.getLogger("fieldsense.run")


DESCRIPTION = """\
Run the appliance: read the site's devices, run its estimators at fixed rates and serve the
results on the outputs its config names (Modbus, serial sentences, MQTT, OPC UA, JSON lines),
until stopped (Ctrl-C, SIGTERM) or --duration has passed. Without --config it runs the
built-in simulated demo site: every device simulated, Modbus TCP on 127.0.0.1:5020. On a
terminal a status line shows the loop, each estimator's latest result and the devices.

examples:
  fieldsense run
  fieldsense run --config /etc/fieldsense/site.toml --log-format json
"""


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
    stop_signals.install()  # again, in case main was called without the CLI's early install
    setup_logging(args.log_level, args.log_format)
    try:
        return _run(args)
    finally:
        stop_signals.restore()


def _run(args: argparse.Namespace) -> int:
    config = config_module.load(args.config)
    if stop_signals.requested.is_set():
        log.info("stop asked for before start-up: not starting")
        return 0
    appliance = Appliance(config)  # closes what it started if it fails
    stop_signals.on_stop(lambda signum: _stop(appliance, signum))
    notifier = Notifier(appliance.clock)
    show = args.status == "on" or (args.status == "auto" and sys.stderr.isatty())
    if show:
        status = StatusLine(appliance.clock, config.loop.status_interval_s,
                            site_zone=config.site.timezone if config.site.site_time else "")
        appliance.loop.tick_hooks.append(status.on_tick)
        for handler in logging.getLogger().handlers:
            handler.addFilter(status.filter)
    appliance.loop.tick_hooks.append(notifier.on_tick)

    def reopen() -> None:
        log.info("SIGHUP: reopening output files")
        appliance.reopen_outputs()

    stop_signals.on_hangup(reopen)
    try:
        if not stop_signals.requested.is_set():
            appliance.start()
        if stop_signals.requested.is_set():
            log.info("stop asked for during start-up: closing what was started")
        else:
            log.info("running %s: %d device(s), %d estimator(s), loop %.3g Hz, %d core(s) (%s)",
                     config.site.name, len(appliance.devices), len(appliance.loop.runners),
                     config.loop.rate_hz, config.loop.available_cores(), config.source)
            if config.site.site_time:
                log.info("site clock: starts at %s local time (site_time), %+.2f h from the real "
                         "clock; every time given out is on it", config.site.site_time,
                         config.site.clock_offset_s() / 3600.0)
            notifier.ready()
            appliance.run(duration=args.duration)
    finally:
        notifier.stopping()
        if show:
            status.clear()
        appliance.close()
        notifier.close()
    system = appliance.loop.system_status()
    log.info("stopped after %d ticks: %d overruns, %d estimator errors",
             system.ticks_run, system.overruns, system.estimator_errors)
    return 0


def _stop(appliance: Appliance, signum: int) -> None:
    log.info("signal %s: stopping", signal.Signals(signum).name)
    appliance.stop()

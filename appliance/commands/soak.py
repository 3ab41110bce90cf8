"""Soak the appliance on the simulated clock and report memory growth, tick drift and errors."""

from __future__ import annotations

import argparse
import json

from appliance import config as config_module
from appliance.cli import setup_logging
from appliance.soak import soak


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--hours", type=float, default=1.0, help="simulated hours to run")
    parser.add_argument("--config", metavar="FILE", help="TOML config (default: built-in site)")
    parser.add_argument("--sample-minutes", type=float, default=10.0,
                        help="simulated minutes between samples")
    parser.add_argument("--max-growth-mb", type=float, default=20.0,
                        help="resident memory growth that fails the soak (MiB)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")


def main(args: argparse.Namespace) -> int:
    setup_logging("warning")
    config = config_module.load(args.config)
    figures = soak(config, args.hours, args.sample_minutes)
    figures["max_growth_mb"] = args.max_growth_mb
    figures["passed"] = figures["rss_growth_mb"] <= args.max_growth_mb
    if args.json:
        print(json.dumps(figures, indent=2))
    else:
        print(f"soak of {figures['sim_hours']:g} simulated h in {figures['real_s']:.0f} s "
              f"({figures['speedup']:.1f}x real time), {figures['ticks']} ticks")
        print(f"resident memory {figures['rss_start_mb']:.1f} -> {figures['rss_end_mb']:.1f} MiB "
              f"(growth {figures['rss_growth_mb']:+.1f} MiB, bound {args.max_growth_mb:g} MiB: "
              f"{'ok' if figures['passed'] else 'EXCEEDED'})")
        print(f"real time per tick {figures['tick_ms_first']:.2f} -> {figures['tick_ms_last']:.2f} ms "
              f"(drift {figures['tick_drift_pct']:+.1f} %)")
        print(f"estimator errors {figures['estimator_errors']}, device errors "
              f"{figures['device_errors']}, overruns {figures['overruns']}")
    return 0 if figures["passed"] else 1

"""Soak the appliance on the simulated clock and report memory growth, tick drift, errors and
register consistency."""

from __future__ import annotations

import argparse
import sys
import time

from appliance.cli import setup_logging
from appliance.commands.dialect import add_config, add_format, config_path, output_format, print_json
from appliance.harness.soak.run import Window, soak_figures
from drivers.frames import parse_time

SOAK_START = "2026-06-21T02:00:00Z"


DESCRIPTION = """\
Soak the appliance: run a site on a simulated clock (hours in minutes) and report memory
growth, tick-time drift, errors and register consistency read over Modbus TCP while it runs.
Exit status 1 when a bound is broken. On a terminal a line is shown per sample window.

examples:
  fieldsense soak --hours 2
  fieldsense soak --config /etc/fieldsense/site.toml --hours 24 --json > soak.json
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--hours", type=float, default=1.0, help="simulated hours to run")
    add_config(parser, "TOML config of the site to soak (default: the built-in soak site: every "
               "estimator of the demo site, JSON lines and Modbus TCP)")
    parser.add_argument("--start", default=SOAK_START,
                        help="simulated wall time the soak begins at, ISO-8601 with offset "
                        "(default: %(default)s, before sunrise at the built-in soak site)")
    parser.add_argument("--sample-minutes", type=float, default=10.0,
                        help="simulated minutes between memory and tick-time samples")
    parser.add_argument("--check-s", type=float, default=30.0,
                        help="simulated seconds between in-tick register checks over Modbus TCP")
    parser.add_argument("--no-live-reads", action="store_true",
                        help="skip the Modbus client that reads blocks while the loop runs")
    parser.add_argument("--max-growth-mb", type=float, default=20.0,
                        help="resident memory growth that fails the soak (MiB)")
    add_format(parser, ("text", "json"), help_text="text: the report (default); json: the figures, "
               "missing values as null")
    parser.add_argument("--progress", choices=("auto", "on", "off"), default="auto", nargs="?",
                        const="on", help="a line per sample window on stderr (auto, the default: "
                        "when stderr is a terminal; --progress alone: on)")


def show_progress(window: Window) -> None:
    print(f"{time.strftime('%H:%M:%S')} sim {window.sim_hours:6.2f} h  rss {window.rss_mb:7.1f} MiB  "
          f"tick median {window.tick_ms_median:.3f} ms mean {window.tick_ms_mean:.3f} ms  "
          f"real s per sim s {window.real_s_per_sim_s:.4f}  errors {window.estimator_errors}/"
          f"{window.device_errors}", file=sys.stderr, flush=True)


def _progress_on(choice: str) -> bool:
    return choice == "on" or (choice == "auto" and sys.stderr.isatty())


def verdict(figures: dict, max_growth_mb: float) -> list[str]:
    """Why the soak failed (empty: passed)."""
    registers = figures["registers"]
    problems = []
    if figures["rss_growth_mb"] > max_growth_mb:
        problems.append(f"memory grew {figures['rss_growth_mb']:.1f} MiB > {max_growth_mb:g} MiB")
    if figures["ticks"] != figures["ticks_scheduled"]:
        problems.append(f"{figures['ticks']} ticks ran of {figures['ticks_scheduled']} scheduled")
    if figures["estimator_errors"] or figures["lockstep_timeouts"]:
        problems.append("estimator errors or lockstep timeouts")
    wrong = registers["mismatches"] + registers["heartbeat_errors"] + registers["map_id_changes"] + \
        registers["live_torn"] + registers["live_heartbeat_backwards"] + registers["read_errors"]
    if wrong:
        problems.append(f"{wrong} register inconsistencies or read errors")
    return problems


def main(args: argparse.Namespace) -> int:
    setup_logging("warning")
    try:
        parse_time(args.start)
    except ValueError as exc:
        print(f"fieldsense soak: --start {args.start!r}: {exc}", file=sys.stderr)
        return 2
    figures = soak_figures(config_path(args), args.hours, sample_minutes=args.sample_minutes,
                           check_s=args.check_s, live_reads=not args.no_live_reads,
                           progress=show_progress if _progress_on(args.progress) else None,
                           start=args.start)
    problems = verdict(figures, args.max_growth_mb)
    figures["max_growth_mb"] = args.max_growth_mb
    figures["problems"] = problems
    figures["passed"] = not problems
    if output_format(args) == "json":
        print_json(figures)
    else:
        print("\n".join(report(figures)))
    return 0 if figures["passed"] else 1


def report(f: dict) -> list[str]:
    r = f["registers"]
    lines = [
        f"soak of {f['sim_hours']:g} simulated h: run {f['run_s']:.0f} s real "
        f"({f['speedup']:.1f}x real time; {f['speedup_with_startup']:.1f}x with {f['startup_s']:.0f} s "
        f"start-up), {f['ticks']} of {f['ticks_scheduled']} scheduled ticks at {f['loop_rate_hz']:g} Hz",
        f"resident memory {f['rss_start_mb']:.1f} -> {f['rss_end_mb']:.1f} MiB (growth "
        f"{f['rss_growth_mb']:+.1f} MiB, trend {f['rss_trend_mb_per_h']:+.2f} MiB/h, bound "
        f"{f['max_growth_mb']:g} MiB), peak {f['peak_rss_mb']:.0f} MiB",
        f"real time per tick: median {f['tick_ms_first']:.3f} -> {f['tick_ms_last']:.3f} ms "
        f"({f['tick_drift_pct']:+.1f} %), mean {f['tick_ms_mean_first']:.3f} -> "
        f"{f['tick_ms_mean_last']:.3f} ms ({f['tick_mean_drift_pct']:+.1f} %)",
        f"errors: estimator {f['estimator_errors']}, device {f['device_errors']} "
        f"(reconnects {f['device_reconnects']}), overruns {f['overruns']}, lockstep timeouts "
        f"{f['lockstep_timeouts']}; logged {sum(f['log_warnings_errors'].values())} warnings/errors",
        f"registers: {r['checks']} in-tick checks ({r['blocks_read']} blocks, {r['fields_checked']} "
        f"fields): {r['mismatches']} mismatches, {r['heartbeat_errors']} heartbeat errors, "
        f"{r['map_id_changes']} map_id changes; {r['live_reads']} live reads: {r['live_torn']} torn, "
        f"{r['live_heartbeat_backwards']} heartbeat backwards; {r['read_errors']} read errors",
        "devices:",
    ]
    for name, d in f["devices"].items():
        lines.append(f"  {name:12s} {d['url']}: {d['samples']} samples ({d['rate_hz']:.2f}/s), "
                     f"{d['errors']} errors, {d['state']}")
    lines.append("estimators (real ms per step; p99 of the last 10000 steps):")
    for name, e in f["estimators"].items():
        lines.append(f"  {name:12s} declared {e['declared_rate_hz']:g} Hz, ran {e['runs']} "
                     f"({e['achieved_rate_hz']:.3f} Hz, {e['worker']}), {e['real_ms_mean']:.1f} ms "
                     f"mean, {e['real_ms_p99_recent']:.1f} p99, {e['real_ms_max']:.0f} max, "
                     f"errors {e['errors']}, last {e['status']}")
    lines.append(f"outputs: {', '.join(f['outputs'])}; JSON lines written: {f['jsonl_lines']}")
    lines += [f"PROBLEM: {p}" for p in f["problems"]] or ["passed"]
    return lines

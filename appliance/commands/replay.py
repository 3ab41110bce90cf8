"""Play a recording through the daemon and its loop."""

from __future__ import annotations

import argparse
import sys

DESCRIPTION = """\
Play a recording (fieldsense record) through the same daemon and loop as a site: each
recorded device is replaced by an mcap:// device of the recording (its frames with the
recorded calibration, the tracker's recorded bytes through the FASTRAK framer), the
estimators are the recording's own config's (or --config's), and the only output is --jsonl
(overwritten; no line is dropped). At the recorded timing by default, --speed X times faster;
--speed 0 runs on a simulated clock from the recording's first log time with every sample
delivered in lockstep, every estimator inline and the config's own rates, so two replays
write identical lines.

A recording the daemon made (the record command) also holds every published result with
the inputs its step used: --steps feeds each estimator exactly those inputs, step by step,
and prints per estimator how many results equal the live ones (exit 1 when any differs).

examples:
  fieldsense replay site.mcap --speed 0 --jsonl results.jsonl
  fieldsense replay /var/lib/fieldsense/recordings/site-20260621T100000.000000Z-command.mcap --steps
  fieldsense replay site.mcap --config new-eye.toml --jsonl eye.jsonl --speed 4
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", metavar="FILE.mcap", help="a recording of fieldsense record")
    parser.add_argument("--config", metavar="FILE", default=None,
                        help="estimators from this config (default: the recording's own); its "
                             "devices and outputs are replaced")
    parser.add_argument("--jsonl", metavar="OUT", default=None,
                        help="write every result as JSON lines here (overwrites)")
    parser.add_argument("--speed", type=float, default=1.0, metavar="X",
                        help="1: the recorded timing (default); X: X times faster; 0: lockstep "
                             "on a simulated clock, as fast as it goes, reproducible")
    parser.add_argument("--steps", action="store_true",
                        help="a daemon recording: replay each step with the inputs it used and "
                             "compare with the results published live")


def main(args: argparse.Namespace) -> int:
    from appliance.commands.dialect import Working
    from appliance.recording.replay import replay

    if args.steps:
        return _steps(args.recording)

    with Working("replay"):
        figures = replay(args.recording, args.config, args.jsonl, args.speed)
    note = " (the recording ends early: it was cut short)" if figures["truncated"] else ""
    print(f"{args.recording}: {figures['ticks']} ticks of {', '.join(figures['devices'])}, "
          f"{figures['lines']} lines{note}", file=sys.stderr)
    return 0


def _steps(path: str) -> int:
    from appliance.commands.dialect import Working
    from appliance.recording.steps import RELATIVE, replay_steps

    with Working("replay --steps"):
        figures = replay_steps(path)
    for name, got in figures.items():
        print(f"{name}: {got.steps} steps replayed, {got.equal} equal to the live results, "
              f"{got.within} within {RELATIVE:g} relative, {got.differ} different, "
              f"{got.missing} not run (inputs not recorded); from live step {got.first_step}, "
              f"{got.gaps} live steps dropped"
              + (f"; first difference: {got.first_difference}" if got.first_difference else ""))
    return 1 if any(got.differ for got in figures.values()) else 0

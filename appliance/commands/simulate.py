"""Write simulated data sets (frames, ground truth, training sets) for offline tools and benchmarks."""

from __future__ import annotations

import argparse
import importlib

# what -> module with ``add_simulate_arguments(parser)`` and ``simulate_main(args) -> int``
SIMULATE: dict[str, str] = {
    "testcard": "simulator.writer",
    "gestures": "simulator.gestures",
    "tracker": "simulator.tracker",
    "stereo": "simulator.stereo_writer",
    "outdoor": "simulator.outdoor",
    "eye": "simulator.eye",
    "surveillance": "simulator.surveillance",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="what", metavar="WHAT")
    sub.required = True
    for what, module_name in SIMULATE.items():
        module = importlib.import_module(module_name)
        doc = (module.__doc__ or "").strip().splitlines()[0] if module.__doc__ else ""
        command = sub.add_parser(what, help=doc, description=module.__doc__)
        module.add_simulate_arguments(command)
        command.set_defaults(simulate=module.simulate_main)


def main(args: argparse.Namespace) -> int:
    return int(args.simulate(args) or 0)

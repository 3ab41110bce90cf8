"""Run a benchmark and print its figures (``all`` runs every one with its defaults)."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from typing import Any

from appliance.harness.bench import BENCHES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=[*BENCHES, "all"], help="which benchmark")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    parser.add_argument("rest", nargs=argparse.REMAINDER, help="the benchmark's own options")


def main(args: argparse.Namespace) -> int:
    names = list(BENCHES) if args.name == "all" else [args.name]
    args.json = args.json or "--json" in args.rest  # also after the name: bench NAME --json
    figures: dict[str, Any] = {}
    for name in names:
        module = importlib.import_module(BENCHES[name])
        parser = argparse.ArgumentParser(prog=f"fieldsense bench {name}", description=module.__doc__)
        module.add_arguments(parser)
        rest = [a for a in args.rest if a != "--json"] if args.name != "all" else []
        own = parser.parse_args(rest)
        figures[name] = module.run(own)
    if args.json:
        print(json.dumps(figures if len(names) > 1 else figures[names[0]], indent=2))
    else:
        for name, result in figures.items():
            print(f"== bench {name}")
            for line in result.get("report", []):
                print(line)
    sys.stdout.flush()
    return 0

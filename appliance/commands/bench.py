"""Run a benchmark and print its figures (``all`` runs every one with its defaults).

``--datasets DIR`` (anywhere on the line) names the folder holding the real datasets under their
usual names (kitti-06-excerpt, eye-inp, gesture-utd-mhad, cdnet-busStation); a bench's own
option (``--kitti DIR`` ...) overrides it. Without either, the real-data parts are skipped."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path
from typing import Any

from appliance.errors import DatasetError
from appliance.harness.bench import BENCHES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=[*BENCHES, "all"], help="which benchmark")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    parser.add_argument("--datasets", type=Path, default=None, metavar="DIR",
                        help="folder holding the real datasets under their usual names")
    parser.add_argument("rest", nargs=argparse.REMAINDER, help="the benchmark's own options")


def _take_datasets(rest: list[str]) -> tuple[Path | None, list[str]]:
    """``--datasets DIR`` (or ``--datasets=DIR``) given after the bench name, and the rest."""
    for index, arg in enumerate(rest):
        if arg == "--datasets":
            if index + 1 >= len(rest):
                raise DatasetError("--datasets needs a folder")
            return Path(rest[index + 1]), rest[:index] + rest[index + 2:]
        if arg.startswith("--datasets="):
            return Path(arg.split("=", 1)[1]), rest[:index] + rest[index + 1:]
    return None, rest


def main(args: argparse.Namespace) -> int:
    names = list(BENCHES) if args.name == "all" else [args.name]
    args.json = args.json or "--json" in args.rest  # also after the name: bench NAME --json
    datasets, args.rest = _take_datasets(list(args.rest))
    datasets = datasets or args.datasets
    if datasets is not None and not datasets.is_dir():
        raise DatasetError(f"--datasets {datasets}: no such folder")
    figures: dict[str, Any] = {}
    for name in names:
        module = importlib.import_module(BENCHES[name])
        parser = argparse.ArgumentParser(prog=f"fieldsense bench {name}", description=module.__doc__)
        module.add_arguments(parser)
        rest = [a for a in args.rest if a != "--json"] if args.name != "all" else []
        own = parser.parse_args(rest)
        own.datasets = datasets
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

"""Run a benchmark and print its figures (``all`` runs every one with its defaults).

``--datasets DIR`` (anywhere on the line) names the folder holding the real datasets under their
usual names (kitti-06-excerpt, eye-inp, gesture-utd-mhad, cdnet-busStation); a bench's own
option (``--kitti DIR`` ...) overrides it. Without either, the real-data parts are skipped."""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path
from typing import Any

from appliance.commands.dialect import add_format, output_format, print_json
from appliance.errors import ConfigError, DatasetError
from appliance.harness.bench import BENCHES

DESCRIPTION = """\
Run a benchmark and print its figures: each bench measures the appliance or an estimator
on simulated data and, given the real datasets, on those; `all` runs every bench with its
defaults. A bench's own options follow its name (fieldsense bench NAME --help lists them).

--datasets DIR (anywhere on the line) names the folder holding the real datasets under their
usual names (kitti-06-excerpt, eye-inp, gesture-utd-mhad, cdnet-busStation); a bench's own
option (such as --kitti DIR) overrides it. Without either, the real-data parts are skipped.

examples:
  fieldsense bench eye --datasets ~/datasets
  fieldsense bench all --datasets ~/datasets --json > figures.json
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=[*BENCHES, "all"], help="which benchmark")
    add_format(parser, ("text", "json"), help_text="text: the report lines (default); json: the "
               "figures as one object, missing values as null")
    parser.add_argument("--datasets", type=Path, default=None, metavar="DIR",
                        help="folder holding the real datasets under their usual names")
    parser.add_argument("rest", nargs=argparse.REMAINDER, help="the benchmark's own options")


def _take(option: str, rest: list[str]) -> tuple[str | None, list[str]]:
    """The value of ``option VALUE`` (or ``option=VALUE``) given after the bench name, and the rest."""
    for index, arg in enumerate(rest):
        if arg == option:
            if index + 1 >= len(rest):
                raise DatasetError(f"{option} needs a value")
            return rest[index + 1], rest[:index] + rest[index + 2:]
        if arg.startswith(f"{option}="):
            return arg.split("=", 1)[1], rest[:index] + rest[index + 1:]
    return None, rest


def _take_datasets(rest: list[str]) -> tuple[Path | None, list[str]]:
    """``--datasets DIR`` given after the bench name, and the rest."""
    folder, rest = _take("--datasets", rest)
    return (Path(folder) if folder is not None else None), rest


def _take_format(args: argparse.Namespace) -> None:
    """``--json`` or ``--format FORMAT`` also after the bench name (bench NAME --json)."""
    args.json = args.json or "--json" in args.rest
    chosen, args.rest = _take("--format", [a for a in args.rest if a != "--json"])
    if chosen is not None:
        if chosen not in ("text", "json"):
            raise ConfigError(f"--format {chosen}: choose text or json")
        args.format = chosen


def main(args: argparse.Namespace) -> int:
    names = list(BENCHES) if args.name == "all" else [args.name]
    _take_format(args)
    datasets, args.rest = _take_datasets(list(args.rest))
    datasets = datasets or args.datasets
    if datasets is not None and not datasets.is_dir():
        raise DatasetError(f"--datasets {datasets}: no such folder")
    figures: dict[str, Any] = {}
    for name in names:
        module = importlib.import_module(BENCHES[name])
        parser = argparse.ArgumentParser(prog=f"fieldsense bench {name}", description=module.__doc__)
        module.add_arguments(parser)
        rest = list(args.rest) if args.name != "all" else []
        own = parser.parse_args(rest)
        own.datasets = datasets
        figures[name] = module.run(own)
    if output_format(args) == "json":
        print_json(figures if len(names) > 1 else figures[names[0]])
    else:
        for name, result in figures.items():
            print(f"== bench {name}")
            for line in result.get("report", []):
                print(line)
    sys.stdout.flush()
    return 0

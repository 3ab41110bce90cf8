"""The options every command spells the same way: ``--config FILE``, ``--format`` (with
``--json`` as its alias), strict JSON printing and the progress lines. A new command uses these
instead of its own spellings, so ``fieldsense`` speaks one dialect:

    def add_arguments(parser):
        add_config(parser)
        add_format(parser, ("text", "json"))

    def main(args):
        config = config_module.load(config_path(args))
        ...
        if output_format(args) == "json":
            print_json(figures)

and a module-level ``DESCRIPTION`` (what it does, its inputs and outputs, an example) is its
--help text. Work of more than a few seconds shows ``Progress`` (counted items) or ``Working``
(a stage and the time spent) on a terminal."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from appliance.errors import ConfigError
from appliance.progress import Progress, Working
from appliance.strict_json import dumps

__all__ = ["Progress", "Working", "add_config", "add_format", "config_path", "dumps", "output_format",
           "print_json"]

DEFAULT_CONFIG_HELP = "TOML config (default: the built-in simulated site)"


def add_config(parser: argparse.ArgumentParser, help_text: str = DEFAULT_CONFIG_HELP,
               positional: bool = False) -> None:
    """``--config FILE``; ``positional``: also the older ``command FILE`` form, kept as a
    deprecated alias (a warning says to use --config)."""
    parser.add_argument("--config", metavar="FILE", help=help_text)
    if positional:
        parser.add_argument("config_positional", nargs="?", metavar="FILE",
                            help="deprecated: the same as --config FILE")


def config_path(args: argparse.Namespace) -> str | None:
    """The config file named on the command line (``--config``, or the deprecated positional)."""
    given = getattr(args, "config_positional", None)
    if given is not None:
        print("fieldsense: warning: a config file as a positional argument is deprecated; "
              f"use --config {given}", file=sys.stderr)
        if args.config is not None and args.config != given:
            raise ConfigError(f"two config files given: --config {args.config} and {given}")
        return str(given)
    return args.config


def add_format(parser: argparse.ArgumentParser, choices: tuple[str, ...] = ("text", "json"),
               default: str = "text", help_text: str = "") -> None:
    """``--format CHOICE`` and, when json is a choice, ``--json`` as the alias of ``--format json``."""
    parser.add_argument("--format", choices=choices, default=None,
                        help=help_text or f"output format (default: {default})")
    if "json" in choices:
        parser.add_argument("--json", action="store_true", help="the same as --format json")
    parser.set_defaults(format_default=default)


def output_format(args: argparse.Namespace) -> str:
    """The format asked for: ``--format``, ``--json``, or the command's default."""
    if getattr(args, "json", False):
        if args.format not in (None, "json"):
            raise ConfigError(f"--json and --format {args.format} disagree")
        return "json"
    return args.format or args.format_default


def print_json(value: Any) -> None:
    """``value`` on stdout as strict JSON (null for missing or non-finite numbers)."""
    sys.stdout.write(dumps(value) + "\n")


"""Validate a config file and print it resolved, or print every problem found."""

from __future__ import annotations

import argparse

from appliance import config as config_module


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", nargs="?", help="TOML config (default: the built-in site)")


def main(args: argparse.Namespace) -> int:
    config = config_module.load(args.file)
    print(config_module.describe_config(config), end="")
    return 0

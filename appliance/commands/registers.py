"""Print the Modbus register map of a config (default: the built-in one)."""

from __future__ import annotations

import argparse
import os
import sys

from appliance import config as config_module


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="TOML config (default: built-in site)")
    parser.add_argument("--format", choices=["markdown", "json", "csv"], default="markdown",
                        help="markdown (docs/registers.md), json (the integrators' contract), csv")


def main(args: argparse.Namespace) -> int:
    # depthai (imported when a config names a depthai device) prints warnings on stdout
    os.environ.setdefault("DEPTHAI_LEVEL", "error")
    from firmware_bridge.mapdoc import FORMATS
    from firmware_bridge.regmap import map_for_config

    register_map = map_for_config(config_module.load(args.config, check_devices=False))
    sys.stdout.write(FORMATS[args.format](register_map))
    return 0

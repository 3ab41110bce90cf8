"""Print the Modbus register map of a config (default: the built-in one)."""

from __future__ import annotations

import argparse
import os
import sys

from appliance import config as config_module
from appliance.commands.dialect import add_config, add_format, config_path, output_format

DESCRIPTION = """\
Print the Modbus register map a config produces: every block, register address, type,
unit and meaning. The map follows from the config alone (no daemon is asked).

examples:
  fieldsense registers --config /etc/fieldsense/site.toml
  fieldsense registers --format json > register-map.json
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config(parser)
    add_format(parser, ("markdown", "text", "json", "csv"), default="markdown",
               help_text="markdown (default) or text: the tables of the register reference; json: "
               "the integrators' contract; csv: one row a register")


def main(args: argparse.Namespace) -> int:
    # depthai (imported when a config names a depthai device) prints warnings on stdout
    os.environ.setdefault("DEPTHAI_LEVEL", "error")
    from firmware_bridge.mapdoc import FORMATS
    from firmware_bridge.regmap import map_for_config

    register_map = map_for_config(config_module.load(config_path(args), check_devices=False))
    chosen = output_format(args)
    sys.stdout.write(FORMATS["markdown" if chosen == "text" else chosen](register_map))
    return 0

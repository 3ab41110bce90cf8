"""Check a config file and print it resolved, or print every problem found."""

from __future__ import annotations

import argparse

from appliance import config as config_module
from appliance.commands.dialect import add_config, add_format, config_path, output_format, print_json

DESCRIPTION = """\
Check a site's config file: every problem is reported with its key and what is allowed
(exit status 2). A good config is printed resolved: every key with the value in force, the
defaults written out, as TOML that `fieldsense run --config` accepts as it is, after comments
saying what runs on this machine (device kinds, the rates the core rules chose).

example:
  fieldsense check-config --config /etc/fieldsense/site.toml > resolved.toml
  fieldsense run --config resolved.toml
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config(parser, positional=True)
    add_format(parser, ("toml", "json"), default="toml",
               help_text="toml: the resolved config with comments (default); json: the same tables")


def main(args: argparse.Namespace) -> int:
    config = config_module.load(config_path(args))
    if output_format(args) == "json":
        print_json(config_module.config_tables(config))
    else:
        print(config_module.describe_config(config), end="")
    return 0

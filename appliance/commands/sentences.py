"""Print the serial sentence grammar of a config (default: the built-in one)."""

from __future__ import annotations

import argparse
import os

from appliance import config as config_module
from appliance.commands.dialect import add_config, add_format, config_path, output_format, print_json
from appliance.estimator import estimator_class

DESCRIPTION = """\
Print the serial sentence grammar a config produces: one $FS sentence type an estimator
type, its fields in order with units.

examples:
  fieldsense sentences
  fieldsense sentences --config /etc/fieldsense/site.toml --format json
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config(parser)
    add_format(parser, ("text", "json"), help_text="text: one paragraph a sentence (default); json: "
               "the sentences and their fields")


def main(args: argparse.Namespace) -> int:
    # depthai (imported when a config names a depthai device) prints warnings on stdout
    os.environ.setdefault("DEPTHAI_LEVEL", "error")
    from firmware_bridge.sentences import grammar

    config = config_module.load(config_path(args), check_devices=False)
    estimators = {name: (spec.type, estimator_class(spec.type).declared_outputs(spec.params))
                  for name, spec in config.estimators.items()}
    types = grammar(estimators)
    if output_format(args) == "json":
        document = [{"sentence": f"$FS{t.ident}", "type": t.type_name,
                     "fields": [{"name": n, "unit": u, "description": d} for n, u, d in t.fields]}
                    for t in types]
        print_json(document)
        return 0
    for t in types:
        names = ",".join(f"<{n}>" for n, _, _ in t.fields)
        print(f"$FS{t.ident},{names}*hh  ({t.type_name})")
        for index, (name, unit, text) in enumerate(t.fields, start=1):
            print(f"  {index:2d} {name:<18} {unit:<11} {text}")
        print()
    return 0

"""Print the serial sentence grammar of a config (default: the built-in one)."""

from __future__ import annotations

import argparse
import json
import os
import sys

from appliance import config as config_module
from appliance.estimator import estimator_class


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="TOML config (default: built-in site)")
    parser.add_argument("--format", choices=["text", "json"], default="text")


def main(args: argparse.Namespace) -> int:
    # depthai (imported when a config names a depthai device) prints warnings on stdout
    os.environ.setdefault("DEPTHAI_LEVEL", "error")
    from firmware_bridge.sentences import grammar

    config = config_module.load(args.config, check_devices=False)
    estimators = {name: (spec.type, estimator_class(spec.type).declared_outputs(spec.params))
                  for name, spec in config.estimators.items()}
    types = grammar(estimators)
    if args.format == "json":
        document = [{"sentence": f"$FS{t.ident}", "type": t.type_name,
                     "fields": [{"name": n, "unit": u, "description": d} for n, u, d in t.fields]}
                    for t in types]
        sys.stdout.write(json.dumps(document, indent=2) + "\n")
        return 0
    for t in types:
        names = ",".join(f"<{n}>" for n, _, _ in t.fields)
        print(f"$FS{t.ident},{names}*hh  ({t.type_name})")
        for index, (name, unit, text) in enumerate(t.fields, start=1):
            print(f"  {index:2d} {name:<18} {unit:<11} {text}")
        print()
    return 0

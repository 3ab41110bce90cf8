"""The ``fieldsense`` command line. Each subcommand lives in its own module, listed once here."""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import sys

from appliance import __version__
from appliance.errors import ConfigError, FieldsenseError, InputError

# subcommand -> module with ``add_arguments(parser)`` and ``main(args) -> int``
COMMANDS: dict[str, str] = {
    "run": "appliance.commands.run",
    "check-config": "appliance.commands.check_config",
    "registers": "appliance.commands.registers",
    "sentences": "appliance.commands.sentences",
    "bench": "appliance.commands.bench",
    "simulate": "appliance.commands.simulate",
    "soak": "appliance.commands.soak",
    "status": "appliance.commands.status",
    "gesture": "appliance.estimators.gesture.cli",
    "egomotion": "appliance.estimators.egomotion.cli",
    "illumination": "appliance.estimators.illumination.cli",
    "eye": "appliance.estimators.eye.cli",
    "shadow": "appliance.estimators.shadow.cli",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fieldsense", description=__doc__,
        epilog="exit status: 0 done; 1 a failure while running; 2 bad configuration, arguments "
               "or input (batch commands: after writing the output for the good inputs); "
               "130 interrupted")
    parser.add_argument("--version", action="version", version=f"fieldsense {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(module_name)
        doc = (module.__doc__ or "").strip().splitlines()[0] if module.__doc__ else ""
        command = sub.add_parser(name, help=doc, description=module.__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
        module.add_arguments(command)
        command.set_defaults(handler=module.main)
    return parser


class JsonFormatter(logging.Formatter):
    """One JSON object per log record: time (epoch s), level, logger, message."""

    def format(self, record: logging.LogRecord) -> str:
        entry = {"time": round(record.created, 3), "level": record.levelname.lower(),
                 "logger": record.name, "message": record.getMessage()}
        if record.exc_info:
            entry["exception"] = self.formatException(record.exc_info)
        return json.dumps(entry)


def setup_logging(level: str, style: str = "text") -> None:
    handler = logging.StreamHandler(sys.stderr)
    if style == "json":
        handler.setFormatter(JsonFormatter())
    else:
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(getattr(logging, level.upper(), logging.INFO))


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except ConfigError as exc:
        if exc.source:
            print(f"fieldsense: configuration error in {exc.source}:", file=sys.stderr)
            for problem in exc.problems:
                print(f"  {problem}", file=sys.stderr)
        else:  # an argument of the command line
            for problem in exc.problems:
                print(f"fieldsense: {problem}", file=sys.stderr)
        return 2
    except InputError as exc:
        print(f"fieldsense: {exc}", file=sys.stderr)
        return 2
    except FieldsenseError as exc:
        print(f"fieldsense: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())

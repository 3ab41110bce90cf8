"""The ``fieldsense`` command line. Each subcommand lives in its own module, listed once here;
its ``DESCRIPTION`` is its --help text (written for users), its ``add_arguments`` and ``main``
its options and its work."""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import sys

from appliance import __version__
from appliance.errors import ConfigError, FieldsenseError, InputError

# subcommand -> (module with ``add_arguments(parser)`` and ``main(args) -> int``, one-line help).
# A command's module is imported only when that command runs (or is asked for its --help), so
# ``fieldsense --help`` and ``fieldsense status`` stay free of cv2, scipy and the like.
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("appliance.commands.run", "run the daemon (the built-in simulated site without --config)"),
    "check-config": ("appliance.commands.check_config", "validate a config and print it resolved"),
    "registers": ("appliance.commands.registers", "print the Modbus register map of a config"),
    "sentences": ("appliance.commands.sentences", "print the serial sentence grammar of a config"),
    "status": ("appliance.commands.status", "ask a running daemon how it is, over Modbus TCP"),
    "fleet": ("appliance.commands.fleet", "every site on an MQTT broker, one line each"),
    "bench": ("appliance.commands.bench", "run a benchmark and print its figures"),
    "simulate": ("appliance.commands.simulate", "write simulated data sets with ground truth"),
    "soak": ("appliance.commands.soak", "soak the appliance on the simulated clock"),
    "record": ("appliance.commands.record", "record a site's devices into one MCAP file"),
    "replay": ("appliance.commands.replay", "play a recording through the daemon and loop"),
    "illumination": ("appliance.estimators.illumination.cli", "sun and sky light from a fixed camera"),
    "shadow": ("appliance.estimators.shadow.cli", "cast shadows vs moving objects offline"),
    "eye": ("appliance.estimators.eye.cli", "pupil ellipse per frame offline"),
    "egomotion": ("appliance.estimators.egomotion.cli", "stereo rig motion to KITTI poses"),
    "gesture": ("appliance.estimators.gesture.cli", "gesture models: train, recognise, primitives"),
    "visitor": ("appliance.estimators.visitor.cli", "kiosk visitors: enrol, remove, recognise faces"),
    "shapes": ("appliance.estimators.objects.shapes.cli", "silhouettes: classify by exemplars, retrieve"),
    "objects": ("appliance.estimators.objects.cli", "track people and vehicles offline (MOTChallenge rows)"),
}


DESCRIPTION = """\
fieldsense: the perception appliance's daemon and its tools. `run` starts the daemon (the
built-in simulated demo site without --config); the other commands check a config, show
what it serves, ask a running daemon, and work offline on recorded or simulated data.
Every command takes --help; those with a config take --config FILE, those with
machine-readable output --format (--json for --format json).

examples:
  fieldsense run
  fieldsense status --json
  fieldsense check-config --config /etc/fieldsense/site.toml
"""


def chosen_command(argv: list[str]) -> str | None:
    """The subcommand named in ``argv`` (the first word that is not an option), if any."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in COMMANDS else None
    return None


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only ``command``'s module is imported (to add its arguments)."""
    parser = argparse.ArgumentParser(
        prog="fieldsense", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="exit status: 0 done; 1 a failure while running; 2 bad configuration, arguments "
               "or input (batch commands: after writing the output for the good inputs); "
               "130 interrupted")
    parser.add_argument("--version", action="version", version=f"fieldsense {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (module_name, help_text) in COMMANDS.items():
        if name != command:
            sub.add_parser(name, help=help_text)
            continue
        module = importlib.import_module(module_name)
        description = getattr(module, "DESCRIPTION", module.__doc__)  # a new command: write one
        chosen = sub.add_parser(name, help=help_text, description=description,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
        module.add_arguments(chosen)
        chosen.set_defaults(handler=module.main)
    return parser


class JsonFormatter(logging.Formatter):
    """One JSON object per log record: time (epoch s), level, logger, message."""

    def format(self, record: logging.LogRecord) -> str:
        entry = {"time": round(record.created, 3), "level": record.levelname.lower(),
                 "logger": record.name, "message": record.getMessage()}
        if record.exc_info:
            entry["exception"] = self.formatException(record.exc_info)
        return json.dumps(entry)


CHATTY_LOGGERS = ("be.kuleuven.dtai",)  # dtaidistance: two lines per gesture recognised


def setup_logging(level: str, style: str = "text") -> None:
    handler = logging.StreamHandler(sys.stderr)
    if style == "json":
        handler.setFormatter(JsonFormatter())
    else:
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(getattr(logging, level.upper(), logging.INFO))
    for chatty in CHATTY_LOGGERS:  # libraries that log every call at INFO
        logging.getLogger(chatty).setLevel(max(root.level, logging.WARNING))


def with_default_action(argv: list[str], command: str | None) -> list[str]:
    """``argv`` with the command's ``DEFAULT_ACTION`` put in when the older form without an
    action is used (``egomotion --calib ...`` for ``egomotion run --calib ...``), with a warning."""
    if command is None:
        return argv
    default = getattr(importlib.import_module(COMMANDS[command][0]), "DEFAULT_ACTION", None)
    at = argv.index(command) + 1
    following = argv[at] if at < len(argv) else None
    if default is None or following is None or not following.startswith("-") or \
            following in ("-h", "--help"):
        return argv
    print(f"fieldsense: warning: '{command} {following} ...' without an action is deprecated; "
          f"use '{command} {default} {following} ...'", file=sys.stderr)
    return [*argv[:at], default, *argv[at:]]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    command = chosen_command(argv)
    if command == "run":  # a stop while starting is honoured, not fatal
        from appliance import stop_signals

        stop_signals.install()
    argv = with_default_action(argv, command)
    try:
        args = build_parser(command).parse_args(argv)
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
    finally:
        if command == "run":  # run's own main restores too; not when its arguments were wrong
            from appliance import stop_signals

            stop_signals.restore()


if __name__ == "__main__":
    sys.exit(main())

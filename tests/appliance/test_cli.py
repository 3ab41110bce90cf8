"""The command line stays light: ``--help`` and ``status`` import none of the heavy libraries."""

from __future__ import annotations

import importlib
import json
import re
import subprocess
import sys

import pytest

from appliance import cli

HEAVY = ("cv2", "scipy", "trimesh", "pvlib", "pandas", "depthai")

PROBE = """
import json, sys
from appliance import cli
try:
    code = cli.main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
loaded = sorted({name.split(".")[0] for name in sys.modules})
print(json.dumps({"code": code, "loaded": loaded}), file=sys.stderr)
"""


def loaded_by(*argv: str) -> tuple[int, set[str]]:
    """Run the CLI with ``argv`` in a fresh interpreter; its exit code and top-level modules."""
    done = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True,
                          timeout=120)
    report = json.loads(done.stderr.strip().splitlines()[-1])
    return report["code"], set(report["loaded"])


@pytest.mark.parametrize("argv", [("--help",), ("status", "--port", "1", "--timeout", "0.2")])
def test_help_and_status_load_no_heavy_library(argv):
    code, loaded = loaded_by(*argv)
    assert code in (0, 2)  # help; status of no daemon: unreachable
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


def test_a_command_module_is_imported_only_when_it_runs():
    code, loaded = loaded_by("sentences")
    assert code == 0
    assert "cv2" not in loaded  # the eye command's module was not imported to build the parser


def test_every_command_has_help_and_a_working_parser(capsys):
    for name in cli.COMMANDS:
        with pytest.raises(SystemExit) as stop:
            cli.main([name, "--help"])
        assert stop.value.code == 0
        assert f"usage: fieldsense {name}" in capsys.readouterr().out


def test_an_unknown_command_is_an_error(capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(["frobnicate"])
    assert stop.value.code == 2
    assert "invalid choice: 'frobnicate'" in capsys.readouterr().err


def test_chatty_libraries_are_quiet_at_info():
    import logging

    cli.setup_logging("info")
    assert not logging.getLogger("be.kuleuven.dtai.distance").isEnabledFor(logging.INFO)
    assert logging.getLogger("fieldsense.loop").isEnabledFor(logging.INFO)


def _parsers(parser, name):
    """(name, parser) of ``parser`` and every sub-parser under it."""
    import argparse

    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub, child in action.choices.items():
                yield from _parsers(child, f"{name} {sub}")


def _command_parsers():
    import argparse

    for command in cli.COMMANDS:
        top = cli.build_parser(command)
        chosen = next(a for a in top._actions if isinstance(a, argparse._SubParsersAction)).choices
        yield from _parsers(chosen[command], command)


DEVELOPER_WORDS = re.compile(r"``|:class:|:func:|paper \d|[Ii]ssue \d|\(issue|\w+\.py\b|eq\. \d|"
                             r"\b(appliance|simulator|drivers|firmware_bridge|tests|docs)/")


def test_help_texts_are_written_for_users():
    for command, (module_name, _) in cli.COMMANDS.items():
        description = importlib.import_module(module_name).DESCRIPTION
        assert "example" in description and f"fieldsense {command}" in description, command
    for name, parser in _command_parsers():
        text = parser.format_help()
        assert not DEVELOPER_WORDS.search(text), (name, DEVELOPER_WORDS.search(text).group(0))


def _options(name: str) -> set[str]:
    found = dict(_command_parsers())[name]
    return {option for action in found._actions for option in action.option_strings}


@pytest.mark.parametrize("name", ["run", "check-config", "registers", "sentences", "status", "soak"])
def test_every_command_with_a_config_takes_config_file(name):
    assert "--config" in _options(name)


@pytest.mark.parametrize("name", ["check-config", "registers", "sentences", "status", "fleet status",
                                  "bench", "soak", "shadow evaluate"])
def test_every_machine_readable_output_takes_format_and_json(name):
    assert {"--format", "--json"} <= _options(name)


def test_egomotion_has_explicit_actions_and_the_old_form_still_runs(capsys):
    args = cli.build_parser("egomotion").parse_args(["egomotion", "run", "--calib", "c.txt"])
    assert (args.action, str(args.calib)) == ("run", "c.txt")
    old = cli.with_default_action(["egomotion", "--calib", "c.txt"], "egomotion")
    assert old == ["egomotion", "run", "--calib", "c.txt"]
    assert "deprecated; use 'egomotion run --calib ...'" in capsys.readouterr().err
    assert cli.with_default_action(["egomotion", "evaluate", "--gt", "g"], "egomotion")[1] == "evaluate"
    assert cli.with_default_action(["egomotion", "--help"], "egomotion") == ["egomotion", "--help"]


def test_json_and_format_disagreeing_is_an_error(capsys):
    assert cli.main(["sentences", "--json", "--format", "text"]) == 2
    assert "--json and --format text disagree" in capsys.readouterr().err


def test_sentences_json_is_strict_and_the_same_through_either_spelling(capsys):
    assert cli.main(["sentences", "--json"]) == 0
    first = capsys.readouterr().out
    assert cli.main(["sentences", "--format", "json"]) == 0
    assert capsys.readouterr().out == first
    assert json.loads(first, parse_constant=lambda word: pytest.fail(word))

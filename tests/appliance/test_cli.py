"""The command line stays light: ``--help`` and ``status`` import none of the heavy libraries."""

from __future__ import annotations

import json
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

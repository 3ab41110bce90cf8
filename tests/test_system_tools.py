"""The system-tool list and its two readers: the tests' helper (tests/system_tools.py) and
deploy/install-system-tools, with absence simulated by what PATH holds."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from tests import system_tools
from tests.system_tools import LIST, find_tool, need_tool, packages

SCRIPT = LIST.parent / "install-system-tools"


def _executable(folder: Path, name: str, mode: int = 0o755) -> Path:
    path = folder / name
    path.write_text("#!/bin/sh\nexit 0\n")
    path.chmod(mode)
    return path


def test_the_list_names_the_tools_the_tests_run():
    tools = packages()
    assert tools["mosquitto_sub"] == "mosquitto-clients"
    assert tools["systemd-analyze"] == "systemd"
    assert {"socat", "mbpoll", "openssl", "logrotate", "mosquitto", "mosquitto_pub"} <= set(tools)


def test_a_tool_is_found_only_as_an_executable_copy(tmp_path):
    _executable(tmp_path, "runs")
    _executable(tmp_path, "plain", 0o644)
    assert find_tool("runs", search=str(tmp_path), extra=()) == str(tmp_path / "runs")
    assert find_tool("plain", search=str(tmp_path), extra=()) is None
    sbin = tmp_path / "sbin"
    sbin.mkdir()
    _executable(sbin, "daemon")
    assert find_tool("daemon", search=str(tmp_path / "empty"), extra=(str(sbin),)) == str(sbin / "daemon")


def test_a_missing_tool_skips_with_what_to_install(tmp_path, monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception) as skipped:
        need_tool("mosquitto_sub", search=str(tmp_path), extra=())
    assert "apt-get install mosquitto-clients" in str(skipped.value)


def test_under_ci_a_missing_tool_fails(tmp_path, monkeypatch):
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception) as failed:
        need_tool("mbpoll", search=str(tmp_path), extra=())
    assert "apt-get install mbpoll" in str(failed.value)


def _script(path: str, *args: str, tools: Path = LIST) -> subprocess.CompletedProcess:
    env = {"PATH": path, "SYSTEM_TOOLS_LIST": str(tools), "HOME": os.environ.get("HOME", "/")}
    return subprocess.run(["/bin/bash", str(SCRIPT), *args], env=env, capture_output=True,
                          text=True, timeout=30)


def test_the_install_script_names_the_packages_of_missing_tools(tmp_path):
    listing = tmp_path / "tools.txt"
    listing.write_text("# a comment\nalpha   alpha\nbeta-pkg  beta1 beta2\ngamma gamma\n")
    folder = tmp_path / "bin"
    folder.mkdir()
    _executable(folder, "alpha")
    _executable(folder, "beta1")  # beta2 missing: its package is needed
    done = _script(str(folder), "--check", tools=listing)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["beta-pkg", "gamma"]


def test_the_install_script_says_what_to_install_when_it_cannot(tmp_path):
    """No apt-get on PATH: it names the packages and exits 0 (tests skip); --strict fails."""
    listing = tmp_path / "tools.txt"
    listing.write_text("zeta-pkg zeta\n")
    done = _script(str(tmp_path), tools=listing)
    assert done.returncode == 0 and "apt-get install zeta-pkg" in done.stderr
    assert _script(str(tmp_path), "--strict", tools=listing).returncode == 1


def test_the_helper_reads_the_same_list_as_the_script():
    assert SCRIPT.parent / "system-tools.txt" == system_tools.LIST
    assert os.access(SCRIPT, os.X_OK)

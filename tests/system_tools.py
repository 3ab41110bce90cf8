"""System tools the tests run (deploy/system-tools.txt): found, or the test is skipped with one
line saying what to install; under CI=true a missing tool fails the test instead."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

LIST = Path(__file__).resolve().parents[1] / "deploy" / "system-tools.txt"
SBIN = ("/usr/sbin", "/sbin")  # daemons such as mosquitto live here, off a user's PATH


def packages(path: Path = LIST) -> dict[str, str]:
    """Executable -> the Debian package that provides it."""
    found = {}
    for line in path.read_text("utf-8").splitlines():
        words = line.split("#", 1)[0].split()
        for tool in words[1:]:
            found[tool] = words[0]
    return found


def find_tool(name: str, search: str | None = None, extra: tuple[str, ...] | None = None) -> str | None:
    """The path of an executable ``name`` on ``search`` (default PATH) or in ``extra`` (default
    SBIN), or None."""
    path = shutil.which(name, path=search)
    if path:
        return path
    for folder in SBIN if extra is None else extra:
        candidate = os.path.join(folder, name)
        if os.path.isfile(candidate) and os.access(candidate, os.X_OK):
            return candidate
    return None


def need_tool(name: str, search: str | None = None, extra: tuple[str, ...] | None = None) -> str:
    """The path of ``name``; skips the test (fails it under CI=true) when it is missing."""
    path = find_tool(name, search, extra)
    if path:
        return path
    package = packages().get(name, name)
    text = (f"{name} is not installed: apt-get install {package} (or `make system-tools` as "
            "root; the list is deploy/system-tools.txt)")
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"CI=true: {text}")
    pytest.skip(text)

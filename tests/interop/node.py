"""Node.js and the pinned npm packages of tests/interop (package-lock.json) for the interop tests."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

HERE = Path(__file__).resolve().parent


def node() -> str:
    """The node binary, with the locked packages installed (``npm ci`` when they are not)."""
    tools = shutil.which("node"), shutil.which("npm")
    if not all(tools):
        reason = "node and npm are not installed (apt-get install nodejs npm; .ci/run does it)"
        if os.environ.get("CI") == "true":
            pytest.fail(reason)
        pytest.skip(reason)
    if not (HERE / "node_modules" / ".package-lock.json").exists():
        subprocess.run([tools[1], "ci", "--no-audit", "--no-fund"], cwd=HERE, check=True,
                       timeout=900, capture_output=True)
    return tools[0]  # type: ignore[return-value]


def run(script: str, *args: str, timeout: float = 60.0) -> list[Any]:
    """Run ``tests/interop/<script>`` with node; its output's JSON lines."""
    done = subprocess.run([node(), str(HERE / script), *args], cwd=HERE, capture_output=True,
                          text=True, timeout=timeout)
    assert done.returncode == 0, f"{script} failed: {done.stderr[-3000:]}"
    return [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]


def package_version(name: str) -> str:
    return json.loads((HERE / "node_modules" / name / "package.json").read_text())["version"]

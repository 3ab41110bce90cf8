"""Every interop test needs node and the locked npm packages: skipped (failed under CI=true)
before anything starts when they are missing."""

from __future__ import annotations

import pytest

from tests.interop.node import node


@pytest.fixture(autouse=True)
def _node_tools() -> None:
    node()

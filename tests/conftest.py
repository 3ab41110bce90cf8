"""Suite-wide guards: every test must leave no threads, child processes or ptys behind."""

from __future__ import annotations

import os
import threading
import time

import pytest


def _pty_fds() -> set[str]:
    found = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith("/dev/pts/") or target == "/dev/ptmx":
            found.add(f"{fd}->{target}")
    return found


def _children() -> set[int]:
    me = str(os.getpid())
    kids = set()
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as handle:
                fields = handle.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[1] == me and fields[0] != "Z":
            kids.add(int(entry))
    return kids


def _threads() -> set[threading.Thread]:
    return {t for t in threading.enumerate() if t.is_alive()}


@pytest.fixture(autouse=True)
def no_leftovers():
    threads, ptys, children = _threads(), _pty_fds(), _children()
    yield
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        extra_threads = {t for t in _threads() - threads if not t.name.startswith("asyncio_")}
        extra_ptys = _pty_fds() - ptys
        extra_children = _children() - children
        if not (extra_threads or extra_ptys or extra_children):
            return
        time.sleep(0.05)
    problems = []
    if extra_threads:
        problems.append(f"threads left running: {sorted(t.name for t in extra_threads)}")
    if extra_ptys:
        problems.append(f"ptys left open: {sorted(extra_ptys)}")
    if extra_children:
        problems.append(f"child processes left: {sorted(extra_children)}")
    pytest.fail("; ".join(problems))

"""Resident memory of a process, as the benches and the soak report it."""

from __future__ import annotations

import os

PAGE_MB = os.sysconf("SC_PAGE_SIZE") / 2**20 if hasattr(os, "sysconf") else 4096 / 2**20


def rss_mb(pid: int | str = "self") -> float | None:
    """Resident set size of a process (MiB, from ``/proc/<pid>/statm``), None when it is gone."""
    try:
        with open(f"/proc/{pid}/statm") as handle:
            return int(handle.read().split()[1]) * PAGE_MB
    except (OSError, ValueError, IndexError):
        return None


def _parent(pid: str) -> int | None:
    """The parent of a process (from ``/proc/<pid>/stat``), None when it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as handle:
            return int(handle.read().rsplit(")", 1)[1].split()[1])
    except (OSError, ValueError, IndexError):
        return None


def family_rss_mb() -> float:
    """Resident set size of this process and its direct children (MiB)."""
    me = os.getpid()
    children = [e for e in os.listdir("/proc") if e.isdigit() and _parent(e) == me]
    return sum(rss_mb(pid) or 0.0 for pid in ["self", *children])

"""The MQTT store-and-forward spool: its count is the file's, through a full disk and a restart."""

from __future__ import annotations

import contextlib
import os
import sqlite3
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from appliance.outputs.spool import Spool

RECORD = {"b": {"scene_stats": {"v": [1.5, 2.5, 3.5], "s": 1}}, "t": 1798000000.0, "pad": "x" * 400}


def rows_in(path: Path) -> int:
    with contextlib.closing(sqlite3.connect(path)) as db:
        return db.execute("SELECT COUNT(*) FROM records").fetchone()[0]


@contextlib.contextmanager
def small_disk(folder: Path, size: str = "192k") -> Iterator[Path]:
    """A tmpfs of ``size`` mounted on ``folder`` (root only)."""
    folder.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        message = f"cannot mount a small tmpfs here ({done.stderr.strip() or 'not root'})"
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], check=False)


def test_the_bound_drops_the_oldest_and_counts_them(tmp_path):
    spool = Spool(tmp_path / "s.sqlite", max_records=5)
    spool.append([dict(RECORD, n=i) for i in range(8)])
    assert len(spool) == 5 and spool.dropped == 3
    assert [r["n"] for _, r in spool.head(10)] == [3, 4, 5, 6, 7]
    spool.remove([row for row, _ in spool.head(2)])
    assert len(spool) == 3 == rows_in(spool.path)
    spool.close()


def test_a_full_disk_leaves_the_count_equal_to_the_rows_in_the_file(tmp_path):
    with small_disk(tmp_path / "disk") as disk:
        spool = Spool(disk / "mqtt.sqlite", max_records=100_000)
        stored, failures = 0, 0
        for batch in range(400):
            try:
                spool.append([dict(RECORD, n=batch * 10 + i) for i in range(10)])
                stored += 10
            except sqlite3.Error:
                failures += 1
                if failures > 5:
                    break
        assert failures > 0, "the small disk never filled"
        assert len(spool) == stored == rows_in(spool.path)
        assert spool.dropped == 0  # the bound was never reached: nothing real deleted early
        with contextlib.suppress(sqlite3.Error):  # a delete needs room in the log too
            spool.remove([row for row, _ in spool.head(20)])
        assert len(spool) == rows_in(spool.path)
        left = len(spool)
        spool.close()
        again = Spool(disk / "mqtt.sqlite", max_records=100_000)
        assert len(again) == left  # rebuilt from the file at start
        again.close()

"""The JSON-lines output: whole records only, and a full disk does not stop the appliance."""

from __future__ import annotations

import json

from appliance.estimator import Result, Status
from appliance.outputs.jsonl import JsonlConfig, JsonlOutput
from appliance.snapshot import ApplianceState, Snapshot, SystemStatus
from tests.helpers import wait_for


def snapshot(tick: int) -> Snapshot:
    system = SystemStatus(ApplianceState.RUNNING, tick, tick / 30, 30.0, 30.0, 1.0, 1.0, 0.1,
                          0, 0, 0, (), ())
    result = Result({"mean_r": 1.5, "frame_sequence": tick}, Status.VALID, 0.9, 1000.0 + tick)
    return Snapshot(tick, 2000.0 + tick, system, {"scene_stats": result}, {"scene_stats": result})


def test_records_are_written_and_filtered(tmp_path):
    path = tmp_path / "out.jsonl"
    output = JsonlOutput(JsonlConfig(path=str(path), estimators=("scene_stats",)), None)
    output.start()
    for tick in range(5):
        output.publish(snapshot(tick))
    output.close()
    output.close()
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    assert [r["tick"] for r in rows] == [0, 1, 2, 3, 4]
    assert rows[2] == {"type": "result", "estimator": "scene_stats", "tick": 2, "status": "valid",
                       "quality": 0.9, "data_time": 1002.0,
                       "values": {"mean_r": 1.5, "frame_sequence": 2}, "time": 2002.0}


def test_full_disk_is_counted_and_never_raises():
    output = JsonlOutput(JsonlConfig(path="/dev/full"), None)
    output.start()
    for tick in range(3):
        output.publish(snapshot(tick))
    assert wait_for(lambda: output.write_errors >= 1)
    output.close()
    assert output.written == 0


def test_extras_are_written_with_images_as_png(tmp_path):
    import base64

    import cv2
    import numpy as np

    labels = np.zeros((12, 16), np.uint8)
    labels[2:6, 3:9] = 255
    labels[6:9, 3:9] = 50
    result = Result({"mean_r": 1.0}, Status.VALID, 1.0, 5.0,
                    extra={"labels": labels, "light": {"sun": np.array([0.0, 0.6, 0.8])},
                           "handle": object()})
    snap = snapshot(1)
    snap = Snapshot(1, 2001.0, snap.system, {"shadow": result}, {"shadow": result})
    path = tmp_path / "out.jsonl"
    output = JsonlOutput(JsonlConfig(path=str(path)), None)
    output.start()
    output.publish(snap)
    output.close()
    extra = json.loads(path.read_text())["extra"]
    assert extra["light"] == {"sun": [0.0, 0.6, 0.8]} and "handle" not in extra
    png = base64.b64decode(extra["labels"]["data"])
    decoded = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(decoded, labels)


def _point(link, target) -> None:
    """Repoint a symlink in one rename (what the fault suite does to the output path)."""
    import os

    os.symlink(target, f"{link}.new")
    os.replace(f"{link}.new", link)


def test_a_full_disk_holds_lines_and_writes_them_when_space_returns(tmp_path):
    real, link = tmp_path / "real.jsonl", tmp_path / "out.jsonl"
    link.symlink_to(real)
    output = JsonlOutput(JsonlConfig(path=str(link), queue_size=100), None)
    output.start()
    try:
        for tick in range(10):
            output.publish(snapshot(tick))
        assert wait_for(lambda: output.written == 10)
        _point(link, "/dev/full")  # a real ENOSPC on the next write
        for tick in range(10, 40):
            output.publish(snapshot(tick))
        assert wait_for(lambda: output.write_errors >= 1)
        assert output.counters()["output_lines_held"] >= 1
        _point(link, real)
        assert wait_for(lambda: output.written == 40)
    finally:
        output.close()
    ticks = [json.loads(line)["tick"] for line in real.read_text().splitlines()]
    assert ticks == list(range(40))
    assert output.counters() == {"output_lines_held": 0, "output_write_errors":
                                 output.write_errors, "output_lines_dropped": 0}


def test_lines_beyond_the_queue_are_dropped_and_counted(tmp_path):
    real, link = tmp_path / "real.jsonl", tmp_path / "out.jsonl"
    link.symlink_to("/dev/full")
    output = JsonlOutput(JsonlConfig(path=str(link), queue_size=5), None)
    output.start()
    try:
        output.publish(snapshot(0))
        assert wait_for(lambda: output.write_errors >= 1)  # tick 0 is the batch being retried
        for tick in range(1, 20):
            output.publish(snapshot(tick))
        assert output.dropped == 14
        _point(link, real)
        assert wait_for(lambda: output.written == 6)
    finally:
        output.close()
    lines = real.read_text().splitlines(keepends=True)
    assert all(line.endswith("\n") for line in lines)
    assert [json.loads(line)["tick"] for line in lines] == list(range(6))


def _ticks(*paths) -> list[int]:
    ticks = []
    for path in paths:
        lines = path.read_text().splitlines(keepends=True)
        assert all(line.endswith("}\n") for line in lines)  # whole records only
        ticks += [json.loads(line)["tick"] for line in lines]
    return ticks


def test_size_rotation_keeps_every_line_in_order(tmp_path):
    path = tmp_path / "out.jsonl"
    output = JsonlOutput(JsonlConfig(path=str(path), rotate_bytes=2000, rotate_keep=50), None)
    output.start()
    try:
        for tick in range(200):
            output.publish(snapshot(tick))
            if tick % 10 == 9:  # let the writer take batches of ten
                assert wait_for(lambda n=tick + 1: output.written == n)
    finally:
        output.close()
    rotated = sorted(tmp_path.glob("out.jsonl.*"), key=lambda p: -int(p.suffix[1:]))
    assert len(rotated) >= 10
    assert _ticks(*rotated, path) == list(range(200))  # .N oldest ... .1, then the live file
    batch = max(len(line) for line in path.read_text().splitlines(keepends=True)) * 10
    assert all(p.stat().st_size <= 2000 + batch for p in rotated)


def test_size_rotation_keeps_only_rotate_keep_files(tmp_path):
    path = tmp_path / "out.jsonl"
    output = JsonlOutput(JsonlConfig(path=str(path), rotate_bytes=500, rotate_keep=2), None)
    output.start()
    try:
        for tick in range(60):
            output.publish(snapshot(tick))
            assert wait_for(lambda n=tick + 1: output.written == n)
    finally:
        output.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.jsonl", "out.jsonl.1", "out.jsonl.2"]
    ticks = _ticks(path.with_name("out.jsonl.2"), path.with_name("out.jsonl.1"), path)
    assert ticks == list(range(ticks[0], 60))  # the oldest files went, the rest is whole


def test_logrotate_create_mode_and_reopen_lose_nothing(tmp_path):
    """logrotate renames the file and creates a new one, then postrotate sends SIGHUP (reopen):
    lines written in between go to the renamed file, the rest to the new one."""
    import os
    import threading

    path = tmp_path / "results.jsonl"
    output = JsonlOutput(JsonlConfig(path=str(path)), None)
    output.start()
    published = [0]
    done = threading.Event()

    def publisher() -> None:
        while not done.is_set() and published[0] < 5000:
            output.publish(snapshot(published[0]))
            published[0] += 1
            done.wait(0.001)

    thread = threading.Thread(target=publisher, name="publisher")
    thread.start()
    try:
        assert wait_for(lambda: output.written > 50)
        os.rename(path, tmp_path / "results.jsonl.1")
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o640)  # logrotate's "create"
        os.close(fd)
        output.reopen()
        mark = published[0]
        assert wait_for(lambda: published[0] > mark + 50 and output.written >= mark + 50)
    finally:
        done.set()
        thread.join()
        output.close()
    old = _ticks(tmp_path / "results.jsonl.1")
    new = _ticks(path)
    assert old and new and old + new == list(range(published[0]))


def test_a_vanished_path_is_written_on_then_recreated_after_the_grace(tmp_path):
    import os

    path = tmp_path / "results.jsonl"
    output = JsonlOutput(JsonlConfig(path=str(path)), None)
    output.GONE_GRACE_S = 0.5
    output.start()
    try:
        output.publish(snapshot(0))
        assert wait_for(lambda: output.written == 1)
        os.rename(path, tmp_path / "moved.jsonl")  # renamed, nothing created (no SIGHUP either)
        tick = 1
        while not path.exists() and tick < 2000:
            output.publish(snapshot(tick))
            assert wait_for(lambda n=tick + 1: output.written == n)
            tick += 1
    finally:
        output.close()
    moved, new = _ticks(tmp_path / "moved.jsonl"), _ticks(path)
    assert len(moved) > 1 and moved + new == list(range(tick))  # kept writing, then the new file

"""The file:// camera on folders, globs, manifests and videos the tests write."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from appliance.errors import DeviceOpenError
from drivers import DeviceState, open_device
from tests.helpers import wait_for


def write_frames(folder: Path, count: int, suffix: str = ".png") -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(count):
        image = np.full((24, 32, 3), 10 * i, np.uint8)
        path = folder / f"frame{i:03d}{suffix}"
        cv2.imwrite(str(path), image)
        paths.append(path)
    return paths


def play(url: str, count: int) -> list:
    """Run the backend's hooks directly (no reader thread), so every frame is seen."""
    from appliance.errors import EndOfStream

    camera = open_device(url)
    camera._open()
    frames = []
    try:
        while len(frames) < count:
            frame = camera._read()
            if frame is not None:
                camera._validate(frame)
                frames.append(frame)
    except EndOfStream:
        pass
    finally:
        camera._close()
    return frames, None


def test_folder_plays_in_name_order_and_ends(tmp_path):
    write_frames(tmp_path, 5)
    (tmp_path / "notes.txt").write_text("not an image")
    url = f"file://{tmp_path}?fps=200"
    frames, _ = play(url, 5)
    assert [int(f.image[0, 0, 0]) for f in frames] == [0, 10, 20, 30, 40]
    with open_device(url) as camera:
        assert wait_for(lambda: camera.status().state == DeviceState.ENDED)


def test_glob_and_loop(tmp_path):
    write_frames(tmp_path, 3, ".jpg")
    write_frames(tmp_path / "other", 2)
    frames, _ = play(f"file://{tmp_path}/*.jpg?fps=200&loop=true", 7)
    assert len(frames) == 7
    assert [f.sequence for f in frames] == list(range(1, 8))
    assert {f.source for f in frames[:3]} == {f.source for f in frames[3:6]}


def test_manifest_gives_order_and_timestamps(tmp_path):
    paths = write_frames(tmp_path / "img", 3)
    manifest = tmp_path / "manifest.csv"
    manifest.write_text("file,timestamp\n"
                        f"img/{paths[2].name},2026-06-01T12:00:00Z\n"
                        f"img/{paths[0].name},2026-06-01T14:00:01+02:00\n"
                        f"img/{paths[1].name},1780315202.5\n")
    frames, _ = play(f"file://{tmp_path}?fps=200&manifest={manifest}", 3)
    assert [int(f.image[0, 0, 0]) for f in frames] == [20, 0, 10]
    assert [f.timestamp for f in frames] == [1780315200.0, 1780315201.0, 1780315202.5]


def test_bad_manifest_line_is_named(tmp_path):
    from drivers.file import read_manifest

    manifest = tmp_path / "m.csv"
    manifest.write_text("file,timestamp\na.png,yesterday\n")
    with pytest.raises(DeviceOpenError, match=r"m.csv line 2"):
        read_manifest(manifest)
    manifest.write_text("file,timestamp\na.png,2026-06-01T12:00:00\n")
    with pytest.raises(DeviceOpenError, match="no UTC offset"):
        read_manifest(manifest)


def test_empty_folder_is_reported_and_retried(tmp_path):
    camera = open_device(f"file://{tmp_path}?fps=50")
    with camera:
        assert wait_for(lambda: camera.status().state == DeviceState.FAILED)
        assert "no images" in camera.status().last_error
        write_frames(tmp_path, 2)  # frames appear: the supervisor picks them up
        assert camera.read(timeout=15.0) is not None


def test_video_file(tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (32, 24))
    for i in range(4):
        writer.write(np.full((24, 32, 3), 60 * i, np.uint8))
    writer.release()
    frames, _ = play(f"file://{path}?fps=200", 4)
    assert len(frames) == 4
    assert [round(float(f.image.mean()) / 60) for f in frames] == [0, 1, 2, 3]


def test_intrinsics_option(tmp_path):
    write_frames(tmp_path, 1)
    frames, _ = play(f"file://{tmp_path}?fps=200&intrinsics=500,501,16,12", 1)
    k = frames[0].intrinsics
    assert (k.fx, k.fy, k.cx, k.cy, k.width, k.height) == (500, 501, 16, 12, 32, 24)

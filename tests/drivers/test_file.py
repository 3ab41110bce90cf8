"""The file:// camera on folders, globs, manifests and videos the tests write."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from appliance.errors import DriverError, FrameSourceError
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
    from drivers.frames import read_manifest

    write_frames(tmp_path, 1)
    manifest = tmp_path / "m.csv"
    manifest.write_text("file,timestamp\nframe000.png,yesterday\n")
    with pytest.raises(FrameSourceError, match=r"m\.csv: line 2: .*neither epoch seconds nor ISO"):
        read_manifest(manifest)
    manifest.write_text("file,timestamp\nframe000.png,2026-06-01T12:00:00\n")
    with pytest.raises(FrameSourceError, match=r"line 2: .*no UTC offset"):
        read_manifest(manifest)
    manifest.write_text("file,timestamp\nframe000.png,1.0\nmissing.png,2.0\n")
    with pytest.raises(FrameSourceError, match=r"line 3: .*missing\.png does not exist"):
        read_manifest(manifest)
    manifest.write_text("file,timestamp\nframe000.png\n")
    with pytest.raises(FrameSourceError, match="line 2: expected file,timestamp"):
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


def test_manifest_path_that_is_missing_fails_to_open(tmp_path):
    camera = open_device(f"file://{tmp_path}?fps=50&manifest={tmp_path / 'none.csv'}")
    with camera:
        assert wait_for(lambda: camera.status().state == DeviceState.FAILED)
        assert "none.csv: cannot read" in camera.status().last_error


def test_corrupt_image_is_a_read_error_naming_the_file(tmp_path):
    write_frames(tmp_path, 2)
    (tmp_path / "frame001.png").write_bytes(b"not a png")
    camera = open_device(f"file://{tmp_path}?fps=200")
    camera._open()
    try:
        camera._read()
        with pytest.raises(DriverError, match=r"frame001\.png: not a readable image"):
            while camera._read() is None:  # a DriverError: the supervisor reopens, the daemon runs on
                pass
    finally:
        camera._close()


# -- the shared reader (drivers.frames), used by the driver and every offline command -------------

@pytest.mark.parametrize("header", ["file,timestamp", "file,time", "File, Time"])
def test_manifest_takes_either_header_name(tmp_path, header):
    from drivers.frames import read_manifest

    paths = write_frames(tmp_path / "img", 2)
    manifest = tmp_path / "manifest.csv"
    manifest.write_text(f"{header}\n# a comment\nimg/{paths[1].name},2026-06-21T08:00:00Z\n\n"
                        f"{paths[0]},1782028801\n")
    rows = read_manifest(manifest)
    assert [r.path for r in rows] == [paths[1], paths[0]]
    assert [r.time_text for r in rows] == ["2026-06-21T08:00:00Z", "1782028801"]
    assert [r.epoch for r in rows] == [1782028800.0, 1782028801.0]
    frames, _ = play(f"file://{tmp_path}?fps=200&manifest={manifest}", 2)
    assert [f.timestamp for f in frames] == [1782028800.0, 1782028801.0]


@pytest.mark.parametrize("text", ["", "name,stamp\na.png,1\n", "file\n", "a.png,1.0\n"])
def test_manifest_without_the_header_is_refused(tmp_path, text):
    from drivers.frames import read_manifest

    manifest = tmp_path / "m.csv"
    manifest.write_text(text)
    with pytest.raises(FrameSourceError, match=r"m\.csv: line 1: expected the header file,timestamp"):
        read_manifest(manifest)


def test_list_images_of_folder_glob_and_single_file(tmp_path):
    from drivers.frames import list_images

    jpgs = write_frames(tmp_path, 3, ".jpg")
    pngs = write_frames(tmp_path, 2, ".PNG")
    (tmp_path / "notes.txt").write_text("not an image")
    (tmp_path / "dir.png").mkdir()
    assert list_images(tmp_path) == sorted(jpgs + pngs)
    assert list_images(f"{tmp_path}/*.jpg") == jpgs
    assert list_images(str(jpgs[1])) == [jpgs[1]]
    nested = write_frames(tmp_path / "b", 1) + write_frames(tmp_path / "a", 1)
    assert list_images(f"{tmp_path}/*/frame*.png") == sorted(nested)


def test_list_images_names_what_is_wrong(tmp_path):
    from drivers.frames import list_images

    (tmp_path / "empty").mkdir()
    (tmp_path / "notes.txt").write_text("x")
    cases = {tmp_path / "nothing": "nothing: no such file or folder",
             tmp_path / "empty": "empty: no images",
             tmp_path / "empty" / "*.png": r"\*\.png: no images match the pattern",
             tmp_path / "gone" / "*.png": r"folder \S*gone does not exist",
             tmp_path / "notes.txt": "notes.txt: not an image file"}
    for spec, message in cases.items():
        with pytest.raises(FrameSourceError, match=message):
            list_images(spec)
    with pytest.raises(FrameSourceError, match=r"^--left \S*nothing: no such file or folder"):
        list_images(tmp_path / "nothing", "--left")


def test_read_image_modes_and_errors(tmp_path):
    from drivers.frames import read_image

    path = write_frames(tmp_path, 2)[1]
    assert read_image(path).shape == (24, 32, 3)
    assert read_image(path, "grey").shape == (24, 32)
    deep = tmp_path / "deep.png"
    cv2.imwrite(str(deep), np.full((4, 4), 4000, np.uint16))
    assert read_image(deep, "unchanged").dtype == np.uint16
    (tmp_path / "bad.png").write_bytes(b"\x89PNG garbage")
    with pytest.raises(FrameSourceError, match=r"bad\.png: not a readable image"):
        read_image(tmp_path / "bad.png")
    with pytest.raises(FrameSourceError, match=r"gone\.png: no such file"):
        read_image(tmp_path / "gone.png", "grey")


def test_read_frames_of_images_and_of_a_video(tmp_path):
    from drivers.frames import read_frames

    paths = write_frames(tmp_path / "img", 3)
    got = list(read_frames(tmp_path / "img", "grey"))
    assert [name for name, _ in got] == [str(p) for p in paths]
    assert [int(image[0, 0]) for _, image in got] == [0, 10, 20]
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (32, 24))
    for i in range(3):
        writer.write(np.full((24, 32, 3), 60 * i, np.uint8))
    writer.release()
    got = list(read_frames(video, "grey"))
    assert [name for name, _ in got] == [f"{video}:{i}" for i in range(3)]
    assert all(image.ndim == 2 for _, image in got)
    (tmp_path / "notes.txt").write_text("not a video")
    with pytest.raises(FrameSourceError, match=r"notes\.txt: OpenCV cannot open this video"):
        list(read_frames(tmp_path / "notes.txt"))


def test_a_folder_whose_name_looks_like_a_pattern_is_a_folder(tmp_path):
    from drivers.frames import list_images

    paths = write_frames(tmp_path / "run[1]", 2)
    assert list_images(tmp_path / "run[1]") == paths

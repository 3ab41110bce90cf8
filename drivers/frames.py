"""Recorded frames, read one way for the ``file://`` camera and every offline command.

A frame source is a folder of images (taken in name order), a glob pattern, one image file, a
video file, or a CSV manifest ``file,timestamp`` (``file,time`` is accepted as the same header)
giving the order and the time of each frame: epoch seconds or ISO-8601 with an offset or ``Z``,
paths relative to the manifest. Every error is a FrameSourceError whose ``source`` names the file
(or the option and path) and whose problem names the line where there is one.
"""

from __future__ import annotations

import csv
import glob
from collections.abc import Callable, Iterator
from datetime import datetime
from pathlib import Path
from typing import Literal, NamedTuple

import cv2
import numpy as np

from appliance.errors import FrameSourceError

IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm"})
TIME_HEADERS = ("timestamp", "time")
ReadMode = Literal["colour", "grey", "unchanged"]
READ_FLAGS = {"colour": cv2.IMREAD_COLOR, "grey": cv2.IMREAD_GRAYSCALE, "unchanged": cv2.IMREAD_UNCHANGED}


class ManifestRow(NamedTuple):
    """One frame of a manifest: the image, its time as written, and that time in epoch seconds."""

    path: Path
    time_text: str
    epoch: float


def _where(spec: str | Path, label: str) -> str:
    return f"{label} {spec}" if label else str(spec)


def is_image(path: Path) -> bool:
    return path.suffix.lower() in IMAGE_SUFFIXES


def is_video(spec: str | Path) -> bool:
    """True when ``spec`` is an existing file that is not an image (it is then read as a video)."""
    path = Path(spec)
    return path.is_file() and not is_image(path)


def list_images(spec: str | Path, label: str = "") -> list[Path]:
    """Image files of a folder, a glob pattern or one image file, in path (name) order.

    ``label`` (an option name such as ``--frames``) leads each error message."""
    path, where = Path(spec), _where(spec, label)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if is_image(p) and p.is_file())
        if not files:
            raise FrameSourceError(f"no images ({', '.join(sorted(IMAGE_SUFFIXES))})", where)
        return files
    if path.is_file():
        if not is_image(path):
            raise FrameSourceError(f"not an image file ({', '.join(sorted(IMAGE_SUFFIXES))})", where)
        return [path]
    if not _has_wildcard(str(spec)):
        raise FrameSourceError("no such file or folder", where)
    return _matching_images(path, where)


def _matching_images(pattern: Path, where: str) -> list[Path]:
    folder = _fixed_part(pattern)
    if not folder.is_dir():
        raise FrameSourceError(f"folder {folder} does not exist", where)
    files = sorted(Path(p) for p in glob.glob(str(pattern)) if is_image(Path(p)) and Path(p).is_file())
    if not files:
        raise FrameSourceError("no images match the pattern", where)
    return files


def _has_wildcard(text: str) -> bool:
    return any(ch in text for ch in "*?[")


def _fixed_part(pattern: Path) -> Path:
    """The leading folders of a glob pattern that hold no wildcard."""
    parts = []
    for part in pattern.parent.parts:
        if _has_wildcard(part):
            break
        parts.append(part)
    return Path(*parts) if parts else Path(".")


def read_image(path: Path | str, mode: ReadMode = "colour") -> np.ndarray:
    """One image: ``colour`` 8-bit BGR, ``grey`` 8-bit single channel, ``unchanged`` as stored."""
    path = Path(path)
    image = cv2.imread(str(path), READ_FLAGS[mode])
    if image is None:
        reason = "not a readable image" if path.is_file() else "no such file"
        raise FrameSourceError(reason, str(path))
    return image


def open_video(spec: str | Path) -> cv2.VideoCapture:
    """An opened OpenCV capture of a video file."""
    capture = cv2.VideoCapture(str(spec))
    if not capture.isOpened():
        capture.release()
        raise FrameSourceError("OpenCV cannot open this video", str(spec))
    return capture


Named = tuple[str, np.ndarray]


def read_frames(spec: str | Path, mode: ReadMode = "colour", label: str = "",
                bad: Callable[[str, object], None] | None = None) -> Iterator[Named]:
    """(name, image) of every frame of a folder, glob, image or video, in order. Names are the
    paths as found, or ``video:index``; ``grey`` video frames are converted from colour. An
    unreadable image raises, or with ``bad`` is handed to it (name, error) and skipped."""
    if is_video(spec):
        yield from _video_frames(spec, mode)
        return
    for path in list_images(spec, label):
        try:
            image = read_image(path, mode)
        except FrameSourceError as exc:
            if bad is None:
                raise
            bad(str(path), exc)
            continue
        yield str(path), image


def _video_frames(spec: str | Path, mode: ReadMode) -> Iterator[Named]:
    capture = open_video(spec)
    try:
        index = 0
        while True:
            ok, frame = capture.read()
            if not ok:
                break
            if mode == "grey" and frame.ndim == 3:
                frame = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
            yield f"{spec}:{index}", frame
            index += 1
        if index == 0:
            raise FrameSourceError("the video has no readable frames", str(spec))
    finally:
        capture.release()


def parse_time(text: str) -> float:
    """Epoch seconds from a number or an ISO-8601 string with an offset (or ``Z``)."""
    text = text.strip()
    try:
        return float(text)
    except ValueError:
        pass
    try:
        stamp = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        raise ValueError(f"time {text!r} is neither epoch seconds nor ISO-8601") from None
    if stamp.tzinfo is None:
        raise ValueError(f"time {text!r} has no UTC offset (add +hh:mm or Z)")
    return stamp.timestamp()


def read_manifest(path: Path | str) -> list[ManifestRow]:
    """Rows of a ``file,timestamp`` (or ``file,time``) CSV; every listed image must exist."""
    path = Path(path)
    try:
        text = path.read_text("utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) else "not UTF-8 text"
        raise FrameSourceError(f"cannot read: {reason}", str(path)) from exc
    lines = list(csv.reader(text.splitlines()))
    header = [cell.strip().lower() for cell in lines[0][:2]] if lines else []
    if len(header) < 2 or header[0] != "file" or header[1] not in TIME_HEADERS:
        raise FrameSourceError("line 1: expected the header file,timestamp (or file,time)", str(path))
    rows = [_manifest_row(path, number, row) for number, row in enumerate(lines[1:], start=2)
            if row and not row[0].lstrip().startswith("#")]
    if not rows:
        raise FrameSourceError("no frames listed", str(path))
    return rows


def _manifest_row(manifest: Path, number: int, row: list[str]) -> ManifestRow:
    if len(row) < 2:
        raise FrameSourceError(f"line {number}: expected file,timestamp", str(manifest))
    try:
        epoch = parse_time(row[1])
    except ValueError as exc:
        raise FrameSourceError(f"line {number}: {exc}", str(manifest)) from None
    image = manifest.parent / row[0].strip()
    if not image.is_file():
        raise FrameSourceError(f"line {number}: {image} does not exist", str(manifest))
    return ManifestRow(image, row[1].strip(), epoch)

"""Frame sources for the offline tools: a folder of images, a glob pattern, or a video file."""

from __future__ import annotations

import glob
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import numpy as np

from appliance.errors import ConfigError, InputError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".pgm", ".ppm", ".tif", ".tiff")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".webm", ".mpg", ".mpeg")


def frame_files(spec: str) -> list[Path] | None:
    """Image files named by a folder or a glob, in name order; None when ``spec`` is a video."""
    path = Path(spec)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise ConfigError(f"--frames {spec}: the folder has no images ({', '.join(IMAGE_SUFFIXES)})")
        return files
    if path.is_file() and path.suffix.lower() in VIDEO_SUFFIXES:
        return None
    if path.is_file() and path.suffix.lower() in IMAGE_SUFFIXES:
        return [path]
    matches = sorted(Path(p) for p in glob.glob(spec) if Path(p).suffix.lower() in IMAGE_SUFFIXES)
    if not matches:
        raise ConfigError(f"--frames {spec}: no such folder, video or images matching the pattern")
    return matches


def read_frames(spec: str, bad: Callable[[str, str], None] | None = None
                ) -> Iterator[tuple[str, np.ndarray]]:
    """(name, grey image) pairs in order. Names are paths as found, or ``video:index``. An
    unreadable image raises, or with ``bad`` is passed to it (name, why) and skipped."""
    files = frame_files(spec)
    if files is None:
        yield from _video(spec)
        return
    for path in files:
        image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if image is None:
            if bad is None:
                raise InputError(f"{path}: not a readable image")
            bad(str(path), "not a readable image")
            continue
        yield str(path), image


def _video(spec: str) -> Iterator[tuple[str, np.ndarray]]:
    capture = cv2.VideoCapture(spec)
    if not capture.isOpened():
        raise InputError(f"{spec}: cannot open the video")
    try:
        index = 0
        while True:
            ok, frame = capture.read()
            if not ok:
                break
            yield f"{spec}:{index}", cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame
            index += 1
        if index == 0:
            raise InputError(f"{spec}: the video has no readable frames")
    finally:
        capture.release()


def parse_roi(text: str | None) -> tuple[int, int, int, int] | None:
    """``x,y,w,h`` in pixels of the input image."""
    if text is None:
        return None
    try:
        x, y, w, h = (int(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"--roi {text!r}: expected four integers x,y,w,h") from None
    if w < 8 or h < 8 or x < 0 or y < 0:
        raise ConfigError(f"--roi {text!r}: needs x, y >= 0 and w, h >= 8")
    return x, y, w, h


def crop(image: np.ndarray, roi: tuple[int, int, int, int] | None, name: str) -> np.ndarray:
    if roi is None:
        return image
    x, y, w, h = roi
    if x + w > image.shape[1] or y + h > image.shape[0]:
        raise ConfigError(f"--roi {x},{y},{w},{h} is outside {name} ({image.shape[1]}x{image.shape[0]})")
    return image[y:y + h, x:x + w]

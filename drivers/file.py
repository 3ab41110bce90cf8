"""``file://`` cameras: a folder or glob of images, or a video file, played at ``fps``.

    file:///data/site/frames?fps=10&loop=true
    file:///data/site/*.png?manifest=/data/site/manifest.csv
    file:///data/site/clip.mp4?fps=25

Timestamps come from an optional CSV manifest (``file,timestamp``: epoch seconds or ISO-8601
with an offset; paths relative to the manifest), else from the clock when a frame is emitted.
"""

from __future__ import annotations

import csv
import glob
import os
from datetime import datetime
from pathlib import Path

import cv2
import numpy as np

from appliance.errors import DeviceOpenError, DeviceReadError, EndOfStream
from drivers.base import Camera
from drivers.pacing import Pacer
from drivers.samples import Frame, Intrinsics
from drivers.url import DeviceUrl, Option, boolean, positive_float

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm"}


def parse_intrinsics(text: str) -> tuple[float, float, float, float]:
    values = tuple(float(part) for part in text.split(","))
    if len(values) != 4:
        raise ValueError("expected fx,fy,cx,cy")
    return values  # type: ignore[return-value]


def parse_time(text: str) -> float:
    """Epoch seconds from a number or an ISO-8601 string with an offset (or ``Z``)."""
    text = text.strip()
    try:
        return float(text)
    except ValueError:
        pass
    stamp = datetime.fromisoformat(text.replace("Z", "+00:00"))
    if stamp.tzinfo is None:
        raise ValueError(f"time {text!r} has no UTC offset")
    return stamp.timestamp()


def read_manifest(path: Path) -> list[tuple[Path, float]]:
    """Rows of a ``file,timestamp`` CSV; errors name the file and line."""
    rows: list[tuple[Path, float]] = []
    try:
        handle = path.open(newline="", encoding="utf-8")
    except OSError as exc:
        raise DeviceOpenError(f"manifest {path}: {exc.strerror}") from exc
    with handle:
        reader = csv.reader(handle)
        for line_no, row in enumerate(reader, start=1):
            if not row or row[0].startswith("#"):
                continue
            if line_no == 1 and row[0].strip().lower() == "file":
                continue
            if len(row) < 2:
                raise DeviceOpenError(f"manifest {path} line {line_no}: expected file,timestamp")
            try:
                stamp = parse_time(row[1])
            except ValueError as exc:
                raise DeviceOpenError(f"manifest {path} line {line_no}: {exc}") from exc
            rows.append((path.parent / row[0].strip(), stamp))
    if not rows:
        raise DeviceOpenError(f"manifest {path}: no frames listed")
    return rows


def list_images(target: str) -> list[Path]:
    """Images of a folder or a glob, in name order."""
    if any(ch in target for ch in "*?["):
        paths = [Path(p) for p in glob.glob(target)]
    elif os.path.isdir(target):
        paths = list(Path(target).iterdir())
    else:
        return []
    return sorted(p for p in paths if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())


class FileCamera(Camera):
    """Recorded frames played back as a camera."""

    OPTIONS = {
        "fps": Option(positive_float, 10.0, "frames per second"),
        "loop": Option(boolean, False, "start again at the end instead of ending"),
        "manifest": Option(str, "", "CSV file,timestamp giving frame order and times"),
        "intrinsics": Option(parse_intrinsics, None, "fx,fy,cx,cy in pixels"),
        "grey": Option(boolean, False, "deliver single-channel frames"),
    }

    def __init__(self, url: DeviceUrl, **kwargs: object) -> None:
        super().__init__(url, **kwargs)  # type: ignore[arg-type]
        self._items: list[tuple[Path, float | None]] = []
        self._video: cv2.VideoCapture | None = None
        self._index = 0
        self._sequence = 0
        self._pacer = Pacer(self.clock, self.options["fps"])

    def _open(self) -> None:
        target = self.url.target
        manifest = self.options["manifest"]
        if manifest:
            self._items = [(p, t) for p, t in read_manifest(Path(manifest))]
        elif os.path.isfile(target) and Path(target).suffix.lower() not in IMAGE_SUFFIXES:
            video = cv2.VideoCapture(target)
            if not video.isOpened():
                raise DeviceOpenError(f"{target}: OpenCV cannot open this video")
            self._video = video
        else:
            self._items = [(p, None) for p in list_images(target)]
            if not self._items:
                raise DeviceOpenError(f"{target}: no images ({', '.join(sorted(IMAGE_SUFFIXES))})")

    def _close(self) -> None:
        if self._video is not None:
            self._video.release()
            self._video = None

    def _read(self) -> Frame | None:
        if not self._pacer.ready(self._stop):
            return None
        image, stamp, source = self._next_image()
        if self.options["grey"] and image.ndim == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        self._sequence += 1
        return Frame(
            image=image,
            timestamp=stamp if stamp is not None else self.clock.wall(),
            sequence=self._sequence,
            intrinsics=self._intrinsics(image),
            source=source,
        )

    def _next_image(self) -> tuple[np.ndarray, float | None, str]:
        if self._video is not None:
            ok, image = self._video.read()
            if not ok:
                if not self.options["loop"]:
                    raise EndOfStream(f"{self.url.target}: end of video")
                self._video.set(cv2.CAP_PROP_POS_FRAMES, 0)
                ok, image = self._video.read()
                if not ok:
                    raise DeviceReadError(f"{self.url.target}: cannot rewind video")
            return image, None, self.url.target
        if self._index >= len(self._items):
            if not self.options["loop"]:
                raise EndOfStream(f"{self.url.target}: last of {len(self._items)} frames played")
            self._index = 0
        path, stamp = self._items[self._index]
        self._index += 1
        flags = cv2.IMREAD_UNCHANGED if self.options["grey"] else cv2.IMREAD_COLOR
        image = cv2.imread(str(path), flags)
        if image is None:
            raise DeviceReadError(f"{path}: not a readable image")
        if image.dtype != "uint8":
            image = cv2.convertScaleAbs(image, alpha=255.0 / max(1, int(image.max())))
        return image, stamp, str(path)

    def _intrinsics(self, image: np.ndarray) -> Intrinsics | None:
        values = self.options["intrinsics"]
        if values is None:
            return None
        fx, fy, cx, cy = values
        return Intrinsics(fx, fy, cx, cy, width=image.shape[1], height=image.shape[0])

"""``file://`` cameras: a folder or glob of images, or a video file, played at ``fps``.

    file:///data/site/frames?fps=10&loop=true
    file:///data/site/*.png?manifest=/data/site/manifest.csv
    file:///data/site/clip.mp4?fps=25

Timestamps come from an optional CSV manifest (``file,timestamp`` or ``file,time``: epoch
seconds or ISO-8601 with an offset; paths relative to the manifest), else from the clock when a
frame is emitted. Listing, manifests and image reading are ``drivers.frames``, shared with the
offline commands.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from appliance.errors import DeviceReadError, EndOfStream
from drivers.base import Camera
from drivers.frames import is_video, list_images, open_video, read_image, read_manifest
from drivers.pacing import Pacer
from drivers.samples import Frame, Intrinsics
from drivers.url import DeviceUrl, Option, boolean, positive_float


def parse_intrinsics(text: str) -> tuple[float, float, float, float]:
    values = tuple(float(part) for part in text.split(","))
    if len(values) != 4:
        raise ValueError("expected fx,fy,cx,cy")
    fx, fy, cx, cy = values
    return fx, fy, cx, cy


class FileCamera(Camera):
    """Recorded frames played back as a camera."""

    OPTIONS = {
        "fps": Option(positive_float, 10.0, "frames per second"),
        "loop": Option(boolean, False, "start again at the end instead of ending"),
        "manifest": Option(str, "", "CSV file,timestamp (or file,time) giving frame order and times"),
        "intrinsics": Option(parse_intrinsics, None, "fx,fy,cx,cy in pixels"),
        "grey": Option(boolean, False, "deliver single-channel frames"),
    }

    def __init__(self, url: DeviceUrl, **kwargs: object) -> None:
        super().__init__(url, **kwargs)  # type: ignore[arg-type]  # Camera's keywords (name, clock), passed through
        self._items: list[tuple[Path, float | None]] = []
        self._video: cv2.VideoCapture | None = None
        self._index = 0
        self._sequence = 0
        self._pacer = Pacer(self.clock, self.options["fps"])

    def _open(self) -> None:
        target = self.url.target
        manifest = self.options["manifest"]
        if manifest:
            self._items = [(row.path, row.epoch) for row in read_manifest(manifest)]
        elif is_video(target):
            self._video = open_video(target)
        else:
            self._items = [(p, None) for p in list_images(target)]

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
        image = read_image(path, "unchanged" if self.options["grey"] else "colour")
        if image.dtype != "uint8":
            image = cv2.convertScaleAbs(image, alpha=255.0 / max(1, int(image.max())))
        return image, stamp, str(path)

    def _intrinsics(self, image: np.ndarray) -> Intrinsics | None:
        values = self.options["intrinsics"]
        if values is None:
            return None
        fx, fy, cx, cy = values
        return Intrinsics(fx, fy, cx, cy, width=image.shape[1], height=image.shape[0])

"""``cv://`` cameras through OpenCV ``VideoCapture``: ``cv://0`` or ``cv:///dev/video0``.

    cv://0?width=640&height=480&fps=30
"""

from __future__ import annotations

import cv2

from appliance.errors import DeviceOpenError, DeviceReadError
from drivers.base import Camera
from drivers.samples import Frame
from drivers.url import DeviceUrl, Option, choice, non_negative_int, positive_float

APIS = {"any": cv2.CAP_ANY, "v4l2": cv2.CAP_V4L2, "gstreamer": cv2.CAP_GSTREAMER}


class OpenCVCamera(Camera):
    """Any camera OpenCV can open; a failed grab counts as the camera vanishing."""

    OPTIONS = {
        "width": Option(non_negative_int, 0, "requested width in pixels (0: camera default)"),
        "height": Option(non_negative_int, 0, "requested height in pixels (0: camera default)"),
        "fps": Option(positive_float, None, "requested frame rate"),
        "api": Option(choice(*APIS), "any", "OpenCV capture API"),
    }

    def __init__(self, url: DeviceUrl, **kwargs: object) -> None:
        super().__init__(url, **kwargs)  # type: ignore[arg-type]  # Camera's keywords (name, clock), passed through
        target = url.target
        self._source: int | str = int(target) if target.isdigit() else target
        if not target:
            raise DeviceOpenError(f"{url.text}: name a camera index or device path")
        self._capture: cv2.VideoCapture | None = None
        self._sequence = 0

    def _open(self) -> None:
        capture = cv2.VideoCapture(self._source, APIS[self.options["api"]])
        if not capture.isOpened():
            capture.release()
            raise DeviceOpenError(f"OpenCV cannot open camera {self._source!r}")
        if self.options["width"]:
            capture.set(cv2.CAP_PROP_FRAME_WIDTH, self.options["width"])
        if self.options["height"]:
            capture.set(cv2.CAP_PROP_FRAME_HEIGHT, self.options["height"])
        if self.options["fps"]:
            capture.set(cv2.CAP_PROP_FPS, self.options["fps"])
        self._capture = capture

    def _close(self) -> None:
        if self._capture is not None:
            self._capture.release()
            self._capture = None

    def _read(self) -> Frame | None:
        assert self._capture is not None
        ok, image = self._capture.read()
        if not ok or image is None:
            raise DeviceReadError(f"camera {self._source!r} returned no frame")
        self._sequence += 1
        return Frame(image=image, timestamp=self.clock.wall(), sequence=self._sequence,
                     source=str(self._source))

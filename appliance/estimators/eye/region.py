"""Eye regions: from a face camera, OpenCV's Haar cascades (face, then eyes in its upper half),
tracked between frames by searching near the last region first and smoothing the box; from an
eye camera, the whole frame is the eye region, or the box ``x,y,w,h`` the user gives.

OpenCV's pip wheels of the 4.x line ship the cascades under ``cv2.data.haarcascades`` (else the
Debian ``opencv-data`` folder is used). OpenCV 5 dropped ``CascadeClassifier`` altogether: there
the face-camera path raises a clear error and eye cameras work as before.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from appliance.errors import ConfigError, EstimatorError

FACE = "haarcascade_frontalface_default.xml"
EYE = "haarcascade_eye.xml"
FALLBACK_DIRS = ("/usr/share/opencv4/haarcascades", "/usr/share/opencv/haarcascades",
                 "/usr/local/share/opencv4/haarcascades")

Box = tuple[int, int, int, int]  # x, y, w, h (px)


def cascade_path(name: str) -> Path:
    """Where the named Haar cascade file is: OpenCV's own data folder first."""
    folders = [getattr(getattr(cv2, "data", None), "haarcascades", ""), *FALLBACK_DIRS]
    for folder in folders:
        if folder and (Path(folder) / name).is_file():
            return Path(folder) / name
    raise EstimatorError(f"Haar cascade {name} not found in {', '.join(f for f in folders if f)}; "
                         "install OpenCV's data files (Debian: apt-get install opencv-data)")


def load_cascade(name: str):
    if not hasattr(cv2, "CascadeClassifier"):
        raise EstimatorError(f"OpenCV {cv2.__version__} has no Haar cascade detector (removed in 5.0); "
                             "face cameras need opencv-python-headless 4.x")
    path = cascade_path(name)
    cascade = cv2.CascadeClassifier(str(path))
    if cascade.empty():
        raise EstimatorError(f"Haar cascade {path} could not be loaded")
    return cascade


@dataclass
class EyeRegionTracker:
    """Finds one eye (``side`` "left" or "right" in the image) on a face and tracks its box."""

    side: str = "left"
    margin: float = 0.25  # box grown by this fraction on each side
    smoothing: float = 0.5  # weight of the new box in the running box

    def __post_init__(self) -> None:
        self.faces = load_cascade(FACE)
        self.eyes = load_cascade(EYE)
        self.box: Box | None = None

    def reset(self) -> None:
        self.box = None

    def find(self, grey: np.ndarray) -> Box | None:
        """The eye box in image pixels, or None when no eye is seen (the last box is kept)."""
        found = None
        if self.box is not None:
            found = self._eye_near(grey, self.box)
        if found is None:
            found = self._eye_on_face(grey)
        if found is None:
            return None
        self.box = found if self.box is None else _blend(self.box, found, self.smoothing)
        return _grow(self.box, self.margin, grey.shape)

    def _eye_near(self, grey: np.ndarray, box: Box) -> Box | None:
        x, y, w, h = _grow(box, 1.0, grey.shape)
        eyes = self.eyes.detectMultiScale(grey[y:y + h, x:x + w], 1.1, 3, minSize=(12, 12))
        if len(eyes) == 0:
            return None
        cx, cy = box[0] + box[2] / 2 - x, box[1] + box[3] / 2 - y
        ex, ey, ew, eh = min(eyes, key=lambda e: (e[0] + e[2] / 2 - cx) ** 2 + (e[1] + e[3] / 2 - cy) ** 2)
        return int(ex + x), int(ey + y), int(ew), int(eh)

    def _eye_on_face(self, grey: np.ndarray) -> Box | None:
        faces = self.faces.detectMultiScale(grey, 1.1, 4, minSize=(40, 40))
        if len(faces) == 0:
            return None
        fx, fy, fw, fh = max(faces, key=lambda f: f[2] * f[3])
        upper = grey[fy:fy + fh // 2 + fh // 8, fx:fx + fw]
        eyes = self.eyes.detectMultiScale(upper, 1.1, 3, minSize=(max(12, fw // 10),) * 2)
        if len(eyes) == 0:
            return None
        eyes = sorted(eyes, key=lambda e: e[0])
        ex, ey, ew, eh = eyes[0] if self.side == "left" else eyes[-1]
        return int(ex + fx), int(ey + fy), int(ew), int(eh)


def _blend(old: Box, new: Box, weight: float) -> Box:
    x, y, w, h = (round((1 - weight) * o + weight * n) for o, n in zip(old, new, strict=True))
    return x, y, w, h


def _grow(box: Box, margin: float, shape: tuple[int, ...]) -> Box:
    x, y, w, h = box
    dx, dy = int(w * margin), int(h * margin)
    x0, y0 = max(0, x - dx), max(0, y - dy)
    x1, y1 = min(shape[1], x + w + dx), min(shape[0], y + h + dy)
    return x0, y0, x1 - x0, y1 - y0


def parse_roi(text: str | None) -> Box | None:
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


def crop(image: np.ndarray, roi: Box | None, name: str) -> np.ndarray:
    if roi is None:
        return image
    x, y, w, h = roi
    if x + w > image.shape[1] or y + h > image.shape[0]:
        raise ConfigError(f"--roi {x},{y},{w},{h} is outside {name} ({image.shape[1]}x{image.shape[0]})")
    return image[y:y + h, x:x + w]

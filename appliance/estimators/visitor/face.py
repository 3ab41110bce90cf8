"""Faces found with what opencv-python-headless ships: its frontal-face Haar cascade
(``cv2.data.haarcascades``, read from the installed package, nothing downloaded), and cut out
as a head crop framed like the enrolment crops (``face_crop``).

The crop is not rotated onto the eyes: OpenCV's eye cascade found both eyes in 113 of the 200
design-subject ORL faces, and its misplaced eyes cost more than the alignment gained
(docs/visitor.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from pathlib import Path

import cv2
import numpy as np

from appliance.errors import FieldsenseError

ALIGNED_SIZE = (64, 72)  # width, height (px) of the canonical face the features are taken on
NEAR_FACE_PX = 64  # face width (px) the followed face is searched at


@dataclass(frozen=True, slots=True)
class Box:
    """A face box in frame pixels: top-left corner, width and height."""

    x: int
    y: int
    w: int
    h: int

    @property
    def centre(self) -> tuple[float, float]:
        return self.x + self.w / 2.0, self.y + self.h / 2.0


@cache
def cascade(name: str) -> cv2.CascadeClassifier:
    """One of OpenCV's bundled Haar cascades, loaded once."""
    path = Path(getattr(getattr(cv2, "data", None), "haarcascades", "")) / name
    classifier = cv2.CascadeClassifier(str(path))
    if classifier.empty():
        raise FieldsenseError(f"OpenCV's cascade {path} is missing: is opencv-python-headless installed?")
    return classifier


def detect_faces(grey: np.ndarray, min_face_px: int = 48, scale: float = 1.0,
                 max_face_px: int | None = None) -> list[Box]:
    """Frontal faces in a grey frame, largest first. ``scale`` < 1 detects on a shrunk copy
    (faster); ``min_face_px`` and ``max_face_px`` bound the face side found (frame pixels)."""
    image = grey if scale == 1.0 else cv2.resize(grey, None, fx=scale, fy=scale,
                                                 interpolation=cv2.INTER_AREA)
    smallest = max(round(min_face_px * scale), 20)
    largest = (0, 0) if max_face_px is None else (max(round(max_face_px * scale), smallest),) * 2
    found = cascade("haarcascade_frontalface_default.xml").detectMultiScale(
        image, scaleFactor=1.15, minNeighbors=5, minSize=(smallest, smallest), maxSize=largest)
    boxes = [Box(*(round(v / scale) for v in row)) for row in np.asarray(found).reshape(-1, 4)]
    return sorted(boxes, key=lambda b: -b.w * b.h)


# The face crop cut around a cascade box, as fractions of the box width: left, top margins and
# the crop's width and height. A head-and-shoulders crop with the forehead and chin, framed as
# the enrolment crops usually are (the medians over ORL faces found by this cascade).
CROP_FRAME = (0.034, 0.277, 1.07, 1.30)


def face_crop(grey: np.ndarray, box: Box) -> np.ndarray:
    """The face crop around a detected ``box`` (``CROP_FRAME``), edge pixels repeated where it
    leaves the frame."""
    left, top, width, height = (round(f * box.w) for f in CROP_FRAME)
    x0, y0 = box.x - left, box.y - top
    pad = max(0, -x0, -y0, x0 + width - grey.shape[1], y0 + height - grey.shape[0])
    if pad:
        grey = cv2.copyMakeBorder(grey, pad, pad, pad, pad, cv2.BORDER_REPLICATE)
        x0, y0 = x0 + pad, y0 + pad
    return grey[y0: y0 + height, x0: x0 + width]


def detect_near(grey: np.ndarray, box: Box, min_face_px: int = 48) -> Box | None:
    """The face followed between whole-frame searches: the largest face within a window of
    twice ``box``'s size around it, of 0.75-1.35 times its width, searched with the face
    scaled to about ``NEAR_FACE_PX`` (a few of the cascade's scales instead of all); or None."""
    h, w = grey.shape
    x0, y0 = max(box.x - box.w // 2, 0), max(box.y - box.h // 2, 0)
    x1, y1 = min(box.x + box.w * 3 // 2, w), min(box.y + box.h * 3 // 2, h)
    if x1 - x0 < min_face_px or y1 - y0 < min_face_px:
        return None
    scale = min(1.0, NEAR_FACE_PX / box.w)
    found = detect_faces(np.ascontiguousarray(grey[y0:y1, x0:x1]), max(min_face_px, round(0.75 * box.w)),
                         scale, round(1.35 * box.w))
    return Box(found[0].x + x0, found[0].y + y0, found[0].w, found[0].h) if found else None

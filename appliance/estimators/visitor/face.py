"""Faces found and aligned with what opencv-python-headless ships: its Haar cascades
(``cv2.data.haarcascades``, read from the installed package, nothing downloaded).

``detect_faces`` finds face boxes in a grey frame; ``align`` maps a face to the canonical crop
(``ALIGNED_SIZE``) with the eyes at fixed points, by a similarity transform from the eyes the eye
cascade finds in the face's upper half, or from where the eyes sit in a face box when it finds
none.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from pathlib import Path

import cv2
import numpy as np

from appliance.errors import FieldsenseError

ALIGNED_SIZE = (64, 72)  # width, height (px) of the aligned face
EYE_LEFT = (18.0, 24.0)  # canonical eye centres (px) in the aligned face: image left, image right
EYE_RIGHT = (46.0, 24.0)
# where the eyes sit in a frontal-face cascade box (fractions of its width, height)
BOX_EYES = ((0.30, 0.38), (0.70, 0.38))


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
    path = Path(cv2.data.haarcascades) / name
    classifier = cv2.CascadeClassifier(str(path))
    if classifier.empty():
        raise FieldsenseError(f"OpenCV's cascade {path} is missing: is opencv-python-headless installed?")
    return classifier


def detect_faces(grey: np.ndarray, min_face_px: int = 48, scale: float = 1.0) -> list[Box]:
    """Frontal faces in a grey frame, largest first. ``scale`` < 1 detects on a shrunk copy
    (faster); ``min_face_px`` is the smallest face side found (frame pixels)."""
    image = grey if scale == 1.0 else cv2.resize(grey, None, fx=scale, fy=scale,
                                                 interpolation=cv2.INTER_AREA)
    smallest = max(int(round(min_face_px * scale)), 20)
    found = cascade("haarcascade_frontalface_default.xml").detectMultiScale(
        image, scaleFactor=1.15, minNeighbors=5, minSize=(smallest, smallest))
    boxes = [Box(*(int(round(v / scale)) for v in row)) for row in np.asarray(found).reshape(-1, 4)]
    return sorted(boxes, key=lambda b: -b.w * b.h)


def find_eyes(grey: np.ndarray, box: Box) -> tuple[tuple[float, float], tuple[float, float]] | None:
    """The two eye centres (frame px; image-left first) the eye cascade finds in the upper
    part of ``box``, or None when it does not find one on each side."""
    top = grey[box.y: box.y + int(box.h * 0.6), box.x: box.x + box.w]
    if top.size == 0:
        return None
    smallest = max(box.w // 8, 8)
    found = np.asarray(cascade("haarcascade_eye.xml").detectMultiScale(
        top, scaleFactor=1.1, minNeighbors=4, minSize=(smallest, smallest),
        maxSize=(box.w // 2, box.w // 2))).reshape(-1, 4)
    mid = box.w / 2.0
    left = [r for r in found if r[0] + r[2] / 2.0 < mid]
    right = [r for r in found if r[0] + r[2] / 2.0 >= mid]
    if not left or not right:
        return None

    def centre(r: np.ndarray) -> tuple[float, float]:
        return box.x + r[0] + r[2] / 2.0, box.y + r[1] + r[3] / 2.0

    a = centre(max(left, key=lambda r: r[2]))
    b = centre(max(right, key=lambda r: r[2]))
    dx, dy = b[0] - a[0], b[1] - a[1]
    # eyes about level and 0.25-0.75 of the box apart; anything else is a false eye
    if not 0.25 * box.w <= dx <= 0.75 * box.w or abs(dy) > 0.25 * dx:
        return None
    return a, b


def box_eyes(box: Box) -> tuple[tuple[float, float], tuple[float, float]]:
    """Where the eyes of a frontal face sit in its cascade box (frame px)."""
    (lx, ly), (rx, ry) = BOX_EYES
    return ((box.x + lx * box.w, box.y + ly * box.h), (box.x + rx * box.w, box.y + ry * box.h))


def warp_to_eyes(grey: np.ndarray, left: tuple[float, float], right: tuple[float, float]) -> np.ndarray:
    """The canonical aligned face: a similarity transform taking ``left``, ``right`` (frame
    px) to the canonical eye points."""
    src = np.array([left, right], np.float64)
    dst = np.array([EYE_LEFT, EYE_RIGHT], np.float64)
    s_vec, d_vec = src[1] - src[0], dst[1] - dst[0]
    scale = np.hypot(*d_vec) / max(np.hypot(*s_vec), 1e-6)
    angle = np.arctan2(s_vec[1], s_vec[0]) - np.arctan2(d_vec[1], d_vec[0])
    c, s = scale * np.cos(-angle), scale * np.sin(-angle)
    rot = np.array([[c, -s], [s, c]])
    shift = dst[0] - rot @ src[0]
    matrix = np.hstack([rot, shift[:, None]])
    return cv2.warpAffine(grey, matrix, ALIGNED_SIZE, flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE)


def align(grey: np.ndarray, box: Box, use_eyes: bool = True) -> tuple[np.ndarray, bool]:
    """(aligned face, whether the eye cascade placed it) for the face in ``box`` of ``grey``."""
    eyes = find_eyes(grey, box) if use_eyes else None
    left, right = eyes if eyes is not None else box_eyes(box)
    return warp_to_eyes(grey, left, right), eyes is not None


def crop_box(grey: np.ndarray) -> Box:
    """The face box of a face crop (``recognize --faces``): the face the cascade finds in it,
    else the whole crop."""
    h, w = grey.shape[:2]
    found = detect_faces(grey, min_face_px=max(min(w, h) // 3, 20))
    return found[0] if found else Box(0, 0, w, h)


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

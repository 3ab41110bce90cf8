"""Label images and ROI masks of the shadow tools (frames are read by ``drivers.frames``)."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

from appliance.errors import FieldsenseError, InputError
from drivers.frames import read_image


def read_roi(path: Path | None, shape: tuple[int, int]) -> np.ndarray | None:
    """Boolean ROI (non-zero pixels inside), checked against the frame size ``shape`` (h, w)."""
    if path is None:
        return None
    roi = read_image(path, "grey") > 0
    if roi.shape != shape:
        raise InputError(f"{path}: ROI is {roi.shape[1]}x{roi.shape[0]}, frames are "
                         f"{shape[1]}x{shape[0]}")
    return roi


def frame_number(path: Path) -> int | None:
    """The last group of digits in the file name (``in000123.jpg`` -> 123)."""
    found = re.findall(r"\d+", path.stem)
    return int(found[-1]) if found else None


def write_png(path: Path, image: np.ndarray) -> None:
    """``image`` as a PNG at zlib level 1: the same pixels as the default level's in a
    fraction of the time (label images are mostly one value and compress well at any level)."""
    if not cv2.imwrite(str(path), image, (cv2.IMWRITE_PNG_COMPRESSION, 1)):
        raise FieldsenseError(f"{path}: cannot write")

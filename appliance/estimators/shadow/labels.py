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


# rows stored unfiltered: a label image is mostly runs of one value, which zlib packs as well
# without PNG's per-row filter search (the same pixels, written in 0.6 of the time, smaller)
_FILTER = getattr(cv2, "IMWRITE_PNG_FILTER", None)  # OpenCV 4.10 on
_PNG_PARAMS = () if _FILTER is None else (_FILTER, cv2.IMWRITE_PNG_FILTER_NONE)


def write_png(path: Path, image: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image, _PNG_PARAMS):
        raise FieldsenseError(f"{path}: cannot write")

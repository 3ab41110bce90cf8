"""Reading frame folders and masks for the offline tools (errors name the file)."""

from __future__ import annotations

import glob
import re
from pathlib import Path

import cv2
import numpy as np

from appliance.errors import FieldsenseError, InputError

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm"}


def list_frames(spec: str, option: str = "--frames") -> list[Path]:
    """Image files of a folder or a glob pattern, in name order (``option`` names the argument
    in errors)."""
    path = Path(spec)
    if path.is_dir():
        files = [p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES]
    else:
        files = [Path(p) for p in glob.glob(spec) if Path(p).suffix.lower() in IMAGE_SUFFIXES]
    if not files:
        if path.is_dir():
            raise InputError(f"{option} {spec}: the folder has no image files ({', '.join(IMAGE_SUFFIXES)})")
        if path.exists():
            raise InputError(f"{option} {spec}: not a folder or a glob pattern of images")
        if glob.has_magic(spec):
            raise InputError(f"{option} {spec}: no image files match the pattern")
        raise InputError(f"{option} {spec}: no such folder")
    return sorted(files, key=lambda p: p.name)


def read_colour(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise InputError(f"{path}: not a readable image")
    return image


def read_grey(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise InputError(f"{path}: not a readable image")
    return image


def read_roi(path: Path | None, shape: tuple[int, int]) -> np.ndarray | None:
    """Boolean ROI (non-zero pixels inside), checked against the frame size ``shape`` (h, w)."""
    if path is None:
        return None
    roi = read_grey(path) > 0
    if roi.shape != shape:
        raise InputError(f"{path}: ROI is {roi.shape[1]}x{roi.shape[0]}, frames are "
                              f"{shape[1]}x{shape[0]}")
    return roi


def frame_number(path: Path) -> int | None:
    """The last group of digits in the file name (``in000123.jpg`` -> 123)."""
    found = re.findall(r"\d+", path.stem)
    return int(found[-1]) if found else None


def write_png(path: Path, image: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image):
        raise FieldsenseError(f"{path}: cannot write")

"""Image preparation shared by the pupil finders: grey conversion, padding mask, glint removal."""

from __future__ import annotations

import cv2
import numpy as np

from appliance.errors import EstimatorError


def to_grey(image: np.ndarray) -> np.ndarray:
    """8-bit grey from grey, BGR or BGRA uint8 images."""
    if image.dtype != np.uint8:
        raise EstimatorError(f"eye image must be uint8, got {image.dtype}")
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] in (3, 4):
        code = cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        return cv2.cvtColor(image, code)
    raise EstimatorError(f"eye image has shape {image.shape}; expected HxW or HxWx3")


def valid_mask(grey: np.ndarray) -> np.ndarray:
    """True where the pixel is image content: rows and columns of one constant value
    (padding added when a crop ran off the sensor) are excluded."""
    valid = np.ones(grey.shape, bool)
    rows = grey.max(axis=1) == grey.min(axis=1)
    cols = grey.max(axis=0) == grey.min(axis=0)
    valid[rows, :] = False
    valid[:, cols] = False
    return valid


def glint_mask(grey: np.ndarray, pupil_scale_px: float) -> np.ndarray:
    """Corneal reflections: small spots much brighter than their surround (white top-hat),
    dilated by a pixel or two. ``pupil_scale_px`` is a rough pupil radius setting the spot size."""
    size = int(max(5, round(pupil_scale_px * 0.6)) | 1)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
    tophat = cv2.morphologyEx(grey, cv2.MORPH_TOPHAT, kernel).astype(np.float32)
    spread = float(np.median(np.abs(tophat - np.median(tophat)))) * 1.4826 + 1.0
    mask = (tophat > max(25.0, 8.0 * spread)).astype(np.uint8)
    if not mask.any():
        return mask.astype(bool)
    grow = max(1, round(pupil_scale_px * 0.08))
    mask = cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow + 1, 2 * grow + 1)))
    return mask.astype(bool)


def remove_glints(grey: np.ndarray, pupil_scale_px: float) -> tuple[np.ndarray, np.ndarray]:
    """The image with glints in-painted from their surround (OpenCV Telea), and the glint mask."""
    mask = glint_mask(grey, pupil_scale_px)
    if not mask.any():
        return grey, mask
    radius = max(2.0, pupil_scale_px * 0.15)
    return cv2.inpaint(grey, mask.astype(np.uint8), radius, cv2.INPAINT_TELEA), mask


def default_pupil_scale(shape: tuple[int, ...]) -> float:
    """A rough pupil radius (px) for an eye-region crop of this size: a tenth of the short side."""
    return max(3.0, min(shape[:2]) / 10.0)

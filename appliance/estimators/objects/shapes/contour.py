"""The outer contour of a binary silhouette, resampled to equally spaced points.

Masks are 2-D arrays, nonzero = shape. The largest connected component's outer boundary is
taken (specks and holes are ignored), traced counter-clockwise in image coordinates (x right,
y down) and resampled to ``n`` points equally spaced in arc length, starting at the point
farthest from the centroid (any start does: matching is cyclic)."""

from __future__ import annotations

import cv2
import numpy as np

from appliance.errors import InputError

MIN_AREA_PX = 12  # a component smaller than this is no shape


def read_mask(path: str) -> np.ndarray:
    """A binary mask (bool) from an image file; InputError naming the file if it cannot be used."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputError(f"{path}: not an image file OpenCV can read")
    if image.ndim == 3:
        image = image[..., :3].max(axis=2) if image.shape[2] >= 3 else image[..., 0]
    mask = image > (image.max() // 2 if image.max() > 0 else 0)
    if not mask.any():
        raise InputError(f"{path}: the image has no shape (no pixel above half its maximum)")
    if mask.all():
        raise InputError(f"{path}: the image is all shape (a silhouette needs background)")
    return mask


def outer_contour(mask: np.ndarray) -> np.ndarray:
    """The largest component's outer boundary, (m, 2) float64 pixel centres, counter-clockwise."""
    if mask.ndim != 2:
        raise InputError(f"a silhouette mask is 2-D, this one has shape {mask.shape}")
    binary = np.ascontiguousarray(mask != 0, dtype=np.uint8)
    padded = cv2.copyMakeBorder(binary, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    contours, _ = cv2.findContours(padded, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise InputError("the mask has no shape")
    largest = max(contours, key=cv2.contourArea)
    if cv2.contourArea(largest) < MIN_AREA_PX:
        raise InputError(f"the mask's largest shape is under {MIN_AREA_PX} px")
    points = largest[:, 0, :].astype(np.float64) - 1.0
    if _signed_area(points) < 0:  # y down: positive area is counter-clockwise on screen
        points = points[::-1]
    return points


def _signed_area(points: np.ndarray) -> float:
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def resample(points: np.ndarray, n: int) -> np.ndarray:
    """``n`` points equally spaced in arc length along the closed polygon ``points``."""
    closed = np.vstack([points, points[:1]])
    steps = np.hypot(*np.diff(closed, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    targets = np.linspace(0.0, arc[-1], n, endpoint=False)
    x = np.interp(targets, arc, closed[:, 0])
    y = np.interp(targets, arc, closed[:, 1])
    out = np.stack([x, y], axis=1)
    far = int(np.argmax(np.hypot(*(out - out.mean(axis=0)).T)))
    return np.roll(out, -far, axis=0)


def smooth_closed(points: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing of a closed curve along its index (``sigma`` in points)."""
    if sigma <= 0:
        return points.copy()
    radius = int(np.ceil(3 * sigma))
    offsets = np.arange(-radius, radius + 1)
    weights = np.exp(-0.5 * (offsets / sigma) ** 2)
    weights /= weights.sum()
    out = np.zeros_like(points)
    for offset, weight in zip(offsets, weights, strict=True):
        out += weight * np.roll(points, -offset, axis=0)
    return out


def mirrored(points: np.ndarray) -> np.ndarray:
    """The mirror image (x flipped), still counter-clockwise."""
    flipped = points * np.array([-1.0, 1.0])
    return flipped[::-1].copy()


def shape_contour(mask: np.ndarray, n: int) -> np.ndarray:
    """``n`` equally spaced points of the mask's outer contour, counter-clockwise."""
    return resample(outer_contour(mask), n)

"""Detections for the tracker: blobs of the object mask whose outline is an edge in the frame.

``find_blobs`` takes the 8-connected regions of the object mask. ``with_edges`` keeps those whose
outline is an edge in the frame: the strongest grey-level gradient within ``REACH`` px of each
outline point (a mask's boundary is a pixel or two off the object's edge, inside or out), its
median over the outline at least ``EDGE_RATIO`` times the same statistic over the background
ring ``RING`` px further out. An object's outline is an edge against what is behind it; a
ghost (where an object stood while the background was learnt, now empty road: the segmenter's
mask holds it, the frame does not), a patch of changed light or of noise shows there only the
texture of its own surroundings, ratio about 1. Measured against its own surroundings, the
test holds on plain asphalt and on textured paving alike.

``dark_objects`` adds what the segmenter took for shadow: a region of the whole foreground
(object and shadow labels) with no object blob in it or within half its own size beside it. A
cast shadow is attached to what casts it; a shadow region with no caster at hand is an object
dark enough to pass for shadow (a black car on asphalt). Its box is the region's (its own shadow
included: at a high sun a few pixels).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

EDGE_RATIO = 1.5  # an outline's gradient over its surroundings', at least
REACH = 2  # px: the edge is looked for this far either side of a mask's outline
RING = 3  # px: the surroundings are a ring this wide beyond 2 x REACH outside the outline
_K3 = np.ones((3, 3), np.uint8)


@dataclass(slots=True)
class Blob:
    box: np.ndarray  # cx, cy, w, h (px)
    mask: np.ndarray  # bool, the blob's box crop
    area: int

    @property
    def corner(self) -> tuple[int, int]:
        """Top-left pixel (x, y) of the mask crop."""
        return round(self.box[0] - self.mask.shape[1] / 2), round(self.box[1] - self.mask.shape[0] / 2)


def overlap(a: np.ndarray, b: np.ndarray) -> float:
    """Area (px^2) common to boxes ``a`` and ``b`` (cx, cy, w, h px)."""
    w = min(a[0] + a[2] / 2, b[0] + b[2] / 2) - max(a[0] - a[2] / 2, b[0] - b[2] / 2)
    h = min(a[1] + a[3] / 2, b[1] + b[3] / 2) - max(a[1] - a[3] / 2, b[1] - b[3] / 2)
    return max(w, 0.0) * max(h, 0.0)


def find_blobs(foreground: np.ndarray, min_px: int) -> list[Blob]:
    """One blob per 8-connected region of ``foreground`` of at least ``min_px`` px."""
    import cv2

    count, labels, stats, _ = cv2.connectedComponentsWithStats(foreground.astype(np.uint8), connectivity=8)
    blobs = []
    for index in range(1, count):
        x, y, w, h, area = (int(v) for v in stats[index])
        if area >= min_px:
            blobs.append(Blob(np.array([x + w / 2, y + h / 2, w, h], float),
                              labels[y:y + h, x:x + w] == index, area))
    return blobs


def dark_objects(objects: np.ndarray, shadow: np.ndarray, blobs: list[Blob], min_px: int) -> list[Blob]:
    """Regions of ``objects | shadow`` of >= ``min_px`` px with none of ``blobs`` (the object
    mask's) in them or within half their size beside them."""
    owner = np.zeros(objects.shape, bool)
    for blob in blobs:
        x0, y0 = blob.corner
        owner[y0:y0 + blob.mask.shape[0], x0:x0 + blob.mask.shape[1]] |= blob.mask
    dark = []
    for region in find_blobs(objects | shadow, min_px):
        x, y = region.corner
        h, w = region.mask.shape
        gx, gy = max(w // 2, 1), max(h // 2, 1)
        if not owner[max(y - gy, 0):y + h + gy, max(x - gx, 0):x + w + gx].any():
            dark.append(region)
    return dark


def gradient(grey: np.ndarray) -> np.ndarray:
    """Per px, the largest grey-level gradient magnitude within ``REACH`` px (float32), after a
    light smoothing."""
    import cv2

    smooth = cv2.GaussianBlur(grey.astype(np.float32), (3, 3), 0.8)
    magnitude = cv2.magnitude(cv2.Sobel(smooth, cv2.CV_32F, 1, 0), cv2.Sobel(smooth, cv2.CV_32F, 0, 1))
    return cv2.dilate(magnitude, np.ones((2 * REACH + 1, 2 * REACH + 1), np.uint8))


def edge_ratio(blob: Blob, grad: np.ndarray, foreground: np.ndarray) -> float:
    """``grad`` (from ``gradient``) on ``blob``'s outline over ``grad`` on the background ring
    beyond the outline's reach (medians; the frame's median where the ring is all foreground);
    0 without an outline."""
    import cv2

    h, w = grad.shape
    pad = 2 * REACH + RING
    x0, y0 = blob.corner
    crop = np.pad(blob.mask.astype(np.uint8), pad)
    ys, xs = np.mgrid[y0 - pad:y0 - pad + crop.shape[0], x0 - pad:x0 - pad + crop.shape[1]]
    inside = (ys >= 0) & (ys < h) & (xs >= 0) & (xs < w)
    ys, xs = np.clip(ys, 0, h - 1), np.clip(xs, 0, w - 1)
    outline = (cv2.morphologyEx(crop, cv2.MORPH_GRADIENT, _K3) > 0) & inside
    near = cv2.dilate(crop, np.ones((4 * REACH + 1, 4 * REACH + 1), np.uint8)) > 0
    ring = (cv2.dilate(crop, np.ones((2 * pad + 1, 2 * pad + 1), np.uint8)) > 0) & ~near & inside
    ring &= ~foreground[ys, xs]
    if not outline.any():
        return 0.0
    around = float(np.median(grad[ys[ring], xs[ring]])) if ring.any() else float(np.median(grad))
    return float(np.median(grad[ys[outline], xs[outline]])) / max(around, 1e-3)


def with_edges(blobs: list[Blob], grad: np.ndarray, foreground: np.ndarray,
               ratio: float = EDGE_RATIO) -> list[Blob]:
    """The blobs whose ``edge_ratio`` is at least ``ratio`` (``grad`` from ``gradient``)."""
    return [blob for blob in blobs if edge_ratio(blob, grad, foreground) >= ratio]

"""Double-threshold start (paper 05, section 3): dark seeds grown into a darker-than-iris region
by hysteresis; each connected region is a pupil candidate with an ellipse from its moments."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from appliance.estimators.eye.ellipse import Ellipse
from appliance.estimators.eye.image import grey_stats, uint8_median


@dataclass(frozen=True, slots=True)
class Blob:
    ellipse: Ellipse
    area_px: float
    darkness: float  # median surround minus median inside (grey levels)
    score: float


@dataclass(frozen=True, slots=True)
class BlobSettings:
    """Grow levels as fractions of the span from the darkest pixels to the median; each level
    seeds at half its own fraction. Several levels give nested candidates (pupil, pupil + iris)."""

    weak_levels: tuple[float, ...] = (0.12, 0.2, 0.3, 0.45)
    min_radius_frac: float = 0.025  # of the short image side
    max_radius_frac: float = 0.35


def find_blobs(grey: np.ndarray, valid: np.ndarray, settings: BlobSettings = BlobSettings(),
               limit: int = 6) -> list[Blob]:
    """Pupil candidates over all threshold pairs, best first, near-duplicates merged."""
    h, w = grey.shape
    short = min(h, w)
    smooth = cv2.GaussianBlur(grey, (0, 0), max(1.0, short / 100.0))
    stats = grey_stats(smooth, valid)
    dark, median = stats.dark, stats.median
    span = max(median - dark, 4.0)
    r_min, r_max = settings.min_radius_frac * short, settings.max_radius_frac * short
    blobs: list[Blob] = []
    for weak in settings.weak_levels:
        for blob in _threshold_pair(smooth, valid, dark + 0.5 * weak * span, dark + weak * span,
                                    median, r_min, r_max):
            if not any(_same(blob, other) for other in blobs):
                blobs.append(blob)
    blobs.sort(key=lambda b: -b.score)
    return blobs[:limit]


def _same(one: Blob, other: Blob) -> bool:
    e, f = one.ellipse, other.ellipse
    close = math.hypot(e.cx - f.cx, e.cy - f.cy) < 0.25 * max(e.radius, f.radius)
    return close and abs(e.radius - f.radius) < 0.15 * max(e.radius, f.radius)


def _threshold_pair(smooth: np.ndarray, valid: np.ndarray, strong_level: float, weak_level: float,
                    median: float, r_min: float, r_max: float) -> list[Blob]:
    weak = ((smooth <= weak_level) & valid).astype(np.uint8)
    strong = (smooth <= strong_level) & valid
    opened = cv2.morphologyEx(weak, cv2.MORPH_OPEN,
                              cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3)))
    _, labels, stats, _ = cv2.connectedComponentsWithStats(opened, connectivity=8)
    seeded = np.unique(labels[strong & (opened > 0)])
    found = []
    for label in seeded:
        if label == 0 or stats[label, cv2.CC_STAT_AREA] < max(6, math.pi * r_min**2 * 0.5):
            continue
        x, y, w, h = stats[label, :4]
        box = (slice(y, y + h), slice(x, x + w))  # the region's bounding box: per-label work stays small
        blob = _describe(labels[box] == label, smooth[box], median, r_min, r_max, min(smooth.shape))
        if blob is not None:
            found.append(Blob(blob.ellipse.shifted(float(x), float(y)), blob.area_px, blob.darkness,
                              blob.score))
    return found


def _describe(mask: np.ndarray, smooth: np.ndarray, median: float, r_min: float,
              r_max: float, short: int) -> Blob | None:
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    contour = max(contours, key=cv2.contourArea)
    area = float(mask.sum())
    if len(contour) < 5:
        return None
    hull = cv2.convexHull(contour)
    hull_area = max(cv2.contourArea(hull), 1.0)
    if len(hull) >= 5:
        ellipse = Ellipse.from_cv(cv2.fitEllipse(hull))
    else:
        m = cv2.moments(mask.astype(np.uint8), binaryImage=True)
        r = math.sqrt(area / math.pi)
        ellipse = Ellipse(m["m10"] / m["m00"], m["m01"] / m["m00"], r, r, 0.0)
    radius = ellipse.radius
    if not (r_min <= radius <= r_max) or not np.isfinite(ellipse.vector()).all():
        return None
    solidity = area / hull_area
    elong = min(ellipse.a, ellipse.b) / max(ellipse.a, ellipse.b, 1e-6)
    darkness = median - uint8_median(smooth[mask])
    size = math.exp(-0.5 * (math.log(radius / (0.1 * short)) / 0.8) ** 2)
    score = darkness * solidity**2 * elong * size
    return Blob(ellipse, area, darkness, score)

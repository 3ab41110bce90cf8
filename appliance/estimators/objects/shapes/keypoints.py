"""Paper 12's attributed keypoints on a silhouette, their matching, and exemplar voting.

The silhouette is brought to a fixed size (its area's square root ``SIZE`` px) so the rings
cover the same share of every shape. Keypoints are the contour's corners: the strongest local
extrema of curvature. Each keypoint is described as in the paper's section 4: five rings of
radius 3i (i = 1..5) times ``RING_PX``/3 px with 6, 12, 18, 24 and 30 sample points; every pixel
of the disc belongs to its nearest sample point, and the segment's strongest gradient is coded
by its magnitude and by the angle between its orientation and the direction of the segment from
the keypoint, 16 levels each (90 bytes). Sample points start at the keypoint's outward normal,
so the code is rotation invariant up to a sample; two codes are compared with the paper's
gradient sample difference, the best of three rotations per sample, the rings weighted inversely
to their number of samples, and turned into a score in [0, 1] (1 identical). A mirrored shape is
met by its mirrored keypoints, stored beside. A shape's distance to another is one minus the
mean over its keypoints of the best score among the other's (symmetrised); classification votes
by score for the labels of the exemplars' matched keypoints (section 5).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from appliance.estimators.objects.shapes.contour import outer_contour, resample, smooth_closed

SIZE = 64.0  # px: square root of the normalised silhouette's area
RING_PX = 4.5  # radius step of the rings (paper: 3 px at its image scale)
RINGS = (6, 12, 18, 24, 30)
LEVELS = 16
MAX_KEYPOINTS = 10
ACCEPT = 0.5  # a keypoint match below this score casts no vote


@dataclass(frozen=True)
class Keypoints:
    """Codes (k, 90, 2) uint8 (magnitude level, angle level) of a shape and of its mirror image."""

    codes: np.ndarray
    mirror: np.ndarray


def _normalised(mask: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    crop = mask[ys.min() : ys.max() + 1, xs.min() : xs.max() + 1].astype(np.uint8) * 255
    scale = SIZE / np.sqrt(max(len(ys), 1))
    size = (max(round(crop.shape[1] * scale), 1), max(round(crop.shape[0] * scale), 1))
    small = cv2.resize(crop, size, interpolation=cv2.INTER_AREA)
    pad = int(RING_PX * (len(RINGS) + 1)) + 2
    return cv2.copyMakeBorder(small, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=0)


def _corners(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corner positions (k, 2) and their outward normal angles (k,) on the silhouette's contour."""
    points = smooth_closed(resample(outer_contour(image > 127), 128), 2.0)
    d1 = (np.roll(points, -1, axis=0) - np.roll(points, 1, axis=0)) / 2
    d2 = np.roll(points, -1, axis=0) - 2 * points + np.roll(points, 1, axis=0)
    curvature = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.maximum(np.hypot(*d1.T) ** 3, 1e-9)
    strength = np.abs(curvature)
    peaks = np.nonzero((strength >= np.roll(strength, 1)) & (strength > np.roll(strength, -1)))[0]
    peaks = peaks[np.argsort(-strength[peaks])][:MAX_KEYPOINTS]
    normal_angle = np.arctan2(d1[peaks, 0], -d1[peaks, 1])  # counter-clockwise, y down: outward
    return points[peaks], normal_angle


def _sample_layout() -> tuple[np.ndarray, np.ndarray]:
    """Sample points' radius and angle (radians, first sample of each ring at angle 0)."""
    radius = np.concatenate([np.full(s, RING_PX * (r + 1)) for r, s in enumerate(RINGS)])
    angle = np.concatenate([np.arange(s) * 2 * np.pi / s for s in RINGS])
    return radius, angle


TURNS = 180  # keypoint orientations are taken to 2 degrees, so the disc segments are cached


def _disc() -> tuple[np.ndarray, np.ndarray]:
    reach = int(np.ceil(RING_PX * (len(RINGS) + 0.5)))
    oy, ox = np.mgrid[-reach : reach + 1, -reach : reach + 1]
    inside = np.hypot(ox, oy) <= reach
    return ox[inside], oy[inside]


@functools.cache
def _segments(turn_index: int) -> np.ndarray:
    """Each disc pixel's nearest sample point with the first samples turned by turn_index."""
    radius, angle = _sample_layout()
    ox, oy = _disc()
    turn = turn_index * 2 * np.pi / TURNS
    sx = radius * np.cos(angle + turn)
    sy = radius * np.sin(angle + turn)
    return np.argmin((ox[:, None] - sx[None]) ** 2 + (oy[:, None] - sy[None]) ** 2, axis=1)


def _codes(image: np.ndarray) -> np.ndarray:
    smooth = cv2.GaussianBlur(image.astype(np.float32) / 255.0, (0, 0), 1.0)
    gx = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3)
    magnitude = np.hypot(gx, gy)
    top = float(magnitude.max()) or 1.0
    positions, normals = _corners(image)
    radius, angle = _sample_layout()
    ox, oy = _disc()
    codes = np.zeros((len(positions), len(radius), 2), dtype=np.uint8)
    for k, ((x, y), normal) in enumerate(zip(positions, normals, strict=True)):
        turn_index = int(np.round(normal / (2 * np.pi) * TURNS)) % TURNS
        normal = turn_index * 2 * np.pi / TURNS
        nearest = _segments(turn_index)
        px = np.clip(np.round(x + ox).astype(int), 0, image.shape[1] - 1)
        py = np.clip(np.round(y + oy).astype(int), 0, image.shape[0] - 1)
        mags = magnitude[py, px]
        order = np.lexsort((mags, nearest))  # by segment, strongest last
        last = np.nonzero(np.diff(np.append(nearest[order], len(radius))) != 0)[0]
        best = order[last]
        segment = nearest[best]
        level = np.minimum((mags[best] / top * LEVELS).astype(int), LEVELS - 1)
        relative = np.arctan2(gy[py[best], px[best]], gx[py[best], px[best]]) - (angle[segment] + normal)
        turn = np.floor((relative % (2 * np.pi)) / (2 * np.pi) * LEVELS).astype(int) % LEVELS
        codes[k, segment, 0] = level
        codes[k, segment, 1] = turn
    return codes


def describe(mask: np.ndarray) -> Keypoints:
    image = _normalised(mask)
    return Keypoints(_codes(image), _codes(np.ascontiguousarray(image[:, ::-1])))


RING_START = np.cumsum((0, *RINGS))[:-1].astype(np.int64)
RING_SIZE = np.array(RINGS, dtype=np.int64)


def _difference_table() -> np.ndarray:
    """The paper's gradient sample difference by magnitude step and orientation step."""
    table = np.ones((LEVELS, LEVELS // 2 + 1))
    for m in range(LEVELS):
        for v in range(LEVELS // 2 + 1):
            dm = m / 16.0
            if v < 2 and dm < 0.5:
                table[m, v] = dm * (v + 1)
    return table


DIFFERENCE = _difference_table()


@njit(cache=True)
def _score(q: np.ndarray, d: np.ndarray, start: np.ndarray, size: np.ndarray, table: np.ndarray) -> float:
    total = 0.0
    weight = 0.0
    half = np.int64(table.shape[1] - 1)
    for r in range(len(size)):
        ring = 0.0
        n = size[r]
        for s in range(n):
            qi = start[r] + s
            best = 1.0
            for shift in range(-1, 2):
                t = start[r] + (s + shift + n) % n
                dv = np.int64(abs(np.int64(q[qi, 1]) - np.int64(d[t, 1])))
                if dv > half:
                    dv = 2 * half - dv
                diff = table[abs(np.int64(q[qi, 0]) - np.int64(d[t, 0])), dv]
                if diff < best:
                    best = diff
            ring += best
        total += ring / n * (1.0 / n)
        weight += 1.0 / n
    return 1.0 - total / weight


@njit(cache=True)
def _score_matrix(
    a: np.ndarray, b: np.ndarray, start: np.ndarray, size: np.ndarray, table: np.ndarray
) -> np.ndarray:
    out = np.zeros((a.shape[0], b.shape[0]))
    for i in range(a.shape[0]):
        for j in range(b.shape[0]):
            out[i, j] = _score(a[i], b[j], start, size, table)
    return out


def score_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Scores (len(a), len(b)) in [0, 1] of every pair of keypoint codes."""
    return _score_matrix(a, b, RING_START, RING_SIZE, DIFFERENCE)


def _pair(a: np.ndarray, b: np.ndarray) -> float:
    if len(a) == 0 or len(b) == 0:
        return 0.0
    scores = score_matrix(a, b)
    return 0.5 * (scores.max(axis=1).mean() + scores.max(axis=0).mean())


def distance(a: Keypoints, b: Keypoints) -> float:
    """One minus the mean best keypoint score (both ways), the better of direct and mirrored."""
    return 1.0 - max(_pair(a.codes, b.codes), _pair(a.codes, b.mirror))


def votes(query: Keypoints, exemplars: list[tuple[str, Keypoints]]) -> dict[str, float]:
    """Paper 12's vote: each query keypoint's accepted matches add their scores to the labels."""
    tally: dict[str, float] = {}
    for label, exemplar in exemplars:
        for codes in (exemplar.codes, exemplar.mirror):
            if len(query.codes) == 0 or len(codes) == 0:
                continue
            scores = score_matrix(query.codes, codes)
            accepted = scores[scores >= ACCEPT]
            tally[label] = tally.get(label, 0.0) + float(accepted.sum()) / 2.0
    return tally

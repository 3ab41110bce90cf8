"""Height functions of a closed contour and their matching by dynamic programming.

Each of the ``n`` contour points sees every other point at a signed height above its own
tangent line (the contour smoothed first, so pixel noise does not turn the tangent); the
heights in contour order, divided by the shape's mean distance to its centroid, are that point's
descriptor. The descriptor is invariant to translation, rotation and scale by construction;
mirror images are met by also matching the mirrored contour; articulation and small occlusions
by an order-preserving alignment of the two point sequences that may skip points at a fixed
cost. Two shapes' distance is the alignment's mean cost per point (dimensionless).

Compared with the field's inner-distance shape context the descriptor needs no shortest paths
inside the shape, so one comparison is a few hundred microseconds (``fieldsense bench shapes``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from appliance.estimators.objects.shapes.contour import mirrored, smooth_closed


@dataclass(frozen=True)
class HeightSettings:
    """points: contour samples; smooth: Gaussian sigma of the contour (points) before the
    tangents; group: heights averaged in runs of this many (descriptor length (points-1)/group);
    local: weight of a height falls as exp(-d / local), d the cyclic distance along the contour
    as a share of its length (0: all weighted alike); skip: cost of leaving a point unmatched,
    in units of the mean matched cost of a shape with itself shifted by one point (scale free);
    shifts: cyclic start alignments tried by the full alignment (the best by the diagonal)."""

    points: int = 100
    smooth: float = 1.0
    group: int = 2
    local: float = 0.0
    skip: float = 0.3
    shifts: int = 6


@dataclass(frozen=True)
class HeightDescriptor:
    """A shape's descriptor and its mirror image's: (points, dims) float32 each."""

    heights: np.ndarray
    mirror: np.ndarray


def heights(contour: np.ndarray, settings: HeightSettings) -> np.ndarray:
    """(n, dims) float32 height descriptor of a counter-clockwise contour of ``settings.points``."""
    points = smooth_closed(contour, settings.smooth)
    n = len(points)
    tangent = np.roll(points, -1, axis=0) - np.roll(points, 1, axis=0)
    tangent /= np.maximum(np.hypot(*tangent.T), 1e-12)[:, None]
    normal = np.stack([tangent[:, 1], -tangent[:, 0]], axis=1)
    scale = float(np.mean(np.hypot(*(points - points.mean(axis=0)).T)))
    index = (np.arange(n)[:, None] + np.arange(1, n)[None, :]) % n  # point i sees i+1 ... i+n-1
    offsets = points[index] - points[:, None, :]
    values = np.einsum("ikd,id->ik", offsets, normal) / max(scale, 1e-9)
    dims = (n - 1) // settings.group
    grouped = values[:, : dims * settings.group].reshape(n, dims, settings.group).mean(axis=2)
    return grouped.astype(np.float32)


def weights(settings: HeightSettings) -> np.ndarray:
    """Per-dimension weights of the L1 cost, summing to 1."""
    n, group = settings.points, settings.group
    dims = (n - 1) // group
    centre = (np.arange(dims) * group + (group + 1) / 2.0) / n  # share of the contour ahead
    cyclic = np.minimum(centre, 1.0 - centre)
    w = np.ones(dims) if settings.local <= 0 else np.exp(-cyclic / settings.local)
    return (w / w.sum()).astype(np.float32)


def describe(contour: np.ndarray, settings: HeightSettings) -> HeightDescriptor:
    return HeightDescriptor(heights(contour, settings), heights(mirrored(contour), settings))


@njit(cache=True, fastmath=True)
def _cost(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    n, m, d = a.shape[0], b.shape[0], a.shape[1]
    out = np.empty((n, m), dtype=np.float32)
    for i in range(n):
        for j in range(m):
            total = np.float32(0.0)
            for k in range(d):
                total += w[k] * abs(a[i, k] - b[j, k])
            out[i, j] = total
    return out


@njit(cache=True, fastmath=True)
def _align(cost: np.ndarray, shift: int, skip: float) -> float:
    """Order-preserving alignment of a's points 0..n-1 with b's shift..shift+m-1 (cyclic)."""
    n, m = cost.shape
    previous = np.empty(m + 1, dtype=np.float32)
    current = np.empty(m + 1, dtype=np.float32)
    for j in range(m + 1):
        previous[j] = j * skip
    for i in range(1, n + 1):
        current[0] = i * skip
        for j in range(1, m + 1):
            best = previous[j - 1] + cost[i - 1, (j - 1 + shift) % m]
            up = previous[j] + skip
            left = current[j - 1] + skip
            if up < best:
                best = up
            if left < best:
                best = left
            current[j] = best
        previous, current = current, previous
    return previous[m] / n


@njit(cache=True, fastmath=True)
def _best_alignment(cost: np.ndarray, skip: float, shifts: int) -> float:
    n, m = cost.shape
    diagonal = np.zeros(m, dtype=np.float32)
    for s in range(m):
        total = np.float32(0.0)
        for i in range(n):
            total += cost[i, (i * m // n + s) % m]
        diagonal[s] = total
    order = np.argsort(diagonal)
    best = np.inf
    for r in range(min(shifts, m)):
        value = _align(cost, order[r], skip)
        if value < best:
            best = value
    return best


@njit(cache=True, fastmath=True)
def _distance(
    a: np.ndarray, b: np.ndarray, b_mirror: np.ndarray, w: np.ndarray, skip: float, shifts: int
) -> float:
    direct = _best_alignment(_cost(a, b, w), skip, shifts)
    flipped = _best_alignment(_cost(a, b_mirror, w), skip, shifts)
    return min(direct, flipped)


@njit(cache=True, fastmath=True)
def _distances(
    a: np.ndarray, b: np.ndarray, b_mirror: np.ndarray, w: np.ndarray, skips: np.ndarray, shifts: int
) -> np.ndarray:
    direct, flipped = _cost(a, b, w), _cost(a, b_mirror, w)
    out = np.empty(len(skips))
    for k in range(len(skips)):
        out[k] = min(_best_alignment(direct, skips[k], shifts), _best_alignment(flipped, skips[k], shifts))
    return out


class HeightMatcher:
    """Distances between height descriptors under one set of settings."""

    def __init__(self, settings: HeightSettings | None = None) -> None:
        self.settings = settings or HeightSettings()
        self.w = weights(self.settings)

    def describe(self, contour: np.ndarray) -> HeightDescriptor:
        return describe(contour, self.settings)

    def distance(self, a: HeightDescriptor, b: HeightDescriptor) -> float:
        return float(
            _distance(a.heights, b.heights, b.mirror, self.w, self.settings.skip, self.settings.shifts)
        )

    def distances_by_skip(self, a: HeightDescriptor, b: HeightDescriptor, skips: np.ndarray) -> np.ndarray:
        """The distance at each of several skip costs (the costs computed once)."""
        return _distances(a.heights, b.heights, b.mirror, self.w, skips, self.settings.shifts)

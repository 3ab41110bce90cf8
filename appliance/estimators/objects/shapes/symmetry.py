"""Paper 15's symmetry-set string of a closed contour, and the matching of two strings.

A circle tangent to the contour at points i and j has its centre on the symmetry set; the pair
(i, j) is on the pre-symmetry set where ``(p_i - p_j) . (N_i +- N_j)`` crosses zero (eq. 1, the
sign for circles touching from the same or from opposite sides). Each connected branch of that
set in the (i, j) square that reaches the diagonal links two curvature extrema of the contour
(its end points) and is a chord of the shape's circle diagram, weighted by its number of points
over all branches' (the weights sum to 1). The string lists the end points in contour order, each
with its chord's weight. Two strings are matched as the paper's section 4: the order-preserving
pairing of end points over every cyclic start (and the mirrored order) that maximises the inner
product of the paired weights, end points left unpaired where a chord vanished; the distance is
one minus that product over the strings' norms (0 for a shape and itself). As the paper's
string keeps "the coordinate to which it relates", each end point also carries its chord's span
(the share of the contour to its partner), and a pairing counts as far as the spans agree.

Simplified against the paper: a pairing of end points does not force their chord partners to be
paired too (chords are kept whole only through the weights), and branches are found on the
sampled square without the special points of the symmetry set.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from appliance.estimators.objects.shapes.contour import smooth_closed

POINTS = 100  # contour samples of the (i, j) square
SMOOTH = 2.0  # Gaussian sigma of the contour (points): pixel steps make false curvature extrema
NEAR = 3  # a branch point within this many samples of the diagonal is an end point
SPAN_SCALE = 0.1  # chords whose spans differ by a tenth of the contour pair at 1/e of their product


@dataclass(frozen=True)
class SymmetryString:
    """End points (contour sample index, sorted) and their chords' weights; the partner of
    each end point (index into the arrays, -1 for a branch that met the diagonal once)."""

    positions: np.ndarray
    weights: np.ndarray
    partners: np.ndarray


def _normals(points: np.ndarray) -> np.ndarray:
    tangent = np.roll(points, -1, axis=0) - np.roll(points, 1, axis=0)
    tangent /= np.maximum(np.hypot(*tangent.T), 1e-12)[:, None]
    return np.stack([tangent[:, 1], -tangent[:, 0]], axis=1)


def pre_symmetry_set(contour: np.ndarray) -> np.ndarray:
    """(n, n) bool: pairs (i, j), i < j, on the pre-symmetry set (either sign of eq. 1)."""
    points = smooth_closed(contour, SMOOTH)
    normals = _normals(points)
    n = len(points)
    diff = points[:, None, :] - points[None, :, :]
    found = np.zeros((n, n), dtype=bool)
    for sign in (1.0, -1.0):
        value = np.einsum("ijd,ijd->ij", diff, normals[:, None, :] + sign * normals[None, :, :])
        crossing = np.signbit(value[:, :-1]) != np.signbit(value[:, 1:])
        found[:, :-1] |= crossing
    gap = np.abs(np.arange(n)[:, None] - np.arange(n)[None, :])
    cyclic = np.minimum(gap, n - gap)
    return found & (cyclic >= 2) & (np.arange(n)[:, None] < np.arange(n)[None, :])


def symmetry_string(contour: np.ndarray) -> SymmetryString:
    """The string of a counter-clockwise contour (any number of points; resampled inside)."""
    from appliance.estimators.objects.shapes.contour import resample

    points = resample(contour, POINTS)
    found = pre_symmetry_set(points).astype(np.uint8)
    count, labels = cv2.connectedComponents(found, connectivity=8)
    n = POINTS
    ends: list[tuple[float, int]] = []  # (position, chord)
    lengths: list[int] = []
    for label in range(1, count):
        rows, cols = np.nonzero(labels == label)
        gap = cols - rows
        near = np.minimum(gap, n - gap) <= NEAR
        if not near.any():
            continue
        chord = len(lengths)
        lengths.append(len(rows))
        at = np.where(gap[near] <= n // 2, rows[near], cols[near]).astype(float)
        order = np.sort(at)
        split = np.argmax(np.diff(order)) + 1 if len(order) > 1 else 0
        if len(order) > 1 and order[split] - order[split - 1] > NEAR:
            ends += [(float(order[:split].mean()), chord), (float(order[split:].mean()), chord)]
        else:
            ends.append((float(order.mean()), chord))
    if not ends:
        return SymmetryString(np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64))
    total = float(sum(lengths))
    ends.sort()
    positions = np.array([p for p, _ in ends])
    chords = np.array([c for _, c in ends])
    weights = np.array([lengths[c] / total for c in chords])
    partners = np.array(
        [
            next((k for k in range(len(chords)) if k != e and chords[k] == chords[e]), -1)
            for e in range(len(chords))
        ]
    )
    return SymmetryString(positions, weights, partners)


@njit(cache=True)
def _best_pairing(a: np.ndarray, a_span: np.ndarray, b: np.ndarray, b_span: np.ndarray) -> float:
    """Max over cyclic starts of b of the order-preserving pairing sum(a_i b_j similar(span))."""
    n, m = len(a), len(b)
    best = 0.0
    table = np.zeros((n + 1, m + 1))
    for shift in range(m):
        for i in range(1, n + 1):
            for j in range(1, m + 1):
                k = (j - 1 + shift) % m
                alike = np.exp(-abs(a_span[i - 1] - b_span[k]) / SPAN_SCALE)
                pair = table[i - 1, j - 1] + a[i - 1] * b[k] * alike
                skip = max(table[i - 1, j], table[i, j - 1])
                table[i, j] = max(pair, skip)
        if table[n, m] > best:
            best = table[n, m]
    return best


def spans(string: SymmetryString) -> np.ndarray:
    """Each end point's chord span: the shorter way round to its partner, as a share of the
    contour (0 for a branch that met the diagonal once)."""
    out = np.zeros(len(string.positions))
    paired = string.partners >= 0
    gap = np.abs(string.positions[paired] - string.positions[string.partners[paired]]) / POINTS
    out[paired] = np.minimum(gap, 1.0 - gap)
    return out


def string_distance(a: SymmetryString, b: SymmetryString) -> float:
    """1 - the best normalised inner product of the paired weights (0 same, 1 nothing shared);
    a pair of end points counts as far as their chords span alike shares of the contour."""
    if len(a.weights) == 0 or len(b.weights) == 0:
        return 0.0 if len(a.weights) == len(b.weights) else 1.0
    norm = float(np.linalg.norm(a.weights) * np.linalg.norm(b.weights))
    a_span, b_span = spans(a), spans(b)
    best = max(_best_pairing(a.weights, a_span, b.weights, b_span),
               _best_pairing(a.weights, a_span, b.weights[::-1].copy(), b_span[::-1].copy()))
    return 1.0 - best / norm

"""Benchmark-only peers of the silhouette descriptors, written plainly here: Hu's seven moment
invariants (OpenCV's moments, compared on their signed logarithms as cv2.matchShapes' I2), and
Belongie, Malik and Puzicha's shape context (100 contour points, 5 log-radius bins from 1/8 to 2
of the mean point distance by 12 angle bins, chi-square costs, one Hungarian assignment by SciPy,
distance = mean matched cost; no thin-plate iterations, absolute angles as the original)."""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit
from scipy.optimize import linear_sum_assignment

from appliance.estimators.objects.shapes.contour import shape_contour

SC_POINTS, SC_RADII, SC_ANGLES = 100, 5, 12


def hu_descriptor(mask: np.ndarray) -> np.ndarray:
    hu = cv2.HuMoments(cv2.moments(mask.astype(np.uint8), binaryImage=True)).ravel()
    return -np.sign(hu) * np.log10(np.maximum(np.abs(hu), 1e-30))


def hu_distance(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).sum())


def shape_context(mask: np.ndarray) -> np.ndarray:
    """(100, 60) normalised log-polar histograms of the other contour points."""
    points = shape_contour(mask, SC_POINTS)
    diff = points[None, :, :] - points[:, None, :]
    radius = np.hypot(diff[..., 0], diff[..., 1])
    radius /= radius[radius > 0].mean()
    angle = np.arctan2(diff[..., 1], diff[..., 0]) % (2 * np.pi)
    edges = np.logspace(np.log10(0.125), np.log10(2.0), SC_RADII + 1)
    r_bin = np.searchsorted(edges, radius) - 1
    a_bin = np.minimum((angle / (2 * np.pi) * SC_ANGLES).astype(int), SC_ANGLES - 1)
    valid = (r_bin >= 0) & (r_bin < SC_RADII) & ~np.eye(SC_POINTS, dtype=bool)
    hist = np.zeros((SC_POINTS, SC_RADII * SC_ANGLES))
    rows = np.nonzero(valid)[0]
    np.add.at(hist, (rows, r_bin[valid] * SC_ANGLES + a_bin[valid]), 1.0)
    return hist / np.maximum(hist.sum(axis=1, keepdims=True), 1.0)


@njit(cache=True, fastmath=True)
def _chi2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty((a.shape[0], b.shape[0]))
    for i in range(a.shape[0]):
        for j in range(b.shape[0]):
            total = 0.0
            for k in range(a.shape[1]):
                s = a[i, k] + b[j, k]
                if s > 0:
                    d = a[i, k] - b[j, k]
                    total += d * d / s
            out[i, j] = 0.5 * total
    return out


def shape_context_distance(a: np.ndarray, b: np.ndarray) -> float:
    cost = _chi2(a, b)
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].mean())

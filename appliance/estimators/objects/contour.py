"""Contour likelihoods of paper 06 and the pose refinement that uses them.

A track's contour is ``POINTS`` sample points on its last clean silhouette with their outward
unit normals, relative to its box centre in units of its box size (so the contour follows the
box's scale). Grey levels are sampled on each point's normal (the observation line) every
``DV`` px, ``reach`` px either side. Grey-level differences (gld) off a boundary are Laplacian
with scale ``lambda`` (estimated from the lines themselves: median |gld| / ln 2); across a
boundary they are uniform over ``Q`` grey levels; their ratio is the edge likelihood ratio.
Deformations (model contour vs the object's boundary) are Gaussian with ``sigma`` px:

- ``blur`` (BObs): the line is blurred with that Gaussian first, then turned into a ratio;
- ``marginal`` (MLR): the line is turned into ratios first, then integrated over deformations.

``refine`` moves the contour by EM as the paper suggests for the marginalised model: each line's
posterior over where the boundary crosses it gives an expected normal displacement, and the
translation (and a scale) that best explains them in least squares is applied; a few rounds.
The same step is used with the blurred model (the posterior taken from its blurred ratios).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

POINTS = 24
DV = 1.0  # px between grey-level samples on an observation line
Q = 256.0  # grey levels
LN2 = math.log(2.0)
Likelihood = Literal["blur", "marginal"]


@dataclass(frozen=True, slots=True)
class Contour:
    """Sample points (N x 2, box units about the centre) and outward unit normals (N x 2)."""

    points: np.ndarray
    normals: np.ndarray

    def placed(self, cx: float, cy: float, w: float, h: float) -> tuple[np.ndarray, np.ndarray]:
        """Image points (px) and unit normals of the contour on a box centred at cx, cy."""
        pts = self.points * (w, h) + (cx, cy)
        nrm = self.normals / (max(w, 1.0), max(h, 1.0))
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-9)
        return pts, nrm


def contour_of(mask: np.ndarray) -> Contour | None:
    """The outer contour of the largest region of a boolean ``mask`` (its box crop), resampled
    to ``POINTS`` points evenly spaced along it; None when it is too small."""
    import cv2

    found, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not found:
        return None
    outline = max(found, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)
    if len(outline) < 8:
        return None
    steps = np.linalg.norm(np.diff(outline, axis=0, append=outline[:1]), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    at = np.linspace(0.0, arc[-1], POINTS, endpoint=False)
    closed = np.vstack([outline, outline[:1]])
    pts = np.column_stack([np.interp(at, arc, closed[:, 0]), np.interp(at, arc, closed[:, 1])])
    tangent = np.roll(pts, -1, axis=0) - np.roll(pts, 1, axis=0)
    normals = np.column_stack([tangent[:, 1], -tangent[:, 0]])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-9)
    centre = pts.mean(axis=0)
    if np.mean(np.sum((pts - centre) * normals, axis=1)) < 0:  # make them point outwards
        normals = -normals
    ys, xs = np.nonzero(mask)
    box = np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], float)
    size = np.maximum(box[2:] - box[:2], 1.0)
    return Contour((pts + 0.5 - (box[:2] + box[2:]) / 2) / size, normals)


def sample_lines(grey: np.ndarray, pts: np.ndarray, nrm: np.ndarray, reach: int) -> np.ndarray:
    """Grey levels (N x 2 reach + 1) on each observation line, bilinear, edges clamped."""
    import cv2

    offsets = np.arange(-reach, reach + 1) * DV
    xs = (pts[:, 0:1] + nrm[:, 0:1] * offsets).astype(np.float32)
    ys = (pts[:, 1:2] + nrm[:, 1:2] * offsets).astype(np.float32)
    return cv2.remap(grey, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float64)


def _gaussian(sigma: float, reach: int) -> np.ndarray:
    s = np.arange(-reach, reach + 1) * DV
    k = np.exp(-0.5 * (s / sigma) ** 2)
    return k / k.sum()


def log_ratios(lines: np.ndarray) -> np.ndarray:
    """Log edge likelihood ratio log(p_E / p_L) between neighbouring samples (N x M-1):
    p_E uniform 1/Q, p_L Laplacian of scale lambda fitted to these gld's."""
    gld = np.abs(np.diff(lines, axis=1))
    lam = max(float(np.median(gld)) / LN2, 0.5)
    return math.log(2.0 * lam / Q) + gld / lam


def line_posteriors(lines: np.ndarray, sigma: float, model: Likelihood) -> tuple[np.ndarray, np.ndarray]:
    """Per line: the log likelihood ratio at the contour (N) and the posterior over where the
    boundary crosses the line (N x M-1, rows sum to 1, at offsets (j + 1/2) DV)."""
    m = lines.shape[1]
    reach = (m - 1) // 2
    mid = np.arange(m - 1) - reach + 0.5  # gld positions, DV units
    log_prior = -0.5 * (mid * DV / sigma) ** 2 - math.log(math.sqrt(2 * math.pi) * sigma / DV)
    if model == "blur":
        kernel = _gaussian(sigma, reach)
        padded = np.pad(lines, ((0, 0), (reach, reach)), mode="edge")
        blurred = np.stack([np.convolve(row, kernel, mode="valid") for row in padded])
        ratios = log_ratios(blurred)
        at_contour = 0.5 * (ratios[:, reach - 1] + ratios[:, reach])
        post = ratios + log_prior
    else:
        ratios = log_ratios(lines)
        post = ratios + log_prior
        top = post.max(axis=1, keepdims=True)
        at_contour = (top[:, 0] + np.log(np.exp(post - top).sum(axis=1)))
    post = np.exp(post - post.max(axis=1, keepdims=True))
    return at_contour, post / post.sum(axis=1, keepdims=True)


def score(grey: np.ndarray, contour: Contour, box: np.ndarray, sigma: float, model: Likelihood) -> float:
    """Log likelihood ratio of the contour on box (cx, cy, w, h): the sum over its lines."""
    pts, nrm = contour.placed(*box)
    reach = max(2, math.ceil(2 * sigma))
    at_contour, _ = line_posteriors(sample_lines(grey, pts, nrm, reach), sigma, model)
    return float(at_contour.sum())


def refine(grey: np.ndarray, contour: Contour, box: np.ndarray, sigma: float, model: Likelihood,
           rounds: int = 3, max_step: float | None = None) -> tuple[np.ndarray, float]:
    """EM pose refinement from ``box`` (cx, cy, w, h): translation and one scale, each round
    the least-squares fit to the lines' expected boundary displacements. Returns the box and
    its score (sum of log likelihood ratios)."""
    box = np.asarray(box, float).copy()
    reach = max(3, math.ceil(3 * sigma))
    limit = max_step if max_step is not None else 0.5 * max(box[2], box[3])
    start = box.copy()
    for _ in range(rounds):
        pts, nrm = contour.placed(*box)
        _, post = line_posteriors(sample_lines(grey, pts, nrm, reach), sigma, model)
        mid = (np.arange(post.shape[1]) - reach + 0.5) * DV
        shift = post @ mid  # expected normal displacement of each line (px)
        radial = np.sum((pts - box[:2]) * nrm, axis=1)  # d(normal position)/d(log scale)
        design = np.column_stack([nrm, radial])
        (dx, dy, dlog), *_ = np.linalg.lstsq(design, shift, rcond=None)
        dlog = float(np.clip(dlog, -0.1, 0.1))
        box[:2] += (dx, dy)
        box[2:] *= math.exp(dlog)
        box[:2] = start[:2] + np.clip(box[:2] - start[:2], -limit, limit)
    return box, score(grey, contour, box, sigma, model)


def observation_image(grey: np.ndarray, foreground: np.ndarray) -> np.ndarray:
    """The frame seen through the object mask: half the grey level plus 64 on foreground, 0
    elsewhere, so a mask's edge is always an edge (>= 64 levels), the grey edges inside a blob
    (where two objects meet) stay at half contrast and background texture pulls nothing; float32."""
    out = np.zeros(grey.shape, np.float32)
    out[foreground] = 64.0 + 0.5 * grey[foreground].astype(np.float32)
    return out

"""RANSAC around the point-to-line solver: minimal sets of three points (twelve constraints),
solved in batches, scored by reprojection error in both images at t+1, then the paper's solver
refined on the inliers (twice, re-selecting inliers in between). The refinement's threshold
follows the data: ``threshold_medians`` times the current inliers' median error, held within
[``min_threshold_px``, ``threshold_px``], so clean matches (simulated roads) drop 1-1.5 px
stragglers while noisy real pairs (KITTI) keep the full threshold.

With ``cells`` (a cell id per point: where it lies in the image and in depth), a hypothesis is
scored first by the number of cells its inliers occupy, then by their count: the static world
is spread over the picture, a vehicle alongside is not, however many corners it has.

With a ``prior`` (the constant-velocity prediction), hypotheses outside a motion gate around it
are not scored: a rig cannot change its step by more than ``gate_fraction`` of the predicted
step plus ``gate_m``, nor turn ``gate_deg`` more, in one frame. This keeps a lorry overtaken at
a walking pace from winning against a static world with fewer corners. When nothing inside the
gate has enough support, the caller solves again without a prior (ungated)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from appliance.estimators.egomotion import solver
from appliance.estimators.egomotion.rig import StereoRig
from appliance.estimators.egomotion.solver import Lines

SAMPLE_SIZE = 3
BATCH = 16  # hypotheses solved together (adaptive stopping is checked after each batch)


@dataclass(frozen=True)
class RansacParams:
    threshold_px: float = 1.5  # reprojection error (px) below which a point is an inlier
    max_hypotheses: int = 256
    confidence: float = 0.999
    refinements: int = 2
    minimal_iterations: int = 3  # Gauss-Newton iterations of each minimal set, from the prior
    # (3 and 6 gave the same drift on every training case; the refinement decides the motion)
    threshold_medians: float = 2.5  # refinement's inlier threshold: this many times the median
    # inlier error, within [min_threshold_px, threshold_px] (0: threshold_px throughout)
    min_threshold_px: float = 1.0
    spread: bool = False  # score by occupied cells first (needs cells), else by inlier count
    gate: bool = True  # only hypotheses near the prior count (needs a prior)
    gate_fraction: float = 0.3  # of the predicted step's length
    gate_m: float = 0.05  # plus this (m)
    gate_deg: float = 3.0  # rotation away from the predicted one (deg)
    depth_uncertainty: float = 0.0  # disparity noise / image noise: the refinement weighs each
    # point by its depth uncertainty (solver.depth_weights; 0: off)


@dataclass(frozen=True)
class MotionEstimate:
    """Motion of points from frame t into frame t+1 (4x4), its covariance (6x6), the inlier mask,
    the RMS reprojection error of the inliers (px) and the hypotheses tried."""

    transform: np.ndarray
    covariance: np.ndarray
    inliers: np.ndarray
    reprojection_px: float
    hypotheses: int

    @property
    def inlier_count(self) -> int:
        return int(self.inliers.sum())


def reprojection_errors(rig: StereoRig, transforms: np.ndarray, points: np.ndarray,
                        left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Worse of the left and right reprojection errors (px), shape (H, N), for transforms (H, 4, 4)."""
    moved = np.einsum("hij,nj->hni", transforms[:, :3, :3], points) + transforms[:, None, :3, 3]
    err_left = np.linalg.norm(rig.project(0, moved) - left, axis=-1)
    err_right = np.linalg.norm(rig.project(1, moved) - right, axis=-1)
    return np.nan_to_num(np.maximum(err_left, err_right), nan=np.inf)


def _scores(support: np.ndarray, cells: np.ndarray | None) -> np.ndarray:
    """Per hypothesis (H,): occupied cells * (N + 1) + inliers, or inliers without ``cells``."""
    counts = support.sum(axis=-1)
    if cells is None:
        return counts
    occupied = (support.astype(np.float32) @ cells) > 0  # (H, C)
    return occupied.sum(axis=-1) * (support.shape[-1] + 1) + counts


def in_gate(transforms: np.ndarray, prior: np.ndarray, params: RansacParams) -> np.ndarray:
    """Mask (H,) of ``transforms`` (H, 4, 4) inside the motion gate around ``prior`` (4, 4)."""
    step = float(np.linalg.norm(prior[:3, 3]))
    near = np.linalg.norm(transforms[:, :3, 3] - prior[:3, 3], axis=1) <= (
        params.gate_fraction * step + params.gate_m)
    relative = np.einsum("hij,kj->hik", transforms[:, :3, :3], prior[:3, :3])  # R_h R_prior^T
    cos = np.clip((np.trace(relative, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return near & (np.degrees(np.arccos(cos)) <= params.gate_deg)


def _hypotheses_needed(inlier_ratio: float, confidence: float) -> float:
    if inlier_ratio <= 0:
        return np.inf
    good = inlier_ratio**SAMPLE_SIZE
    if good >= 1.0:
        return 0.0
    return np.log(1.0 - confidence) / np.log(1.0 - good)


def estimate(rig: StereoRig, points: np.ndarray, left: np.ndarray, right: np.ndarray,
             scaling: bool, params: RansacParams, rng: np.random.Generator,
             prior: np.ndarray | None = None, cells: np.ndarray | None = None,
             gated: bool = False) -> MotionEstimate | None:
    """Robust motion of ``points`` (N, 3, frame t) observed at ``left``/``right`` (N, 2, t+1);
    None when fewer than a minimal set or no hypothesis has enough support. ``cells`` (N,) int
    are the points' cells for the spread score (``params.spread``); ``gated``: only hypotheses
    in the motion gate around ``prior`` count (``params.gate``)."""
    n = len(points)
    if n < SAMPLE_SIZE + 1:
        return None
    lines = (solver.observation_lines(rig, 0, left), solver.observation_lines(rig, 1, right))
    initial = np.eye(4) if prior is None else prior
    onehot = None
    if cells is not None and params.spread:
        onehot = np.zeros((n, int(cells.max()) + 1), np.float32)
        onehot[np.arange(n), cells] = 1.0
    best = np.zeros(n, dtype=bool)
    best_transform = initial
    if prior is not None:
        best = reprojection_errors(rig, prior[None], points, left, right)[0] < params.threshold_px
    best_score = _scores(best[None], onehot)[0]
    tried = 0
    while tried < params.max_hypotheses:
        count = min(BATCH, params.max_hypotheses - tried)
        sample = np.argsort(rng.random((count, n)), axis=1)[:, :SAMPLE_SIZE]
        batch_lines = tuple(Lines(ln.r[sample], ln.m[sample], ln.centre) for ln in lines)
        transforms = solver.solve_batch(points[sample], batch_lines, initial, scaling,
                                        params.minimal_iterations)
        errors = reprojection_errors(rig, transforms, points, left, right)
        support = errors < params.threshold_px
        scores = _scores(support, onehot)
        if gated and prior is not None and params.gate:
            scores = np.where(in_gate(transforms, prior, params), scores, -1)
        top = int(np.argmax(scores))
        if scores[top] > best_score:
            best, best_transform, best_score = support[top], transforms[top], scores[top]
        tried += count
        if tried >= _hypotheses_needed(best.sum() / n, params.confidence):
            break
    if best.sum() < SAMPLE_SIZE + 1:
        return None
    return refine(rig, points, left, right, lines, best, best_transform, scaling, params, tried)


def _weights(rig: StereoRig, points: np.ndarray, lines: tuple[Lines, ...], transform: np.ndarray,
             params: RansacParams) -> tuple[np.ndarray, ...] | None:
    if params.depth_uncertainty <= 0:
        return None
    return solver.depth_weights(points, lines, transform, rig.baseline_m, params.depth_uncertainty)


def _threshold(errors: np.ndarray, params: RansacParams) -> float:
    """Inlier threshold (px) for a refinement round, from the current inliers' ``errors``."""
    if params.threshold_medians <= 0 or len(errors) == 0:
        return params.threshold_px
    scaled = params.threshold_medians * float(np.median(errors))
    return float(np.clip(scaled, min(params.min_threshold_px, params.threshold_px), params.threshold_px))


def refine(rig: StereoRig, points: np.ndarray, left: np.ndarray, right: np.ndarray,
           lines: tuple[Lines, ...], inliers: np.ndarray, transform: np.ndarray, scaling: bool,
           params: RansacParams, tried: int) -> MotionEstimate | None:
    """The paper's solver on the inliers, re-selecting inliers after each round."""
    solution = None
    for _ in range(max(params.refinements, 1)):
        chosen = tuple(ln.take(inliers) for ln in lines)
        solution = solver.solve(points[inliers], chosen, transform, scaling,
                                weights=_weights(rig, points[inliers], chosen, transform, params))
        transform = solution.transform
        errors = reprojection_errors(rig, transform[None], points, left, right)[0]
        updated = errors < _threshold(errors[inliers], params)
        if updated.sum() < SAMPLE_SIZE + 1 or np.array_equal(updated, inliers):
            break  # too few, or the same inliers: solving again would give the same motion
        inliers = updated
    assert solution is not None
    errors = errors[inliers]  # the last solve's transform
    rms = float(np.sqrt(np.mean(errors**2))) if inliers.any() else float("nan")
    return MotionEstimate(transform, solution.covariance, inliers, rms, tried)

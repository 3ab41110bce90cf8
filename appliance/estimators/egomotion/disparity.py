"""Online estimate of the rig's disparity offset: the horizontal shift (px) between where the
calibration says the rectified right image's principal point is and where it really is.

A rectified pair whose cameras are turned a little towards or away from each other, or whose
principal points are a fraction of a pixel off, measures every disparity shifted by one constant.
Triangulated depths are then wrong by a share that grows with depth, so the path comes out too
long or too short (on the shared KITTI 06 excerpt: 0.74 % too long) while every other check
(stereo forward-backward, sub-pixel spread of the disparities) looks clean. The offset is
observable from motion alone: with the wrong offset, points at different depths seem to move by
different amounts between two frames, and no rigid motion fits them all.

Each moving pair contributes a quadratic: the motion is solved again on (a subsample of) its
inliers with the offset set a step below, at and above the current estimate, the robust
reprojection cost (px^2, both images) of each fitted; the curves are summed over pairs and the
estimate is their minimum. A curve carries its own weight (its curvature), so pairs that see
little depth or little motion barely move the estimate. On by default (``estimate``): KITTI's
rig measures disparities ~0.2 px short, which on a road whose inliers are mostly far (a
motorway) is several per cent of scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from appliance.estimators.egomotion import solver
from appliance.estimators.egomotion.rig import StereoRig


@dataclass(frozen=True)
class DisparityParams:
    estimate: bool = True  # learn the offset online (off: the calibration's, plus initial_px)
    initial_px: float = 0.0  # offset (px) assumed before any pair has been seen
    step_px: float = 0.25  # spacing (px) of the three offsets each pair's curve is fitted at
    max_px: float = 3.0  # the estimate is held within +-max_px (px)
    max_points: int = 160  # inliers used for a pair's curve (an even subsample)
    iterations: int = 2  # Gauss-Newton iterations per offset, from the pair's solved motion
    cost_cap_px: float = 1.5  # per-point reprojection error (px) above which the cost is flat
    forget: float = 1.0  # weight kept by the past curves per pair (1: never forget)
    min_disparity_px: float = 0.0  # points of the key pair with less disparity are left out
    max_disparity_px: float = 32.0  # ... and those with more: near patches deform most between
    # frames (KLT's translation model is biased there) and the offset barely moves their depth
    # (0.2 px of 32 is 0.6 %); chosen among 16 / 32 / 64 / none on KITTI 06 and motorway, road
    # and lab seed 0


def shifted(rig: StereoRig, offset_px: float) -> StereoRig:
    """``rig`` with the right camera's principal point moved right by ``offset_px``: measured
    disparities then count ``offset_px`` larger."""
    p_right = np.array(rig.p_right, float)
    p_right[0, 2] += offset_px
    return StereoRig(rig.p_left, p_right)


class DisparityOffset:
    """The running estimate; ``rig`` is the calibration corrected by it."""

    def __init__(self, rig: StereoRig, params: DisparityParams | None = None) -> None:
        self.params = params or DisparityParams()
        self.base = rig
        self.offset_px = self.params.initial_px
        self.rig = shifted(rig, self.offset_px) if self.offset_px else rig
        self._curvature = 0.0  # sum of the pairs' quadratic coefficients (cost / px^2)
        self._slope = 0.0  # sum of their linear coefficients (cost / px), in absolute offset

    def observe(self, key_left: np.ndarray, key_right: np.ndarray, left: np.ndarray,
                right: np.ndarray, transform: np.ndarray) -> None:
        """Add one pair's curve: inliers' pixels (N, 2) in the key pair and in the new pair, and
        the motion solved for them (4x4, key frame to new frame)."""
        p = self.params
        disparity = key_left[:, 0] - key_right[:, 0]
        near = (disparity >= p.min_disparity_px) & (disparity <= p.max_disparity_px)
        key_left, key_right, left, right = key_left[near], key_right[near], left[near], right[near]
        if not p.estimate or len(key_left) < 12:
            return
        pick = np.linspace(0, len(key_left) - 1, min(p.max_points, len(key_left))).astype(int)
        key_left, key_right, left, right = key_left[pick], key_right[pick], left[pick], right[pick]
        centre = self.offset_px
        costs = self._costs([centre + k * p.step_px for k in (-1, 0, 1)], key_left, key_right, left,
                            right, transform)
        curvature = (costs[0] + costs[2] - 2.0 * costs[1]) / (2.0 * p.step_px**2)
        if not np.isfinite(curvature) or curvature <= 0:
            return
        slope = (costs[2] - costs[0]) / (2.0 * p.step_px)
        self._curvature = p.forget * self._curvature + curvature
        self._slope = p.forget * self._slope + slope - 2.0 * curvature * centre
        offset = float(np.clip(-self._slope / (2.0 * self._curvature), -p.max_px, p.max_px))
        if offset != self.offset_px:
            self.offset_px = offset
            self.rig = shifted(self.base, offset)

    def _costs(self, offsets: list[float], key_left: np.ndarray, key_right: np.ndarray,
               left: np.ndarray, right: np.ndarray, transform: np.ndarray) -> list[float]:
        """Robust reprojection cost (px^2) of the motion re-solved with each disparity offset
        (the offsets solved together as one batch)."""
        rigs = [shifted(self.base, offset) for offset in offsets]
        points = np.stack([rig.triangulate(key_left, key_right) for rig in rigs])  # (3, N, 3)
        lines = []
        for camera, pixels in ((0, left), (1, right)):
            each = [solver.observation_lines(rig, camera, pixels) for rig in rigs]
            lines.append(solver.Lines(np.stack([ln.r for ln in each]), np.stack([ln.m for ln in each]),
                                      each[0].centre))
        solved = solver.solve_batch(points, tuple(lines), transform, True, self.params.iterations)
        costs = []
        for rig, moved_from, motion in zip(rigs, points, solved, strict=True):
            moved = moved_from @ motion[:3, :3].T + motion[:3, 3]
            error2 = (np.sum((rig.project(0, moved) - left) ** 2, axis=1)
                      + np.sum((rig.project(1, moved) - right) ** 2, axis=1))
            error2 = np.nan_to_num(error2, nan=np.inf)
            costs.append(float(np.sum(np.minimum(error2, 2.0 * self.params.cost_cap_px**2))))
        return costs

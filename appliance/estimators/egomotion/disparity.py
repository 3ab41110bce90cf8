"""Online estimate of the rig's disparity offset: the horizontal shift (px) between where the
calibration says the rectified right image's principal point is and where it really is.

A rectified pair whose cameras are turned a little towards or away from each other, or whose
principal points are a fraction of a pixel off, measures every disparity shifted by one constant.
Triangulated depths are then wrong by a share that grows with depth, so the path comes out too
long or too short (on the shared KITTI 06 excerpt: 0.74 % too long) while every other check
(stereo forward-backward, sub-pixel spread of the disparities) looks clean. The offset is
observable from motion alone: with the wrong offset, points at different depths seem to move by
different amounts between two frames, and no rigid motion fits them all.

Each moving pair contributes a quadratic: the profile of its robust reprojection cost (px^2,
both images, the motion free) over the offset, from one Gauss-Newton linearisation at the
pair's solved motion and the current estimate (finite differences of the residuals in the six
motion parameters and the offset; the motion eliminated by its Schur complement). The curves
are summed over pairs and the estimate is their minimum. A curve carries its own weight (its
curvature), so pairs that see little depth or little motion barely move the estimate. On by
default (``estimate``): KITTI's rig measures disparities ~0.2 px short, which on a road whose
inliers are mostly far (a motorway) is several per cent of scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from appliance.estimators.egomotion import twist
from appliance.estimators.egomotion.rig import StereoRig


@dataclass(frozen=True)
class DisparityParams:
    estimate: bool = True  # learn the offset online (off: the calibration's, plus initial_px)
    initial_px: float = 0.0  # offset (px) assumed before any pair has been seen
    max_px: float = 3.0  # the estimate is held within +-max_px (px)
    max_points: int = 160  # inliers used for a pair's curve (an even subsample)
    cost_cap_px: float = 1.5  # per-point reprojection error (px) above which the cost is flat
    forget: float = 1.0  # weight kept by the past curves per pair (1: never forget)
    min_disparity_px: float = 0.0  # points of the key pair with less disparity are left out
    max_disparity_px: float = 32.0  # ... and those with more: near patches deform most between
    # frames (KLT's translation model is biased there) and the offset barely moves their depth
    # (0.2 px of 32 is 0.6 %); chosen among 16 / 32 / 64 / none on KITTI 06 and motorway, road
    # and lab seed 0

TWIST_STEP = 1e-6  # finite-difference step of the motion's parameters (m, rad)
OFFSET_STEP_PX = 0.01  # ... and of the offset (px)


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
        curvature, slope = self._profile(key_left, key_right, left, right, transform)
        if not np.isfinite(curvature) or curvature <= 0:
            return
        self._curvature = p.forget * self._curvature + curvature
        self._slope = p.forget * self._slope + slope - 2.0 * curvature * self.offset_px
        offset = float(np.clip(-self._slope / (2.0 * self._curvature), -p.max_px, p.max_px))
        if offset != self.offset_px:
            self.offset_px = offset
            self.rig = shifted(self.base, offset)

    def _residuals(self, rig: StereoRig, points: np.ndarray, transforms: np.ndarray,
                   left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """Reprojection residuals (H, N, 4: left then right image, px) of ``points`` (N, 3)
        moved by ``transforms`` (H, 4, 4)."""
        moved = np.einsum("hij,nj->hni", transforms[:, :3, :3], points) + transforms[:, None, :3, 3]
        return np.concatenate([rig.project(0, moved) - left, rig.project(1, moved) - right], axis=-1)

    def _profile(self, key_left: np.ndarray, key_right: np.ndarray, left: np.ndarray,
                 right: np.ndarray, transform: np.ndarray) -> tuple[float, float]:
        """Quadratic and linear coefficients (px^2 / px^2, px^2 / px) of the pair's robust cost
        around the current offset, the motion re-fitted (to first order) at every offset."""
        points = self.rig.triangulate(key_left, key_right)
        transforms = np.concatenate([transform[None], twist.exp(TWIST_STEP * np.eye(6)) @ transform])
        residuals = self._residuals(self.rig, points, transforms, left, right)  # (7, N, 4)
        nudged = shifted(self.base, self.offset_px + OFFSET_STEP_PX)
        offset_res = self._residuals(nudged, nudged.triangulate(key_left, key_right),
                                     transform[None], left, right)[0]
        base = residuals[0]
        keep = np.isfinite(base).all(axis=1) & np.isfinite(offset_res).all(axis=1) & np.isfinite(
            residuals).all(axis=(0, 2))
        keep &= np.sum(base**2, axis=1) < 2.0 * self.params.cost_cap_px**2  # the flat part: no pull
        if keep.sum() < 12:
            return float("nan"), 0.0
        r = base[keep].reshape(-1)
        j_motion = ((residuals[1:, keep] - base[keep]) / TWIST_STEP).reshape(6, -1).T  # (4K, 6)
        j_offset = ((offset_res[keep] - base[keep]) / OFFSET_STEP_PX).reshape(-1)
        normal = j_motion.T @ j_motion
        try:
            eliminated = np.linalg.solve(normal, j_motion.T @ np.column_stack([j_offset, r]))
        except np.linalg.LinAlgError:
            return float("nan"), 0.0
        projected = j_offset - j_motion @ eliminated[:, 0]  # the offset's pull the motion cannot absorb
        return float(projected @ projected), float(2.0 * projected @ (r - j_motion @ eliminated[:, 1]))

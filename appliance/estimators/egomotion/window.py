"""Windowed refinement: a local bundle adjustment over the last few key frames and the points
they share, solved by GTSAM (stereo projection factors, Levenberg-Marquardt) with a robust loss.

Each key frame contributes stereo observations (left and right pixel) of tracked points, each
with a track id that lives as long as the point is tracked from key frame to key frame. The
oldest key frame of the window is held fixed (the gauge); the stereo baseline fixes the scale.
Residuals are reprojection errors (px) in both images; the Cauchy loss keeps a few bad tracks
(a passing car, a repeated texture's aliased match) from pulling the poses.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from appliance.estimators.egomotion import twist
from appliance.estimators.egomotion.rig import StereoRig


@dataclass(frozen=True)
class WindowParams:
    size: int = 0  # key frames in the window (0 or 1: no refinement; off until it is shown to help)
    robust_px: float = 1.0  # scale (px) of the Cauchy loss: errors well above it barely count
    min_views: int = 2  # points seen in fewer key frames are left out
    max_points: int = 400  # points kept (longest tracks first)
    max_iterations: int = 8


@dataclass
class WindowFrame:
    """One key frame: its pose (camera to origin, 4x4) and its stereo observations."""

    pose: np.ndarray
    ids: np.ndarray  # (N,) track ids
    left: np.ndarray  # (N, 2) pixels
    right: np.ndarray  # (N, 2)
    points: np.ndarray  # (N, 3) triangulated in this camera's frame


class SlidingWindow:
    """Add key frames with ``add``; ``refine`` adjusts the window and returns the newest pose."""

    def __init__(self, rig: StereoRig, params: WindowParams | None = None) -> None:
        self.rig = rig
        self.params = params or WindowParams()
        self.frames: deque[WindowFrame] = deque(maxlen=max(self.params.size, 1))
        self.last_cost = (0.0, 0.0)  # the graph's robust error before, after the last refine
        if not self.enabled:
            return
        import gtsam  # the [ba] extra: imported only when a window is asked for

        self._gtsam = gtsam
        p = rig.p_left
        self._calibration = gtsam.Cal3_S2Stereo(p[0, 0], p[1, 1], p[0, 1], p[0, 2], p[1, 2], rig.baseline_m)

    @property
    def enabled(self) -> bool:
        return self.params.size >= 2

    def reset(self) -> None:
        self.frames.clear()

    def add(self, frame: WindowFrame) -> None:
        self.frames.append(frame)

    def refine(self) -> np.ndarray | None:
        """Adjust the poses of all but the oldest key frame and the shared points; the newest
        key frame's refined pose, or None when there is too little to adjust."""
        if not self.enabled or len(self.frames) < 2:
            return None
        problem = self._problem()
        if problem is None:
            return None
        frame_of, point_of, observed, start, newest_rows = problem
        gtsam = self._gtsam
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        loss = gtsam.noiseModel.mEstimator.Cauchy.Create(self.params.robust_px)
        noise = gtsam.noiseModel.Robust.Create(loss, gtsam.noiseModel.Isotropic.Sigma(3, 1.0))
        for index, frame in enumerate(self.frames):
            values.insert(_pose_key(index), gtsam.Pose3(frame.pose))
        graph.add(gtsam.NonlinearEqualityPose3(_pose_key(0), gtsam.Pose3(self.frames[0].pose)))
        for index, point in enumerate(start):
            values.insert(_point_key(index), point)
        rows = zip(frame_of.tolist(), point_of.tolist(), observed.tolist(), strict=True)
        for f, p, (ul, vl, ur, _vr) in rows:
            graph.add(gtsam.GenericStereoFactor3D(gtsam.StereoPoint2(ul, ur, vl), noise, _pose_key(f),
                                                  _point_key(p), self._calibration, False, False))
        settings = gtsam.LevenbergMarquardtParams()
        settings.setMaxIterations(self.params.max_iterations)
        before = graph.error(values)
        try:
            result = gtsam.LevenbergMarquardtOptimizer(graph, values, settings).optimize()
        except RuntimeError:  # an indeterminate system (too few points on a frame): keep the poses
            return None
        self.last_cost = (before, graph.error(result))
        for index in range(1, len(self.frames)):
            self.frames[index].pose = twist.rigid(result.atPose3(_pose_key(index)).matrix())
        # the newest key frame's points as refined, in its camera frame: the next pair is
        # tracked from them
        newest = self.frames[-1]
        mine = point_of[frame_of == len(self.frames) - 1]
        refined = np.array([result.atPoint3(_point_key(p)) for p in mine.tolist()]).reshape(-1, 3)
        newest.points[newest_rows] = twist.transform_points(twist.invert(newest.pose), refined)
        return newest.pose.copy()

    def _problem(self) -> tuple[np.ndarray, ...] | None:
        """Observations (frame index, point index, 4 pixels) of the points seen in at least
        ``min_views`` key frames, the points' starting world positions (P, 3), and which rows of
        the newest key frame are observations (in their order)."""
        ids = np.concatenate([f.ids for f in self.frames])
        frame_index = np.concatenate([np.full(len(f.ids), i) for i, f in enumerate(self.frames)])
        unique, views = np.unique(ids, return_counts=True)
        shared = views >= self.params.min_views
        if shared.sum() < 6:
            return None
        keep_ids = unique[shared]
        if len(keep_ids) > self.params.max_points:
            keep_ids = keep_ids[np.argsort(-views[shared], kind="stable")[:self.params.max_points]]
        order = np.sort(keep_ids)
        keep = np.isin(ids, order)
        point_index = np.searchsorted(order, ids[keep])
        pixels = np.concatenate([np.hstack([f.left, f.right]) for f in self.frames])[keep]
        cameras = np.concatenate([f.points for f in self.frames])[keep]
        frames_kept = frame_index[keep]
        # start: each point from its newest observation, carried to the origin frame
        start = np.zeros((len(order), 3))
        for i, f in enumerate(self.frames):
            mine = frames_kept == i
            world = twist.transform_points(f.pose, cameras[mine])
            start[point_index[mine]] = world
        newest_rows = np.flatnonzero(keep[len(ids) - len(self.frames[-1].ids):])
        return frames_kept, point_index, pixels, start, newest_rows


def _pose_key(index: int) -> int:
    return (ord("x") << 56) | index  # gtsam.symbol("x", index)


def _point_key(index: int) -> int:
    return (ord("l") << 56) | index

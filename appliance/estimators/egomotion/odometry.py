"""Frame-to-key-frame stereo odometry: features of the key frame are triangulated, tracked into
each new pair, and the robust solver gives the motion. The key frame moves on only when the rig
has moved (median image motion of the inliers above ``still_px``), so standing still adds no drift,
and while a moving rig's median parallax stays below ``keyframe_parallax_px`` with most points
still inliers, it stays too (a swaying pole chains fewer steps).
Too few inliers: status ``lost``, the previous motion is assumed and the key frame restarts."""

from __future__ import annotations

import dataclasses
from concurrent.futures import Future
from dataclasses import dataclass, field

import cv2
import numpy as np

from appliance.estimators.egomotion import Motion, features, robust, twist
from appliance.estimators.egomotion.disparity import DisparityOffset, DisparityParams
from appliance.estimators.egomotion.features import FeatureParams
from appliance.estimators.egomotion.parallel import Workers
from appliance.estimators.egomotion.rig import StereoRig
from appliance.estimators.egomotion.robust import RansacParams
from appliance.estimators.egomotion.window import SlidingWindow, WindowFrame, WindowParams


@dataclass(frozen=True)
class OdometryParams:
    features: FeatureParams = field(default_factory=FeatureParams)
    ransac: RansacParams = field(default_factory=RansacParams)
    scaling: bool = True  # paper 10 eq. 7-8
    min_inliers: int = 12  # fewer: lost
    still_px: float = 0.3  # median inlier image motion (px) below which the rig counts as still
    keyframe_parallax_px: float = 8.0  # moving, the key frame stays while the median inlier
    keyframe_share: float = 0.6  # image motion is below this and this share of its points are inliers
    # (slow rigs, a swaying pole, the lab: fewer chained steps; never on KITTI or the motorway)
    coast_frames: int = 5  # when only motions outside RANSAC's gate fit (a vehicle alongside: a
    # rig cannot change its step that much in one frame), coast on the predicted motion for up to
    # this many frames in a row before accepting one (0: accept at once)
    search_steps_m: tuple[float, ...] = (1.0, 2.0, 4.0, -1.0)  # with no measured velocity (the
    # first pair, after a loss) the key frame is also tracked from these steps along the optical
    # axis (m a frame, + forward): KLT from a standstill guess locks onto repeated texture (posts,
    # dashes) at speed; the guess whose motion has the most inliers wins (empty: standstill only)
    window: WindowParams = field(default_factory=WindowParams)  # local bundle adjustment
    disparity: DisparityParams = field(default_factory=DisparityParams)  # online disparity offset
    seed: int = 0
    threads: int = 1  # threads a pair's KLT and FAST use (parallel.py; the same results for any
    # count): 1 keeps a live estimator on its loop's thread, offline runs use offline_threads()


@dataclass
class KeyFrame:
    left: np.ndarray
    right: np.ndarray
    pixels: np.ndarray  # (N, 2) left image
    pixels_right: np.ndarray  # (N, 2)
    points: np.ndarray  # (N, 3) left camera frame
    pose: np.ndarray  # (4, 4) camera to origin
    ids: np.ndarray  # (N,) track ids: a point carried into the next key frame keeps its id
    cells: np.ndarray  # (N,) image cell and depth band (features.cells), for RANSAC's spread score
    offset_px: float = 0.0  # the disparity offset ``points`` were triangulated with


@dataclass(frozen=True)
class Step:
    """One frame's result: ``pose`` (camera to origin), ``increment`` (this camera in the
    previous frame's camera frame), status, inliers, RMS reprojection error (px), covariance of
    the motion since the key frame (6x6, v then w), features tracked."""

    pose: np.ndarray
    increment: np.ndarray
    motion: Motion
    inliers: int
    reprojection_px: float
    covariance: np.ndarray
    tracked: int
    evidence: Evidence | None = None  # the inliers behind the motion (for diagnostics and pictures)


@dataclass(frozen=True)
class Evidence:
    """The inliers of one frame's motion: their 3-D points in the key frame (N, 3), their pixels
    in the key pair and in the new pair (N, 2 each), and the frame number of the key frame."""

    points: np.ndarray
    key_left: np.ndarray
    key_right: np.ndarray
    left: np.ndarray
    right: np.ndarray
    key_frame: int


OPENCV_THREADS = 1  # OpenCV's own worker threads while a pair is processed: its pool costs more
# CPU than it saves on KLT and FAST calls of a few hundred points (KITTI 06: 24-27 against 30-32
# ms CPU a pair, 3 ms more wall); our own threads (``threads``) split the work instead. The
# caller's setting is restored after each pair, or with work left running beside the caller
# once it is done (when the key frame is next needed, or at ``close``; 2 ms CPU a pair less)


class StereoOdometry:
    """Feed rectified pairs with ``process``; poses are of the left camera in the origin frame."""

    def __init__(self, rig: StereoRig, params: OdometryParams | None = None) -> None:
        self.params = params or OdometryParams()
        self._disparity = DisparityOffset(rig, self.params.disparity)
        self.rng = np.random.default_rng(self.params.seed)
        self._search_rng = np.random.default_rng(self.params.seed + 1)  # the guesses' own draws
        self.inlier_pixels = np.zeros((0, 2), np.float32)  # left-image px of the last solve's inliers
        self._key: KeyFrame | None = None
        self._pending_key: Future | None = None  # the next key frame, built beside the caller
        self.pose = np.eye(4)
        self._velocity = np.eye(4)  # last frame-to-frame point motion (constant-velocity prior)
        self._velocity_seen = False  # the velocity was measured while moving: gate RANSAC by it
        self._velocity_known = False  # a motion was measured since the start or the last loss
        self._coasted = 0  # frames in a row on the predicted motion (only ungated motions fitted)
        self._key_motion = np.eye(4)  # motion key -> previous frame
        self.window = SlidingWindow(rig, self.params.window)
        self._next_id = 0
        self._frame = -1  # frames processed, less one
        self._key_number = 0  # frame number of the key frame
        self.workers = Workers(self.params.threads)
        self._corners: Future | None = None  # FAST over this pair's left image, found beside the solver
        self._callers_threads: int | None = None  # OpenCV's thread count to restore
        self._processing = False

    def close(self) -> None:
        """End the helper threads (``threads`` > 1); the odometry goes on serially if fed more."""
        self.key  # noqa: B018  # a key frame being built is kept
        self.workers.close()

    def __enter__(self) -> StereoOdometry:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def key(self) -> KeyFrame | None:
        """The key frame pairs are tracked from (waits for one still being built)."""
        if self._pending_key is not None:
            pending, self._pending_key = self._pending_key, None
            frame = pending.result()
            if frame is not None:  # None: the key frame stayed
                self._key = frame
                self._to_window(frame)
            self._restore_threads()
        return self._key

    @key.setter
    def key(self, frame: KeyFrame) -> None:
        self.key  # noqa: B018  # a key frame still being built is settled first
        self._key = frame

    @property
    def disparity(self) -> DisparityOffset:
        """The online disparity offset (waits for one still being updated)."""
        self.key  # noqa: B018  # settles the work handed out after the last pose
        return self._disparity

    @property
    def rig(self) -> StereoRig:
        """The calibration with the current disparity offset."""
        return self._disparity.rig

    def reset_origin(self) -> None:
        """Make the current camera pose the origin."""
        if self.key is not None:
            self.key.pose = twist.invert(self.pose) @ self.key.pose
        self.pose = np.eye(4)
        self.window.reset()  # its poses are in the old origin's frame
        if self.key is not None:
            self._to_window(self.key)

    def process(self, left: np.ndarray, right: np.ndarray) -> Step:
        """The step of the rig from the previous pair to this rectified one (grey or BGR)."""
        if self._callers_threads is None:
            self._callers_threads = cv2.getNumThreads()
        cv2.setNumThreads(OPENCV_THREADS)
        self._processing = True
        try:
            return self._process(left, right)
        finally:
            self._processing = False
            corners = self._corners
            if corners is not None:  # not needed: the key frame stayed
                self._corners = None
                corners.result()
            if self._pending_key is None:  # else once the work handed out is done
                self._restore_threads()

    def _restore_threads(self) -> None:
        if self._callers_threads is not None and not self._processing:
            cv2.setNumThreads(self._callers_threads)
            self._callers_threads = None

    def _process(self, left: np.ndarray, right: np.ndarray) -> Step:
        left, right = features.grey(left), features.grey(right)
        self._frame += 1
        if self.key is None:
            self._key_number = self._frame
            first = self.key = self._key_frame(left, right, self.pose)
            self._to_window(first)
            return Step(self.pose.copy(), np.eye(4), Motion.START, 0, 0.0, np.zeros((6, 6)),
                        len(first.points))
        key = self.key
        prior = self._velocity @ self._key_motion
        if self._velocity_known:
            tracked_l, tracked_r, ok, estimate = self._track_and_solve(left, right, prior, predict=True)
        else:
            tracked_l, tracked_r, ok, estimate = self._search(left, right, prior)
        gated = self._velocity_seen
        if estimate is None or estimate.inlier_count < self.params.min_inliers:
            tracked_l, tracked_r, ok, estimate = self._track_and_solve(left, right, np.eye(4), False)
            if (estimate is not None and gated and self._coasted < self.params.coast_frames
                    and not robust.in_gate(estimate.transform[None], prior, self.params.ransac)[0]):
                self._coasted += 1
                return self._lost(left, right, self.pose, int(ok.sum()), estimate, coast=True)
        previous = self.pose
        if estimate is None or estimate.inlier_count < self.params.min_inliers:
            return self._lost(left, right, previous, int(ok.sum()), estimate)
        self._coasted = 0
        self._velocity_known = True
        pose = twist.rigid(key.pose @ twist.invert(estimate.transform))
        self.inlier_pixels = tracked_l[ok][estimate.inliers]
        flow = np.linalg.norm(self.inlier_pixels - key.pixels[ok][estimate.inliers], axis=1)
        parallax = float(np.median(flow))
        still = parallax < self.params.still_px
        keep = still or (parallax < self.params.keyframe_parallax_px
                         and estimate.inlier_count >= self.params.keyframe_share * len(key.points))
        increment = twist.invert(previous) @ pose
        # standing still: no velocity to extrapolate (a weakly observed direction would feed back)
        self._velocity = np.eye(4) if still else estimate.transform @ twist.invert(self._key_motion)
        self._velocity_seen = not still
        self.pose = pose
        inliers = np.flatnonzero(ok)[estimate.inliers]
        evidence = Evidence(key.points[inliers].copy(), key.pixels[inliers], key.pixels_right[inliers],
                            tracked_l[inliers], tracked_r[inliers], self._key_number)
        observed = None if still else (key.pixels[inliers], key.pixels_right[inliers],
                                       tracked_l[inliers], tracked_r[inliers], estimate.transform)
        carried, corners = None, None
        if keep:
            self._key_motion = estimate.transform
        else:
            carried = (tracked_l[inliers], tracked_r[inliers], key.ids[inliers])
            corners, self._corners = self._corners, None
            self._key_motion = np.eye(4)
            self._key_number = self._frame
        step = Step(pose, increment, Motion.STILL if still else Motion.MOVED, estimate.inlier_count,
                    estimate.reprojection_px, estimate.covariance, int(ok.sum()), evidence)
        if self.workers.parallel and not self.window.enabled:
            # the pose is known: the disparity offset and the next key frame are updated while
            # the caller goes on (the next pair waits for them)
            self._pending_key = self.workers.background(self._after_pose, observed, left, right, pose,
                                                        carried, corners)
            return step
        frame = self._after_pose(observed, left, right, pose, carried, corners)
        if frame is None:
            return step
        self.key = frame
        self._to_window(frame)
        refined = self.window.refine()
        if refined is None:
            return step
        pose = self.pose = frame.pose = refined
        return dataclasses.replace(step, pose=pose, increment=twist.invert(previous) @ pose)

    def _after_pose(self, observed: tuple[np.ndarray, ...] | None, left: np.ndarray, right: np.ndarray,
                    pose: np.ndarray, carried: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
                    corners: Future | None) -> KeyFrame | None:
        """What the next pair needs once a pose is known: the disparity offset fed with the
        pair's inliers (``observed``: key and new pixels and the motion; None when standing
        still) and, unless the key frame stays (``carried`` None), the new key frame."""
        if observed is not None:
            self._disparity.observe(*observed)
        if carried is None:
            return None
        return self._key_frame(left, right, pose, carried, corners)

    def _track_and_solve(self, left: np.ndarray, right: np.ndarray, prior: np.ndarray, predict: bool,
                         rng: np.random.Generator | None = None
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, robust.MotionEstimate | None]:
        """Track the key frame's left features into ``left`` (starting from their positions
        predicted by ``prior`` when ``predict``), match them into ``right`` along their rows, and
        solve the motion robustly."""
        key = self.key
        assert key is not None
        if key.offset_px != self._disparity.offset_px:  # the offset moved on: triangulate again
            key.points[:] = self.rig.triangulate(key.pixels, key.pixels_right)
            key.offset_px = self._disparity.offset_px
        params = self.params.features
        guesses: list[np.ndarray | None] = [None, None]
        if predict:
            moved = twist.transform_points(prior, key.points)
            for camera, fallback in ((0, key.pixels), (1, key.pixels_right)):
                guess = self.rig.project(camera, moved)
                guesses[camera] = np.where(np.isfinite(guess), guess, fallback)
        tracked_l, ok_l = self.workers.track(key.left, left, key.pixels, params, guesses[0],
                                             backward=False)
        # the left tracks' backward check on a helper while their stereo match runs here
        checked = self.workers.submit(features.backward_check, key.left, left, key.pixels, tracked_l,
                                      ok_l, params, guesses[0])
        # the right observation: the tracked left point matched along its row in the new pair
        # (one stereo match serves the solver and the next key frame), starting from the
        # predicted disparity; its checks are the row, the disparity and RANSAC's right-image
        # reprojection (the left track was checked forward-backward)
        valid = np.isfinite(key.points).all(axis=1) & (key.points[:, 2] > 0)
        if params.right_by_stereo:  # only the tracks still in are matched
            guess_r = None if guesses[0] is None else tracked_l - (guesses[0] - guesses[1])
            tracked_r, ok_r = tracked_l.copy(), np.zeros(len(tracked_l), bool)
            index = np.flatnonzero(ok_l & valid)
            tracked_r[index], ok_r[index] = self.workers.stereo_match(
                left, right, tracked_l[index], params, None if guess_r is None else guess_r[index],
                backward=params.tracked_stereo_backward)
        else:  # an independent right observation
            tracked_r, ok_r = features.track(key.right, right, key.pixels_right, params, guesses[1])
        ok_l = checked.result()
        ok = ok_l & ok_r & valid
        if self._corners is None and self.workers.parallel:  # the next key frame's corners, on
            # the helper RANSAC leaves idle
            self._corners = self.workers.submit(features.corners, left, params)
        estimate = robust.estimate(self.rig, key.points[ok], tracked_l[ok], tracked_r[ok],
                                   self.params.scaling, self.params.ransac, rng or self.rng, prior,
                                   key.cells[ok], gated=predict and self._velocity_seen)
        return tracked_l, tracked_r, ok, estimate

    def _search(self, left: np.ndarray, right: np.ndarray, prior: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, robust.MotionEstimate | None]:
        """Track and solve from a standstill guess, then from ``prior`` and from each of
        ``search_steps_m`` along the optical axis: a guess's solve replaces the standstill one
        when it has more inliers and a motion outside the gate around it (where they agree, the
        ordinary standstill track is kept)."""
        guesses = [] if np.allclose(prior, np.eye(4)) else [prior]
        for step in self.params.search_steps_m:
            guess = np.eye(4)
            guess[2, 3] = -step  # points move back as the rig moves forward
            guesses.append(guess)
        first = best = self._track_and_solve(left, right, np.eye(4), False)
        for guess in guesses:
            tried = self._track_and_solve(left, right, guess, True, self._search_rng)
            found = tried[3]
            if found is None or (best[3] is not None and found.inlier_count <= best[3].inlier_count):
                continue
            if first[3] is None or not robust.in_gate(found.transform[None], first[3].transform,
                                                      self.params.ransac)[0]:
                best = tried
        return best

    def _lost(self, left: np.ndarray, right: np.ndarray, previous: np.ndarray, tracked: int,
              estimate: robust.MotionEstimate | None, coast: bool = False) -> Step:
        """The previous motion assumed, the key frame restarted; ``coast``: the velocity stays
        trusted (the next pair is gated by it again)."""
        guess = twist.rigid(previous @ twist.invert(self._velocity))
        self._velocity_seen = coast
        self._velocity_known = coast
        self.pose = guess
        corners, self._corners = self._corners, None
        restart = self.key = self._key_frame(left, right, guess, corners=corners)
        self._key_motion = np.eye(4)
        self._key_number = self._frame
        self.window.reset()
        self._to_window(restart)
        inliers = estimate.inlier_count if estimate else 0
        return Step(guess, twist.invert(previous) @ guess, Motion.LOST, inliers, float("nan"),
                    np.full((6, 6), np.inf), tracked)

    def _to_window(self, key: KeyFrame) -> None:
        """Hand a new key frame to the window; its ``points`` array is shared, so the window's
        refinement of the newest points is what the next pair is tracked from."""
        if self.window.enabled:
            self.window.add(WindowFrame(key.pose.copy(), key.ids, key.pixels, key.pixels_right, key.points))

    def _key_frame(self, left: np.ndarray, right: np.ndarray, pose: np.ndarray,
                   carried: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
                   corners: Future | None = None) -> KeyFrame:
        """A key frame from ``left``/``right``: the ``carried`` stereo pairs (inliers tracked into
        ``left`` and matched into ``right``), topped up with new bucketed corners (``corners``:
        the left image's FAST corners, being found)."""
        params = self.params.features
        if carried is None:
            old_left, old_right, old_ids = np.zeros((0, 2), np.float32), np.zeros((0, 2), np.float32), \
                np.zeros(0, int)
        else:
            old_left, old_right, old_ids = carried
        keep = features.bucket(old_left, np.zeros(len(old_left)), left.shape[:2], params.bucket_px,
                               params.per_bucket)  # ties: the oldest tracks come first
        keep.sort()
        old_left, old_right, old_ids = old_left[keep], old_right[keep], old_ids[keep]
        if not params.right_by_stereo:  # two independent temporal tracks: match them again
            old_right, on_row = features.stereo_match(left, right, old_left, params, old_right)
            old_left, old_right, old_ids = old_left[on_row], old_right[on_row], old_ids[on_row]
        found = None if corners is None else corners.result()
        pixels = features.detect(left, params, occupied=old_left, found=found)
        matched, ok = self.workers.stereo_match(left, right, pixels, params,
                                                backward=params.fresh_stereo_backward)
        pixels = np.vstack([old_left, pixels[ok]]).astype(np.float32)
        matched = np.vstack([old_right, matched[ok]]).astype(np.float32)
        fresh = int(ok.sum())
        ids = np.concatenate([old_ids, np.arange(self._next_id, self._next_id + fresh)])
        self._next_id += fresh
        points = self.rig.triangulate(pixels, matched)
        front = np.isfinite(points).all(axis=1) & (points[:, 2] > 0)
        pixels, matched = pixels[front], matched[front]
        cells = features.cells(pixels, pixels[:, 0] - matched[:, 0], left.shape[:2], params)
        return KeyFrame(left, right, pixels, matched, points[front], pose.copy(), ids[front], cells,
                        self._disparity.offset_px)

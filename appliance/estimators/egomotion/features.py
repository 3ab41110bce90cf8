"""Features for stereo egomotion (OpenCV building blocks): FAST corners in the left image kept
by spatial buckets, stereo matches along the epipolar line of a rectified pair (pyramidal KLT
checked to stay on the row), and forward-backward pyramidal KLT tracking into the next frame."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from operator import attrgetter

import cv2
import numpy as np


@dataclass(frozen=True)
class FeatureParams:
    fast_threshold: int = 8  # FAST intensity threshold (DN); 12 left low-texture asphalt bare
    bucket_px: int = 48  # side of a bucket (px)
    per_bucket: int = 2  # strongest corners kept per bucket (4: slower, no better on KITTI 06, motorway)
    window_px: int = 11  # KLT window side (px); 15: 1.4-1.7x the CPU on KITTI 06 (cost ~ area)
    stereo_window_px: int = 11  # ... of the stereo matches (13: the disparity offset learnt worse)
    guided_backward: bool = True  # a guided track's backward check starts from a prediction too
    levels: int = 4  # KLT pyramid levels above the base
    predicted_levels: int = 2  # levels when tracking starts from a predicted position
    forward_backward_px: float = 1.0  # max forward-backward KLT disagreement (px)
    backward_window_px: int = 0  # KLT window of the backward check (px); 0: the forward window
    klt_iterations: int = 30  # KLT iterations a pyramid level at most
    klt_epsilon_px: float = 0.01  # KLT stops when an iteration moves the point less (px)
    tracked_stereo_backward: bool = False  # also check tracked points' stereo match backward
    fresh_stereo_backward: bool = True  # ... and new corners' (off: cheaper, worse on 6 of the
    # 9 training cases, lost in every leave-one-out fold)
    right_by_stereo: bool = True  # right observation at t+1: the tracked left point matched along
    # its row (else the key frame's right point tracked on its own, then re-matched for the next key)
    epipolar_px: float = 1.0  # max row difference of a stereo match (px)
    min_disparity_px: float = 0.5  # closer to infinity than this: not triangulated
    spread_grid: tuple[int, int] = (8, 4)  # columns, rows of the cells RANSAC's spread score counts
    near_disparity_px: float = 16.0  # at least this disparity: the cell's near band, else far


def grey(image: np.ndarray) -> np.ndarray:
    """8-bit grey image from grey or BGR input."""
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.dtype != np.uint8:
        image = cv2.convertScaleAbs(image)
    return image


def bucket(points: np.ndarray, strength: np.ndarray, shape: tuple[int, int], bucket_px: int,
           per_bucket: int) -> np.ndarray:
    """Indices of the ``per_bucket`` strongest ``points`` (N, 2) in each ``bucket_px`` square."""
    if len(points) == 0:
        return np.zeros(0, dtype=int)
    columns = int(np.ceil(shape[1] / bucket_px))
    cell = (points[:, 1] // bucket_px).astype(int) * columns + (points[:, 0] // bucket_px).astype(int)
    strength = np.asarray(strength, float)
    finite = np.isfinite(strength)
    low = float(strength[finite].min()) if finite.any() else 0.0
    high = float(strength[finite].max()) if finite.any() else 0.0
    strength = np.where(finite, strength, high + 1.0)  # carried points (inf) rank first
    span = high + 2.0 - low
    # by cell, then by strength (stable: ties keep their order), as one float key
    order = np.argsort(cell * span - (strength - low), kind="stable")
    sorted_cells = cell[order]
    starts = np.r_[True, sorted_cells[1:] != sorted_cells[:-1]]
    rank = np.arange(len(order)) - np.flatnonzero(starts)[np.cumsum(starts) - 1]
    return order[rank < per_bucket]


FAST_MARGIN = 4  # px around a region FAST is run on: its ring (3) and non-maximum suppression (1)
WHOLE_IMAGE_SHARE = 0.8  # open buckets from which one whole-image detection costs less than
# one per run of open buckets (the runs' margins and calls; the corners are the same)


def _open_buckets(occupied: np.ndarray | None, shape: tuple[int, int], params: FeatureParams
                  ) -> np.ndarray:
    """(rows, columns) mask of the buckets holding fewer than ``per_bucket`` ``occupied`` points."""
    columns, rows = -(-shape[1] // params.bucket_px), -(-shape[0] // params.bucket_px)
    counts = np.zeros(rows * columns, int)
    if occupied is not None and len(occupied):
        cell = (occupied[:, 1] // params.bucket_px).astype(int) * columns + (
            occupied[:, 0] // params.bucket_px).astype(int)
        counts = np.bincount(np.clip(cell, 0, rows * columns - 1), minlength=rows * columns)
    return (counts < params.per_bucket).reshape(rows, columns)


_RESPONSE = attrgetter("response")  # a KeyPoint's FAST score


def corners(image: np.ndarray, params: FeatureParams) -> tuple[np.ndarray, np.ndarray]:
    """FAST corners (N, 2) and responses (N,) of the whole image."""
    keypoints = cv2.FastFeatureDetector_create(params.fast_threshold, True).detect(image)
    if not keypoints:
        return np.zeros((0, 2), np.float32), np.zeros(0, np.float32)
    found = cv2.KeyPoint_convert(keypoints).reshape(-1, 2).astype(np.float32)
    return found, np.fromiter(map(_RESPONSE, keypoints), np.float32, len(keypoints))



def _in_open(found: tuple[np.ndarray, np.ndarray], open_buckets: np.ndarray, size: int
             ) -> tuple[np.ndarray, np.ndarray]:
    """The corners and responses of ``found`` that lie in open buckets."""
    points, response = found
    rows, columns = open_buckets.shape
    row = np.clip((points[:, 1] // size).astype(int), 0, rows - 1)
    column = np.clip((points[:, 0] // size).astype(int), 0, columns - 1)
    inside = open_buckets[row, column]
    return points[inside], response[inside]


def _fast(image: np.ndarray, open_buckets: np.ndarray, params: FeatureParams
          ) -> tuple[np.ndarray, np.ndarray]:
    """FAST corners (N, 2) and responses (N,) inside the open buckets: one detection per run of
    open buckets along a bucket row (with a margin, so the corners are those of the whole image),
    or one over the whole image when most buckets are open."""
    if open_buckets.mean() >= WHOLE_IMAGE_SHARE:  # one detection, then the open buckets' corners
        return _in_open(corners(image, params), open_buckets, params.bucket_px)
    detector = cv2.FastFeatureDetector_create(params.fast_threshold, True)
    h, w = image.shape[:2]
    size, points, strength = params.bucket_px, [], []
    for row, cells in enumerate(open_buckets):
        padded = np.concatenate([[False], cells, [False]])
        edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
        for first, end in zip(edges[::2], edges[1::2], strict=True):
            x0, x1, y0, y1 = first * size, min(end * size, w), row * size, min((row + 1) * size, h)
            ox, oy = max(x0 - FAST_MARGIN, 0), max(y0 - FAST_MARGIN, 0)
            roi = image[oy:min(y1 + FAST_MARGIN, h), ox:min(x1 + FAST_MARGIN, w)]
            keypoints = detector.detect(roi)
            if not keypoints:
                continue
            found = cv2.KeyPoint_convert(keypoints).reshape(-1, 2) + np.array([ox, oy], np.float32)
            inside = (found[:, 0] >= x0) & (found[:, 0] < x1) & (found[:, 1] >= y0) & (found[:, 1] < y1)
            points.append(found[inside])
            strength.append(np.fromiter(map(_RESPONSE, keypoints), np.float32, len(keypoints))[inside])
    if not points:
        return np.zeros((0, 2), np.float32), np.zeros(0, np.float32)
    return np.vstack(points).astype(np.float32), np.concatenate(strength)


def detect(image: np.ndarray, params: FeatureParams, occupied: np.ndarray | None = None,
           found: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Bucketed FAST corners (N, 2) float32; ``occupied`` (M, 2) points count against buckets
    (full buckets are not searched); ``found``: the image's ``corners``, already detected."""
    open_buckets = _open_buckets(occupied, image.shape[:2], params)
    if found is None:
        points, strength = _fast(image, open_buckets, params)
    else:
        points, strength = _in_open(found, open_buckets, params.bucket_px)
    border = params.window_px // 2 + 1
    h, w = image.shape[:2]
    inside = ((points[:, 0] >= border) & (points[:, 0] < w - border)
              & (points[:, 1] >= border) & (points[:, 1] < h - border))
    points, strength = points[inside], strength[inside]
    if occupied is not None and len(occupied):
        points = np.vstack([occupied.astype(np.float32), points])
        strength = np.concatenate([np.full(len(occupied), np.inf, np.float32), strength])
        keep = bucket(points, strength, (h, w), params.bucket_px, params.per_bucket)
        keep = keep[keep >= len(occupied)]
        return points[keep]
    return points[bucket(points, strength, (h, w), params.bucket_px, params.per_bucket)]


def cells(pixels: np.ndarray, disparity: np.ndarray, shape: tuple[int, int],
          params: FeatureParams) -> np.ndarray:
    """Cell id (N,) of each left-image point: its ``spread_grid`` cell and depth band (near when
    ``disparity`` >= ``near_disparity_px``)."""
    columns, rows = params.spread_grid
    column = np.clip((pixels[:, 0] * columns / shape[1]).astype(int), 0, columns - 1)
    row = np.clip((pixels[:, 1] * rows / shape[0]).astype(int), 0, rows - 1)
    near = (disparity >= params.near_disparity_px).astype(int)
    return (row * columns + column) * 2 + near


def _klt(image0: np.ndarray, image1: np.ndarray, points: np.ndarray, params: FeatureParams,
         guess: np.ndarray | None, window_px: int) -> tuple[np.ndarray, np.ndarray]:
    flags = cv2.OPTFLOW_USE_INITIAL_FLOW if guess is not None else 0
    nxt = guess.reshape(-1, 1, 2).astype(np.float32) if guess is not None else None
    levels = params.levels if guess is None else params.predicted_levels
    moved, status, _ = cv2.calcOpticalFlowPyrLK(
        image0, image1, points.reshape(-1, 1, 2).astype(np.float32), nxt,
        winSize=(window_px, window_px), maxLevel=levels,
        criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, params.klt_iterations,
                  params.klt_epsilon_px), flags=flags)
    return moved.reshape(-1, 2), status.reshape(-1).astype(bool)


def track(image0: np.ndarray, image1: np.ndarray, points: np.ndarray, params: FeatureParams,
          guess: np.ndarray | None = None, backward: bool = True,
          admissible: Callable[[np.ndarray], np.ndarray] | None = None,
          window_px: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Forward-backward KLT of ``points`` (N, 2) from ``image0`` into ``image1``: the positions
    (N, 2) and a mask of tracks that stay inside, pass ``admissible`` (a mask of the forward
    positions) and return within ``forward_backward_px`` (when ``backward``; only the tracks
    still in are tracked back). A ``guess`` (N, 2) of the positions lets the search use
    ``predicted_levels``; with ``guided_backward`` the way back starts from the point the guess
    came from, moved by the forward track's departure from the guess."""
    if len(points) == 0:
        return np.zeros((0, 2), np.float32), np.zeros(0, bool)
    window = window_px or params.window_px
    forward, ok = _klt(image0, image1, points, params, guess, window)
    h, w = image1.shape[:2]
    ok &= ((forward[:, 0] >= 0) & (forward[:, 0] < w - 1) & (forward[:, 1] >= 0)
           & (forward[:, 1] < h - 1))
    if admissible is not None:
        ok &= admissible(forward)
    if backward:
        ok = backward_check(image0, image1, points, forward, ok, params, guess, window)
    return forward, ok


def backward_check(image0: np.ndarray, image1: np.ndarray, points: np.ndarray, forward: np.ndarray,
                   ok: np.ndarray, params: FeatureParams, guess: np.ndarray | None = None,
                   window_px: int | None = None) -> np.ndarray:
    """``ok`` (a new mask) less the forward tracks of ``points`` into ``image1`` (``forward``)
    that KLT back into ``image0`` does not return within ``forward_backward_px``."""
    ok = ok.copy()
    if not ok.any():
        return ok
    index = np.flatnonzero(ok)
    back_guess = None
    if guess is not None and params.guided_backward:
        back_guess = points[index] + (forward[index] - guess[index])
    back, ok_b = _klt(image1, image0, forward[index], params, back_guess,
                      params.backward_window_px or window_px or params.window_px)
    ok[index] = ok_b & (np.linalg.norm(back - points[index], axis=1) < params.forward_backward_px)
    return ok


def stereo_match(left: np.ndarray, right: np.ndarray, points: np.ndarray, params: FeatureParams,
                 guess: np.ndarray | None = None, backward: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Matches (N, 2) in the right image of left-image ``points`` along their epipolar row, and a
    mask of those within ``epipolar_px`` of the row with disparity >= ``min_disparity_px``
    (and forward-backward consistent when ``backward``), matched with ``stereo_window_px``."""

    def on_row(matched: np.ndarray) -> np.ndarray:
        return ((np.abs(matched[:, 1] - points[:, 1]) < params.epipolar_px)
                & (points[:, 0] - matched[:, 0] >= params.min_disparity_px))

    matched, ok = track(left, right, points, params, guess, backward, on_row,
                        params.stereo_window_px)
    if len(points):
        matched[:, 1] = points[:, 1]  # rectified: the match lies on the row
    return matched, ok

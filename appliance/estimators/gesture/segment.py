"""Cutting a continuous arm stream into gestures between rest poses (paper 04, section 3), and
resampling each gesture by cubic spline to t in [0, 1].

A gesture starts when the wrist speed (relative to the shoulder) rises above ``start_speed``;
its start is moved back to the last calm sample (speed below ``stop_speed``: the hysteresis).
It ends when the speed has stayed below ``stop_speed`` for ``hold_s`` with the arm hanging
(upper arm within ``rest_deg`` of straight down and the elbow bent at most ``rest_elbow_deg``;
180 turns each check off), so a pause mid-gesture does not end it.

The per-sample ``angles`` vector starts with the four arm angles (index 3: the elbow, used for the
rest check); it may carry more feature columns after them (``angles.arm_features``: the elbow and
wrist positions), which the segments keep and the resampling treats alike.

``body_motion`` is how much the body moved while the arm gestured: the torso's path over the
wrist's path relative to the shoulder (both resampled to the same t grid, so the frame rate and
its noise do not count). An arm gesture moves the arm, not the body (0.01-0.27 on the arm gestures
of both real sets); bending, kicking or jogging moves the torso about as far as the hand (0.2-1.4).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from appliance.validate import bounded


@dataclass(frozen=True, slots=True)
class SegmentParams:
    start_speed: float = bounded(30.0, low=0.1, high=1000.0, help="wrist speed (cm/s) that starts a gesture")
    stop_speed: float = bounded(12.0, low=0.1, high=1000.0, help="wrist speed (cm/s) below which it may end")
    hold_s: float = bounded(0.2, low=0.0, high=5.0, help="seconds calm and at rest that end a gesture")
    rest_deg: float = bounded(45.0, low=0.0, high=180.0,
                              help="upper arm within this many degrees of hanging counts as rest")
    rest_elbow_deg: float = bounded(60.0, low=0.0, high=180.0,
                                    help="... with the elbow bent no more than this (180: any)")
    min_duration_s: float = bounded(0.5, low=0.0, high=30.0, help="shorter movements are ignored")
    max_duration_s: float = bounded(12.0, low=0.5, high=120.0, help="longer movements are dropped")
    smooth_s: float = bounded(0.1, low=0.0, high=1.0, help="speed is measured over this many seconds")


@dataclass(frozen=True, slots=True)
class Segment:
    start_s: float
    end_s: float
    times: np.ndarray  # (n,) s
    angles: np.ndarray  # (n, 4) degrees, or (n, 10) with angles.FEATURE_NAMES
    body: float = 0.0  # body_motion over the segment (0: no torso position)


class StreamingSegmenter:
    """Feed samples one at a time with ``push``; it returns a Segment when one ends."""

    def __init__(self, params: SegmentParams | None = None) -> None:
        self.params = params or SegmentParams()
        self._window: deque[tuple[float, np.ndarray]] = deque()  # for the speed
        self._samples: list[tuple[float, np.ndarray]] = []  # since the last calm sample
        self._moving = False
        self._calm_since: int | None = None
        self.speed = 0.0

    def push(self, time_s: float, wrist_rel: np.ndarray, angles: np.ndarray,
             hang_deg: float) -> Segment | None:
        p = self.params
        self.speed = self._speed(time_s, np.asarray(wrist_rel, float))
        calm = self.speed < p.stop_speed
        if not self._moving:
            if calm or not self._samples:
                self._samples = [(time_s, angles)]
            else:
                self._samples.append((time_s, angles))
            if self.speed > p.start_speed:
                self._moving, self._calm_since = True, None
            return None
        self._samples.append((time_s, angles))
        if time_s - self._samples[0][0] > p.max_duration_s:
            self._reset(time_s, angles)
            return None
        if calm and hang_deg <= p.rest_deg and angles[3] <= p.rest_elbow_deg:
            if self._calm_since is None:
                self._calm_since = len(self._samples) - 1
            if time_s - self._samples[self._calm_since][0] >= p.hold_s:
                return self._finish(time_s, angles)
        else:
            self._calm_since = None
        return None

    @property
    def moving(self) -> bool:
        """True while a gesture is in progress."""
        return self._moving

    def flush(self) -> Segment | None:
        """End of data: a gesture still in progress ends at the last sample."""
        if not self._moving or len(self._samples) < 4:
            return None
        self._calm_since = self._calm_since or len(self._samples) - 1
        return self._finish(*self._samples[-1])

    def _finish(self, time_s: float, angles: np.ndarray) -> Segment | None:
        kept = self._samples[:self._calm_since + 1] if self._calm_since is not None else self._samples
        self._reset(time_s, angles)
        if len(kept) < 4 or kept[-1][0] - kept[0][0] < self.params.min_duration_s:
            return None
        times = np.array([t for t, _ in kept])
        return Segment(float(times[0]), float(times[-1]), times, np.array([a for _, a in kept]))

    def _reset(self, time_s: float, angles: np.ndarray) -> None:
        self._moving, self._calm_since = False, None
        self._samples = [(time_s, angles)]

    def _speed(self, time_s: float, wrist_rel: np.ndarray) -> float:
        self._window.append((time_s, wrist_rel))
        while len(self._window) > 2 and time_s - self._window[1][0] >= self.params.smooth_s:
            self._window.popleft()
        t0, p0 = self._window[0]
        return 0.0 if time_s <= t0 else float(np.linalg.norm(wrist_rel - p0) / (time_s - t0))


def body_motion(times: np.ndarray, torso: np.ndarray | None, wrist_rel: np.ndarray,
                samples: int = 50) -> float:
    """(n,) s, (n, 3) torso and (n, 3) shoulder-relative wrist positions (any one unit) over one
    gesture -> the torso's path over the wrist's, both linearly resampled to ``samples`` points on
    the gesture's span; 0 without a torso position (None or not finite) or with under 2 samples."""
    times = np.asarray(times, float)
    if torso is None or len(times) < 2 or not times[-1] > times[0]:
        return 0.0
    torso = np.asarray(torso, float)
    if not np.isfinite(torso).all():
        return 0.0
    grid = np.linspace(times[0], times[-1], samples)
    paths = []
    for track in (torso, np.asarray(wrist_rel, float)):
        points = np.stack([np.interp(grid, times, track[:, c]) for c in range(3)], axis=1)
        paths.append(float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()))
    return paths[0] / max(paths[1], 1e-9)


def segment_stream(times: np.ndarray, wrist_rel: np.ndarray, angles: np.ndarray, hang_deg: np.ndarray,
                   params: SegmentParams | None = None, torso: np.ndarray | None = None) -> list[Segment]:
    """All gestures in a recorded stream (with ``torso``, (n, 3) positions, each with its
    ``body_motion``)."""
    segmenter = StreamingSegmenter(params)
    found = [s for k in range(len(times))
             if (s := segmenter.push(float(times[k]), wrist_rel[k], angles[k], float(hang_deg[k])))]
    last = segmenter.flush()
    found = [*found, last] if last else found
    return [_with_body(s, times, torso, wrist_rel) for s in found] if torso is not None else found


def trim_to_motion(times: np.ndarray, wrist_rel: np.ndarray, angles: np.ndarray, hang_deg: np.ndarray,
                   params: SegmentParams | None = None, torso: np.ndarray | None = None) -> Segment:
    """One gesture per file: from the start of the first movement to the end of the last one
    (the whole file when nothing moves); with ``torso``, its ``body_motion``."""
    found = segment_stream(times, wrist_rel, angles, hang_deg, params)
    if not found:
        segment = Segment(float(times[0]), float(times[-1]), np.asarray(times), np.asarray(angles))
    else:
        start, end = found[0].start_s, found[-1].end_s
        keep = (times >= start) & (times <= end)
        segment = Segment(start, end, np.asarray(times)[keep], np.asarray(angles)[keep])
    return _with_body(segment, times, torso, wrist_rel) if torso is not None else segment


def _with_body(segment: Segment, times: np.ndarray, torso: np.ndarray, wrist_rel: np.ndarray) -> Segment:
    keep = (np.asarray(times) >= segment.start_s) & (np.asarray(times) <= segment.end_s)
    body = body_motion(np.asarray(times)[keep], np.asarray(torso)[keep], np.asarray(wrist_rel)[keep])
    return Segment(segment.start_s, segment.end_s, segment.times, segment.angles, body)


def resample(times: np.ndarray, angles: np.ndarray, samples: int = 50) -> np.ndarray:
    """(n,) times and (n, 4) angles (deg; or (n, 10) features, the first four unwrapped as angles)
    -> (samples, 4 or 10) at t = 0 ... 1 by cubic spline."""
    times = np.asarray(times, float)
    keep = np.concatenate([[True], np.diff(times) > 1e-9])
    times, values = times[keep], np.asarray(angles, float)[keep].copy()
    values[:, :4] = np.unwrap(values[:, :4], period=360.0, axis=0)
    if len(times) < 2:
        raise ValueError("a gesture needs at least two samples")
    t = (times - times[0]) / (times[-1] - times[0])
    return CubicSpline(t, values, axis=0)(np.linspace(0.0, 1.0, samples))

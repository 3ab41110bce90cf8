"""The tracking bench's peer: SORT (Bewley et al. 2016) over MOG2 blobs.

Detections: OpenCV's MOG2 with its shadow detection (shadow pixels dropped), a 3x3 opening and
closing, connected regions of at least ``min_area`` px. Tracks: SORT's Kalman filter on
(cx, cy, area, aspect) with constant velocity in cx, cy and area, its noise settings, Hungarian
assignment (scipy's ``linear_sum_assignment``) on IoU >= ``min_iou``, a track reported once it has
``min_hits`` hits and dropped after ``max_age`` frames unmatched (SORT's defaults: 0.3, 3, 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment


def mog2_boxes(subtractor: cv2.BackgroundSubtractorMOG2, frame: np.ndarray,
               min_area: int) -> list[np.ndarray]:
    """Boxes (x0, y0, x1, y1) of MOG2's foreground blobs, shadows (127) dropped."""
    raw = subtractor.apply(frame)
    mask = (raw == 255).astype(np.uint8)
    kernel = np.ones((3, 3), np.uint8)
    mask = cv2.morphologyEx(cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel), cv2.MORPH_CLOSE, kernel)
    count, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    return [np.array([x, y, x + w, y + h], float) for x, y, w, h, area in stats[1:count] if area >= min_area]


def _z(box: np.ndarray) -> np.ndarray:
    w, h = box[2] - box[0], box[3] - box[1]
    return np.array([box[0] + w / 2, box[1] + h / 2, w * h, w / max(h, 1e-6)])


def _box(x: np.ndarray) -> np.ndarray:
    area, ratio = max(x[2], 1e-6), x[3]
    w = np.sqrt(area * ratio)
    h = area / max(w, 1e-6)
    return np.array([x[0] - w / 2, x[1] - h / 2, x[0] + w / 2, x[1] + h / 2])


def box_iou(a: np.ndarray, b: np.ndarray) -> float:
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    inter = max(w, 0.0) * max(h, 0.0)
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / max(union, 1e-9)


@dataclass(eq=False)
class SortTrack:
    id: int
    x: np.ndarray  # cx, cy, area, ratio, vx, vy, va
    p: np.ndarray
    hits: int = 1
    streak: int = 1
    unmatched: int = 0
    history: list[np.ndarray] = field(default_factory=list)


F = np.eye(7)
F[0, 4] = F[1, 5] = F[2, 6] = 1.0
H = np.eye(4, 7)
R = np.diag([1.0, 1.0, 10.0, 10.0])
Q = np.diag([1.0, 1.0, 1.0, 1.0, 0.01, 0.01, 0.0001])


class Sort:
    """``update(boxes)`` once a frame; returns (id, box x0, y0, x1, y1) of reported tracks."""

    def __init__(self, max_age: int = 1, min_hits: int = 3, min_iou: float = 0.3) -> None:
        self.max_age, self.min_hits, self.min_iou = max_age, min_hits, min_iou
        self.tracks: list[SortTrack] = []
        self.frame = 0
        self._next = 1

    def update(self, boxes: list[np.ndarray]) -> list[tuple[int, np.ndarray]]:
        self.frame += 1
        for tr in self.tracks:
            if tr.x[2] + tr.x[6] <= 0:
                tr.x[6] = 0.0
            tr.x = F @ tr.x
            tr.p = F @ tr.p @ F.T + Q
            if tr.unmatched > 0:
                tr.streak = 0
            tr.unmatched += 1
        matched = self._assign(boxes)
        for t_index, d_index in matched:
            self._correct(self.tracks[t_index], boxes[d_index])
        for d_index in set(range(len(boxes))) - {d for _, d in matched}:
            p = np.diag([10.0, 10.0, 10.0, 10.0, 1e4, 1e4, 1e4])
            self.tracks.append(SortTrack(self._next, np.r_[_z(boxes[d_index]), 0.0, 0.0, 0.0], p))
            self.tracks[-1].unmatched = 0
            self._next += 1
        out = []
        for tr in self.tracks:
            if tr.unmatched == 0 and (tr.streak >= self.min_hits or self.frame <= self.min_hits):
                out.append((tr.id, _box(tr.x)))
        self.tracks = [tr for tr in self.tracks if tr.unmatched <= self.max_age]
        return out

    def _assign(self, boxes: list[np.ndarray]) -> list[tuple[int, int]]:
        if not self.tracks or not boxes:
            return []
        ious = np.array([[box_iou(_box(tr.x), b) for b in boxes] for tr in self.tracks])
        rows, cols = linear_sum_assignment(-ious)
        return [(r, c) for r, c in zip(rows, cols, strict=True) if ious[r, c] >= self.min_iou]

    def _correct(self, tr: SortTrack, box: np.ndarray) -> None:
        s = H @ tr.p @ H.T + R
        gain = tr.p @ H.T @ np.linalg.inv(s)
        tr.x = tr.x + gain @ (_z(box) - H @ tr.x)
        tr.p = (np.eye(7) - gain @ H) @ tr.p
        tr.unmatched = 0
        tr.hits += 1
        tr.streak += 1

"""KNN's threshold from the camera's noise (``foreground.noise_threshold``): MOG2 learns each
pixel's variance and calls foreground what lies more than 4 standard deviations off (its
varThreshold 16 is a squared Mahalanobis distance), so on a clean camera it sees small
differences; KNN's dist2Threshold is one squared distance (400 DN^2 over B, G, R by default)
whatever the noise. Here the threshold is ``k`` times the 90th percentile of the squared
distance between the frame and the subtractor's background over the pixels it calls background
(every 4th row and column), re-estimated every ``every`` frames and held in [``low``, ``high``].
"""

from __future__ import annotations

import numpy as np

STEP = 4  # px: the sample grid


def noise_level(frame: np.ndarray, background: np.ndarray, mask: np.ndarray) -> float | None:
    """The 90th percentile of the squared distance over B, G, R (DN^2) between ``frame`` (BGR
    uint8) and ``background`` (BGR float32) at the grid pixels ``mask`` (uint8, 0 = background)
    calls background; None when fewer than 100 are."""
    grid = (slice(None, None, STEP), slice(None, None, STEP))
    quiet = mask[grid] == 0
    if np.count_nonzero(quiet) < 100:
        return None
    diff = frame[grid][quiet].astype(np.float32) - background[grid][quiet]
    d2 = np.einsum("ij,ij->i", diff, diff)
    k = int(0.9 * (d2.size - 1))
    return float(np.partition(d2, k)[k])


class NoiseThreshold:
    """Feed each frame's (frame, background, raw mask); ``update`` returns the threshold to set
    when it is due (every ``every`` frames after ``start``), else None."""

    def __init__(self, k: float, every: int = 25, start: int = 50,
                 low: float = 64.0, high: float = 1600.0) -> None:
        self.k, self.every, self.start, self.low, self.high = k, every, start, low, high
        self._frames = 0

    def update(self, frame: np.ndarray, background: np.ndarray, mask: np.ndarray) -> float | None:
        self._frames += 1
        if self._frames < self.start or (self._frames - self.start) % self.every:
            return None
        level = noise_level(frame, background, mask)
        if level is None:
            return None
        return float(np.clip(self.k * level, self.low, self.high))

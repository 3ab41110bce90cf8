"""One shadow ratio per scene: shadow regions that are enclosed by their object and whose
colour ratio is not the scene's shadow ratio are object (beyond the paper).

A cast shadow on a level matte surface is that surface lit by the sky alone, so its frame /
background ratio per channel, A / (D cos i + A), is the same wherever it falls, whatever the
surface's albedo. A region of an object that passed the shadow tests (dark clothing, a bag, a
limb over dark ground) has the ratio of its own colour to the ground behind it: anything. The
scene's shadow ratio is learnt from the regions labelled shadow in recent frames (pixel-weighted
median of their log ratios, then one mode-seeking step: the median of those near it, so object
regions among them do not pull it). A shadow region is turned into object when both

- its ratio is farther than ``distance`` (RMS over B, G, R of the log ratios) from that, and
- more than ``enclosed`` of its outline (4-neighbours outside it that are object or background)
  is object: a cast shadow leaves its object at the foot and is outlined by the background.

The second condition keeps penumbra rims and shadows on other surfaces (their ratios differ
too) that lie out in the background.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from appliance.errors import ConfigError


@dataclass(frozen=True, slots=True)
class ConsistencyConfig:
    """``on``: the test runs (once ``min_regions`` shadow regions have been seen);
    ``distance``: RMS log-ratio distance from the scene's shadow ratio beyond which a region's
    colour is not a shadow's; ``enclosed``: share of the region's outline that is object above
    which it is held to be part of its object (None: the ratio alone decides); ``seek``: the
    window (RMS log ratio) of the mode-seeking step; ``memory``: regions remembered;
    ``min_size``: regions smaller than this many times ``javed.min_region`` are not learnt from."""

    on: bool = False
    distance: float = 0.2
    enclosed: float | None = 0.6
    seek: float = 0.3
    memory: int = 400
    min_regions: int = 20
    min_size: float = 2.0

    def __post_init__(self) -> None:
        if self.distance <= 0 or self.seek <= 0:
            raise ConfigError(f"consistency distance {self.distance} and seek {self.seek} must be > 0")
        if self.enclosed is not None and not 0.0 <= self.enclosed <= 1.0:
            raise ConfigError(f"consistency enclosed {self.enclosed} is not in [0, 1]")
        if self.memory < self.min_regions or self.min_regions < 1:
            raise ConfigError(f"consistency memory {self.memory} must be >= min_regions "
                              f"{self.min_regions} >= 1")


class ShadowRatio:
    """The scene's shadow ratio (log B, G, R) learnt from recent shadow regions."""

    def __init__(self, config: ConsistencyConfig) -> None:
        self.config = config
        self._logs: deque[np.ndarray] = deque(maxlen=config.memory)
        self._weights: deque[float] = deque(maxlen=config.memory)
        self._estimate: np.ndarray | None = None
        self._new = 0

    def observe(self, log_means: np.ndarray, sizes: np.ndarray) -> None:
        """Remember regions (rows of ``log_means``) of ``sizes`` px."""
        self._logs.extend(log_means)
        self._weights.extend(sizes.astype(float))
        self._new += len(sizes)

    def estimate(self) -> np.ndarray | None:
        """Log B, G, R ratio, or None before ``min_regions`` have been seen; recomputed once
        ``min_regions`` new regions have come in since the last time (it moves slowly)."""
        if len(self._logs) < self.config.min_regions:
            return None
        if self._estimate is None or self._new >= self.config.min_regions:
            self._estimate, self._new = self._median(), 0
        return self._estimate

    def _median(self) -> np.ndarray:
        logs, weights = np.asarray(self._logs), np.asarray(self._weights)
        centre = _weighted_median(logs, weights)
        near = _rms(logs - centre) < self.config.seek
        if near.sum() >= self.config.min_regions // 2:
            centre = _weighted_median(logs[near], weights[near])
        return centre


def _weighted_median(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Per column of ``values`` (N x C), the median weighted by ``weights`` (N)."""
    out = np.empty(values.shape[1])
    for c in range(values.shape[1]):
        order = np.argsort(values[:, c])
        cumulative = np.cumsum(weights[order])
        out[c] = values[order[np.searchsorted(cumulative, 0.5 * cumulative[-1])], c]
    return out


def _rms(diff: np.ndarray) -> np.ndarray:
    return np.sqrt((diff * diff).mean(axis=1))


@njit(cache=True, error_model="numpy")
def region_evidence(regions: np.ndarray, foreground: np.ndarray, is_shadow: np.ndarray,
                    frame: np.ndarray, background: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One pass over a box (grown by a pixel round the regions) for the shadow regions: per
    region (index = label) the mean frame / background ratio (B, G, R; (f + 1) / (b + 1)), the
    pixel count, and the share of the 4-neighbour outline pixels (outside it, counted once per
    side they touch) that are object rather than background. Object is foreground outside
    every shadow region; a neighbour in another shadow region counts as neither."""
    count = is_shadow.shape[0]
    sums = np.zeros((count, 3))
    sizes = np.zeros(count, np.int64)
    obj = np.zeros(count)
    bg = np.zeros(count)
    h, w = regions.shape
    for y in range(h):
        for x in range(w):
            r = regions[y, x]
            if r == 0 or not is_shadow[r]:
                continue
            sizes[r] += 1
            for c in range(3):
                sums[r, c] += (frame[y, x, c] + 1.0) / (background[y, x, c] + 1.0)
            for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0)):
                ny, nx = y + dy, x + dx
                if ny < 0 or nx < 0 or ny >= h or nx >= w:
                    continue
                other = regions[ny, nx]
                if other == r or (other > 0 and is_shadow[other]):
                    continue
                if foreground[ny, nx]:
                    obj[r] += 1.0
                else:
                    bg[r] += 1.0
    means = np.ones((count, 3))
    for r in range(count):
        if sizes[r] > 0:
            for c in range(3):
                means[r, c] = sums[r, c] / sizes[r]
    return means, sizes, obj / np.maximum(obj + bg, 1.0)


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernel now, not inside the first frame: for
    whole arrays and for the boxes cut out of frames (another memory layout to numba)."""
    for cut in (slice(None), slice(0, 1)):
        box = (cut, cut)
        region_evidence(np.zeros((2, 2), np.int32)[box], np.zeros((2, 2), np.bool_)[box],
                        np.zeros(1, np.bool_), np.zeros((2, 2, 3), np.uint8)[box],
                        np.zeros((2, 2, 3), np.float32)[box])


def consistency_test(frame: np.ndarray, background: np.ndarray, foreground: np.ndarray,
                     regions: np.ndarray, is_shadow: np.ndarray, memory: ShadowRatio,
                     min_region: int) -> np.ndarray:
    """``is_shadow`` (per region, index = label) with the enclosed regions of a colour ratio
    unlike the scene's shadows turned to object; the regions labelled shadow here are learnt
    from for later frames."""
    cfg = memory.config
    x, y, w, h = cv2.boundingRect((regions != 0).view(np.uint8))
    if not (w and h):
        return is_shadow
    box = (slice(max(y - 1, 0), y + h + 1), slice(max(x - 1, 0), x + w + 1))
    means, sizes, share = region_evidence(regions[box], foreground[box], is_shadow.astype(np.bool_),
                                          frame[box], background[box])
    logs = np.log(np.maximum(means, 1e-3))
    expected = memory.estimate()
    learn = is_shadow & (sizes >= cfg.min_size * min_region)
    memory.observe(logs[learn], sizes[learn])
    if expected is None:
        return is_shadow
    unlike = is_shadow & (_rms(logs - expected) > cfg.distance)
    if cfg.enclosed is not None:
        unlike &= share > cfg.enclosed
    out = is_shadow & ~unlike
    out[0] = False
    return out

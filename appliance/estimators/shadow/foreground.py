"""The foreground stage: OpenCV's MOG2 or KNN background subtractor with its own shadow flag off
(the shadow decision is ours), plus the background image the later stages compare against.

A slow background beside it (``slow_rate`` > 0): the subtractor learns whatever stands still, so
a person who waits is absorbed with their shadow and no test of frame against background finds
either. The slow background is a running mean learnt at ``slow_rate`` per frame where the
subtractor and it both see background, and only at ``slow_hold`` per frame elsewhere (under the
foreground and under what stands still), so it keeps the empty scene for about 1 / slow_hold
frames. A pixel the subtractor calls background but that differs from the slow background by
more than ``slow_threshold`` is a standing object (or its shadow): foreground, compared against
the slow background. With ``slow_ghosts`` a pixel the subtractor calls foreground that matches
the slow background is a ghost (the place a standing object left) and is background. With
``ghost_edges`` a region (moving or standing) whose outline the background holds and the frame
lacks is a ghost (``ghosts.py``): background, and the slow background takes the frame there. A frame
that differs from the slow background over more than ``slow_max_share`` of its pixels shows a
change of light, not objects: the slow background then follows the subtractor's again for
``slow_warmup`` frames, as it does on the first frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from appliance.errors import ConfigError
from appliance.estimators.shadow import BACKGROUND, OBJECT, SHADOW
from appliance.estimators.shadow.ghosts import ghost_mask
from appliance.estimators.shadow.kernels import slow_difference
from appliance.estimators.shadow.noise import NoiseThreshold

SUBTRACTORS = ("mog2", "knn")
GHOST_EVERY = 2  # frames between ghost tests (``ghost_edges``)


@dataclass(frozen=True, slots=True)
class ForegroundConfig:
    """``subtractor`` mog2|knn; ``history`` frames; ``threshold`` is MOG2's varThreshold
    (squared Mahalanobis) or KNN's dist2Threshold; ``learning_rate`` -1 = OpenCV's automatic rate;
    ``median`` = median filter size on the mask (0/1 = off); ``slow_*``: the slow background
    (module docstring; rates per frame, threshold in DN^2 over B, G, R)."""

    subtractor: str = "mog2"
    history: int = 500
    threshold: float | None = None  # None: OpenCV's default (16 for MOG2, 400 for KNN)
    learning_rate: float = -1.0
    median: int = 0
    samples: int | None = None  # KNN's samples per pixel (nSamples); None: OpenCV's default (7)
    slow_rate: float = 0.0  # per frame where both call background; 0 = no slow background
    slow_hold: float = 0.0  # per frame under foreground and standing objects
    slow_threshold: float = 400.0  # DN^2, squared distance over B, G, R (KNN's default)
    slow_ghosts: bool = False
    # ghost test (ghosts.py): a foreground region whose outline the background holds and the
    # frame lacks is background, and the slow background takes the frame there; None = off
    ghost_edges: float | None = None
    ghost_standing_only: bool = False  # only regions that are mostly standing objects can be ghosts
    # KNN's threshold = this x the noise's 90th percentile of squared distance (noise.py); None = off
    noise_threshold: float | None = None
    slow_max_share: float = 0.5
    slow_warmup: int = 100  # frames
    background_every: int = 1  # frames between reads of the subtractor's background image


def make_subtractor(config: ForegroundConfig, detect_shadows: bool = False) -> cv2.BackgroundSubtractor:
    if config.subtractor == "mog2":
        sub = cv2.createBackgroundSubtractorMOG2(history=config.history, detectShadows=detect_shadows)
        if config.threshold is not None:
            sub.setVarThreshold(float(config.threshold))
        return sub
    if config.subtractor == "knn":
        sub = cv2.createBackgroundSubtractorKNN(history=config.history, detectShadows=detect_shadows)
        if config.threshold is not None:
            sub.setDist2Threshold(float(config.threshold))
        if config.samples is not None:
            sub.setNSamples(int(config.samples))
        return sub
    raise ConfigError(f"foreground subtractor {config.subtractor!r} is not one of {SUBTRACTORS}")


class Foreground:
    """Feed BGR uint8 frames in order; ``apply`` returns the boolean foreground mask and the
    current background image (float32 BGR, 0-255; read it, do not write it: with
    ``background_every`` > 1 the same image serves the next frames)."""

    def __init__(self, config: ForegroundConfig = ForegroundConfig()) -> None:
        if not (0.0 <= config.slow_rate <= 1.0 and 0.0 <= config.slow_hold <= 1.0):
            raise ConfigError(f"foreground slow_rate {config.slow_rate} and slow_hold "
                              f"{config.slow_hold} must be in [0, 1]")
        if config.ghost_edges is not None and config.ghost_edges <= 0.0:
            raise ConfigError(f"foreground ghost_edges {config.ghost_edges} must be > 0 (or None: off)")
        noise = config.noise_threshold
        if noise is not None and not (noise > 0.0 and config.subtractor == "knn"):
            raise ConfigError(f"foreground noise_threshold {config.noise_threshold} needs the knn subtractor "
                              "and a factor > 0 (or None: off)")
        self.config = config
        self._sub = make_subtractor(config, detect_shadows=False)
        self._noise = NoiseThreshold(config.noise_threshold) if config.noise_threshold else None
        self._frames = 0
        self._slow: np.ndarray | None = None  # float32 BGR, the slow background
        self._calls = 0
        self._background: np.ndarray | None = None  # float32 BGR, the subtractor's, last read
        self._away: np.ndarray | None = None  # uint8 0/255 buffers of the slow background's test
        self._standing: np.ndarray | None = None
        self._ghost_calls = 0
        self._ghosts: np.ndarray | None = None  # uint8 0/255, the last ghost test's regions

    def apply(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raw = self._sub.apply(frame, learningRate=self.config.learning_rate)
        if self.config.median > 1:
            raw = _median_in_box(raw, self.config.median)
        background = self._subtractor_background(frame)
        if self._noise is not None:
            threshold = self._noise.update(frame, background, raw)
            if threshold is not None:
                self._sub.setDist2Threshold(threshold)
        if self.config.slow_rate > 0.0:
            raw, background = self._with_slow(frame, raw, background)
        return raw > 127, background

    def _subtractor_background(self, frame: np.ndarray) -> np.ndarray:
        """The subtractor's background image as float32, read every ``background_every`` frames
        (it changes over hundreds of frames; reading it costs about half a subtractor step)."""
        self._calls += 1
        stale = self._background is None or self._background.shape != frame.shape
        if self._background is None or stale or (self._calls - 1) % max(self.config.background_every, 1) == 0:
            background = self._sub.getBackgroundImage()
            if background is None or background.shape != frame.shape:
                background = frame
            self._background = background.astype(np.float32)
        return self._background

    def _with_slow(self, frame: np.ndarray, raw: np.ndarray,
                   background: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The foreground mask (uint8 0/255) with the standing objects added (and ghosts
        removed), and the background with the slow background under the standing objects
        (written into ``background``, or into a copy when the subtractor's is kept between
        reads)."""
        cfg = self.config
        self._frames += 1
        if self._slow is None or self._frames <= cfg.slow_warmup:
            self._slow = background.copy()
            return raw, background
        if self._away is None or self._standing is None or self._away.shape != raw.shape:
            self._away, self._standing = np.empty_like(raw), np.empty_like(raw)
        away, standing = self._away, self._standing
        count = slow_difference(frame, self._slow, raw, cfg.slow_threshold, away, standing)
        if count > cfg.slow_max_share * away.size:  # the light changed
            self._frames = 0
            self._slow = background.copy()
            return raw, background
        fg = cv2.compare(raw, 127, cv2.CMP_GT)
        if cfg.median > 1:
            standing = _median_in_box(standing, cfg.median)
        if cfg.slow_ghosts:
            fg = cv2.bitwise_and(fg, away)
        out = cv2.bitwise_or(fg, standing)
        cv2.accumulateWeighted(frame, self._slow, cfg.slow_rate, mask=cv2.bitwise_not(out))
        if cfg.slow_hold > 0.0:
            cv2.accumulateWeighted(frame, self._slow, cfg.slow_hold, mask=out)
        if cv2.countNonZero(standing):
            if cfg.background_every > 1:  # the subtractor's image is kept until the next read
                background = background.copy()
            cv2.copyTo(self._slow, standing, background)
        if cfg.ghost_edges is not None:
            out = self._without_ghosts(frame, out, standing if cfg.ghost_standing_only else None, background)
        return out, background

    def _without_ghosts(self, frame: np.ndarray, out: np.ndarray, within: np.ndarray | None,
                        background: np.ndarray) -> np.ndarray:
        """``out`` without its ghost regions (with ``within``: only regions that are mostly the
        standing objects); the slow background is the frame there. The test
        runs every ``GHOST_EVERY`` frames; between, the last ghosts are held (a ghost lasts
        hundreds of frames)."""
        self._ghost_calls += 1
        if (self._ghost_calls - 1) % GHOST_EVERY == 0:
            edges = float(self.config.ghost_edges)  # type: ignore[arg-type]  # called only when ghost_edges is set
            self._ghosts = ghost_mask(frame, background, out, edges, within=within)
            if self._ghosts is not None:
                cv2.accumulateWeighted(frame, self._slow, 1.0, mask=self._ghosts)
        if self._ghosts is None or self._ghosts.shape != out.shape:
            return out
        return cv2.bitwise_and(out, cv2.bitwise_not(self._ghosts))


def _median_in_box(mask: np.ndarray, size: int) -> np.ndarray:
    """``cv2.medianBlur`` of a 0/255 mask, run on its box of set pixels plus a margin only (the
    same result: the median of an all-zero window is zero)."""
    x, y, w, h = cv2.boundingRect(mask)
    if not (w and h):
        return mask
    pad = size // 2 + 1
    crop = (slice(max(y - pad, 0), y + h + pad), slice(max(x - pad, 0), x + w + pad))
    out = np.zeros_like(mask)
    out[crop] = binary_median(mask[crop], size)
    return out


def binary_median(mask: np.ndarray, size: int) -> np.ndarray:
    """``cv2.medianBlur(mask, size)`` of a mask holding only 0 and 255 (uint8), by counting: a
    pixel is 255 when more than half of its size x size window is (replicated border, as
    medianBlur's); a box filter costs a quarter of the median at 5 px, a fortieth at 11 px."""
    depth = cv2.CV_16U if size * size * 255 <= 65535 else cv2.CV_32F
    total = cv2.boxFilter(mask, depth, (size, size), normalize=False, borderType=cv2.BORDER_REPLICATE)
    return (total > (size * size // 2) * 255).view(np.uint8) * np.uint8(255)


class OpenCVShadowPeer:
    """The peer: the same subtractor with OpenCV's own shadow detection on (defaults), its
    output recoded to CDnet labels (127 -> 50 shadow, 255 -> 255 object)."""

    def __init__(self, config: ForegroundConfig = ForegroundConfig()) -> None:
        self.config = config
        self._sub = make_subtractor(config, detect_shadows=True)

    def segment(self, frame: np.ndarray) -> np.ndarray:
        raw = self._sub.apply(frame, learningRate=self.config.learning_rate)
        labels = np.full(raw.shape, BACKGROUND, np.uint8)
        labels[raw == 127] = SHADOW
        labels[raw == 255] = OBJECT
        return labels

"""The foreground stage: OpenCV's MOG2 or KNN background subtractor with its own shadow flag off
(the shadow decision is ours), plus the background image the later stages compare against."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from appliance.errors import ConfigError
from appliance.estimators.shadow import BACKGROUND, OBJECT, SHADOW

SUBTRACTORS = ("mog2", "knn")


@dataclass(frozen=True, slots=True)
class ForegroundConfig:
    """``subtractor`` mog2|knn; ``history`` frames; ``threshold`` is MOG2's varThreshold
    (squared Mahalanobis) or KNN's dist2Threshold; ``learning_rate`` -1 = OpenCV's automatic rate;
    ``median`` = median filter size on the mask (0/1 = off)."""

    subtractor: str = "mog2"
    history: int = 500
    threshold: float | None = None  # None: OpenCV's default (16 for MOG2, 400 for KNN)
    learning_rate: float = -1.0
    median: int = 0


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
        return sub
    raise ConfigError(f"foreground subtractor {config.subtractor!r} is not one of {SUBTRACTORS}")


class Foreground:
    """Feed BGR uint8 frames in order; ``apply`` returns the boolean foreground mask and the
    current background image (float32 BGR, 0-255)."""

    def __init__(self, config: ForegroundConfig = ForegroundConfig()) -> None:
        self.config = config
        self._sub = make_subtractor(config, detect_shadows=False)

    def apply(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raw = self._sub.apply(frame, learningRate=self.config.learning_rate)
        if self.config.median > 1:
            raw = cv2.medianBlur(raw, self.config.median)
        background = self._sub.getBackgroundImage()
        if background is None or background.shape != frame.shape:
            background = frame
        return raw > 127, background.astype(np.float32)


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

"""Pupil trackers by method name: ``dt`` (double threshold + deformable template), ``ac``
(active contour particle filter), ``ac-em`` and ``ac-dt`` (with EM or template refinement)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from appliance.errors import ConfigError
from appliance.estimators.eye.detect import Detection, DTSettings, TemplateDetector
from appliance.estimators.eye.ellipse import Ellipse
from appliance.estimators.eye.greycheck import PupilGreyCheck
from appliance.estimators.eye.template import ShapePrior

METHODS = ("dt", "ac", "ac-em", "ac-dt")


class DTTracker:
    """Each frame from its own double-threshold start; with ``sequence`` the previous fit is
    tried first at full resolution (accepted when at least ``track_confidence`` sure and still
    near it), and is one more start of the search otherwise (the blob starts guard against
    saccades)."""

    def __init__(self, prior: ShapePrior | None = None, sequence: bool = False,
                 settings: DTSettings | None = None) -> None:
        self.detector = TemplateDetector(settings or DTSettings(), prior)
        self.sequence = sequence
        self.previous: Detection | None = None
        self.grey_check = PupilGreyCheck(self.detector.settings.track_confidence)

    def track(self, grey: np.ndarray) -> Detection:
        eye = self.detector.eye_image(grey)
        last = self.previous if self.sequence and self.previous is not None and self.previous.found else None
        last_ellipse = last.ellipse if last is not None else None
        followed = self._follow(eye, last_ellipse) if last_ellipse is not None else None
        steady = followed is not None and last_ellipse is not None and self._steady(followed, last_ellipse)
        detection = followed if steady else None
        if detection is None:
            detection = self.detector.detect_eye(eye, (last_ellipse,) if last_ellipse is not None else ())
            if followed is not None and followed.confidence > detection.confidence:
                detection = followed
        if self.sequence:
            detection = self.grey_check.check(detection)
        self.previous = detection
        return detection

    def _follow(self, eye, last: Ellipse) -> Detection | None:
        """The fit from the last ellipse, or None when it is unsure or moved off it."""
        detection = self.detector.final(eye, last)
        e = detection.ellipse
        if e is None or detection.confidence < self.detector.settings.track_confidence:
            return None
        near = math.hypot(e.cx - last.cx, e.cy - last.cy) < last.radius
        return detection if near and 0.7 < e.radius / max(last.radius, 1e-6) < 1.4 else None

    @staticmethod
    def _steady(detection: Detection, last: Ellipse) -> bool:
        """A followed fit that kept the pupil's size and stayed within half a radius is taken
        as it is; otherwise (the pupil moved far, the fit may hang between) the search runs too."""
        e = detection.ellipse
        assert e is not None
        moved = math.hypot(e.cx - last.cx, e.cy - last.cy)
        return moved < 0.5 * last.radius and 0.87 < e.radius / max(last.radius, 1e-6) < 1.15

    def reset(self) -> None:
        self.previous = None
        self.grey_check.reset()


def make_tracker(method: str, prior: ShapePrior | None = None, sequence: bool = False,
                 particles: int = 100, seed: int = 0, found_threshold: float | None = None):
    """A tracker with ``track(grey) -> Detection`` and ``reset()``."""
    settings = DTSettings()
    if found_threshold is not None:
        settings = replace(settings, found_threshold=found_threshold)
    if method == "dt":
        return DTTracker(prior, sequence, settings)
    if method in ("ac", "ac-em", "ac-dt"):
        from appliance.estimators.eye.contour import ContourTracker

        refine = {"ac": None, "ac-em": "em", "ac-dt": "dt"}[method]
        return ContourTracker(particles=particles, refine=refine, prior=prior, sequence=sequence,
                              seed=seed, settings=settings)
    raise ConfigError(f"unknown eye method {method!r}; known: {', '.join(METHODS)}")


def warm_up(tracker) -> None:
    """Track one small drawn eye and forget it: compiles (or loads from numba's cache) the
    kernels, so that the first real frame is not seconds late."""
    import cv2

    image = np.full((60, 80), 160, np.uint8)
    cv2.circle(image, (40, 30), 14, 90, -1)
    cv2.circle(image, (40, 30), 6, 30, -1)
    tracker.track(cv2.GaussianBlur(image, (0, 0), 1.0))
    tracker.reset()

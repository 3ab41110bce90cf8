"""Pupil trackers by method name: ``dt`` (double threshold + deformable template), ``ac``
(active contour particle filter), ``ac-em`` and ``ac-dt`` (with EM or template refinement)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from appliance.errors import ConfigError
from appliance.estimators.eye.detect import Detection, DTSettings, TemplateDetector, prepare
from appliance.estimators.eye.template import ShapePrior

METHODS = ("dt", "ac", "ac-em", "ac-dt")


class DTTracker:
    """Each frame from its own double-threshold start; with ``sequence`` the previous fit is
    one more start (the blob start still guards against fast saccades)."""

    def __init__(self, prior: ShapePrior | None = None, sequence: bool = False,
                 settings: DTSettings | None = None) -> None:
        self.detector = TemplateDetector(settings or DTSettings(), prior)
        self.sequence = sequence
        self.previous: Detection | None = None

    def track(self, grey: np.ndarray) -> Detection:
        prep = prepare(grey, compression=self.detector.settings.compression)
        extra = ()
        if self.sequence and self.previous is not None and self.previous.found:
            extra = (self.previous.ellipse,)
        detection = self.detector.detect_prepared(prep, extra)
        self.previous = detection
        return detection

    def reset(self) -> None:
        self.previous = None


def make_tracker(method: str, prior: ShapePrior | None = None, sequence: bool = False,
                 particles: int = 200, seed: int = 0, found_threshold: float | None = None):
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

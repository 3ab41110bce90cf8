"""A track's class from its silhouettes over time.

Any classifier with ``classify(mask) -> (label, distance)`` will do. ``classifier_named`` gives
the two the estimator and ``objects track`` offer: ``silhouette``, the exemplar model of
``shapes.classifier`` (the shipped one, or a file from ``fieldsense shapes train``), and ``size``,
which looks only at the silhouette's height-to-width ratio and how much of its box it fills.
``ClassVote`` sums each frame's vote, weighted 1 / (1 + distance).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

CLASSES = ("unknown", "person", "vehicle", "cyclist", "other")


class ShapeClassifier(Protocol):
    def classify(self, mask: np.ndarray) -> tuple[str, float]:
        """The label of a boolean silhouette and its distance to that class (0: typical)."""
        ...


# class -> (typical log(height / width), typical fill of the box)
_TYPICAL = {
    "person": (math.log(2.8), 0.70),
    "cyclist": (math.log(1.4), 0.50),
    "vehicle": (math.log(0.45), 0.80),
}
MIN_PIXELS = 12  # fewer: "other" (too small to say)


class SizeAspectClassifier:
    """Nearest typical (log aspect, fill) of person, cyclist and vehicle; "other" when tiny or
    far from all three (distance in log-aspect units, fill weighted 2)."""

    def __init__(self, far: float = 1.0) -> None:
        self.far = far

    def classify(self, mask: np.ndarray) -> tuple[str, float]:
        ys, xs = np.nonzero(mask)
        if len(ys) < MIN_PIXELS:
            return "other", self.far
        h, w = ys.max() - ys.min() + 1, xs.max() - xs.min() + 1
        aspect, fill = math.log(h / w), len(ys) / float(h * w)
        best, distance = "other", self.far
        for label, (typical_aspect, typical_fill) in _TYPICAL.items():
            d = math.hypot(aspect - typical_aspect, 2.0 * (fill - typical_fill))
            if d < distance:
                best, distance = label, d
        return best, distance


def classifier_named(name: str, model: str = "") -> ShapeClassifier:
    """``silhouette`` (``model``: a ``shapes train`` file; empty: the shipped model) or ``size``."""
    if name == "size":
        return SizeAspectClassifier()
    from appliance.estimators.objects.shapes.classifier import SilhouetteClassifier

    return SilhouetteClassifier.load(model) if model else SilhouetteClassifier.builtin()


class ClassVote:
    """Weighted votes of one track's silhouettes."""

    def __init__(self) -> None:
        self.votes: dict[str, float] = {}

    def add(self, label: str, distance: float) -> None:
        self.votes[label] = self.votes.get(label, 0.0) + 1.0 / (1.0 + max(distance, 0.0))

    @property
    def label(self) -> str:
        return max(self.votes, key=self.votes.__getitem__) if self.votes else "unknown"

    @property
    def code(self) -> int:
        label = self.label
        return CLASSES.index(label) if label in CLASSES else CLASSES.index("other")

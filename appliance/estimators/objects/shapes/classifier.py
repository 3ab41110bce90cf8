"""Silhouettes named by their nearest exemplars: the tracker's shape classes.

An exemplar is a training silhouette's contour (``HeightSettings.points`` points); a mask is
compared with every exemplar by height functions and dynamic programming (height.py) after a
cheap prefilter keeps the ``CANDIDATES`` exemplars nearest by the magnitudes of the Fourier
series of the centroid distance (invariant to rotation, start point and mirror). The label is the
nearest exemplar's, the distance its distance (dimensionless, 0 identical; the same scale as
``fieldsense shapes retrieve``). A track's class over time is ``classify_sequence``: the label
whose per-frame nearest distances have the lowest median.

Models are NumPy ``.npz`` files: the labels, the exemplar contours and the settings. The
built-in model (person, vehicle, cyclist, other) is trained from simulated silhouettes
(``make shapes-model``) and shipped in ``data/``.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from importlib import resources
from pathlib import Path

import numpy as np

from appliance.errors import InputError
from appliance.estimators.objects.shapes.contour import shape_contour
from appliance.estimators.objects.shapes.height import HeightDescriptor, HeightMatcher, HeightSettings

FORMAT = "fieldsense-silhouettes"
VERSION = 1
CANDIDATES = 32  # exemplars compared in full after the prefilter
HARMONICS = 16  # Fourier magnitudes of the centroid distance in the prefilter
BUILTIN = "builtin_model.npz"


def fourier_signature(contour: np.ndarray) -> np.ndarray:
    """Magnitudes of harmonics 1..HARMONICS of the centroid distance over its mean."""
    radius = np.hypot(*(contour - contour.mean(axis=0)).T)
    spectrum = np.abs(np.fft.rfft(radius / max(float(radius.mean()), 1e-9)))
    return spectrum[1 : HARMONICS + 1] / len(radius)


class SilhouetteClassifier:
    """Nearest-exemplar classifier of binary silhouettes."""

    def __init__(
        self, labels: list[str], contours: np.ndarray, settings: HeightSettings | None = None
    ) -> None:
        if len(labels) != len(contours) or not labels:
            raise InputError("a silhouette model needs one label per exemplar and at least one exemplar")
        self.settings = settings or HeightSettings()
        self.labels = list(labels)
        self.contours = np.asarray(contours, dtype=np.float32)
        self.matcher = HeightMatcher(self.settings)
        self.descriptors: list[HeightDescriptor] = [
            self.matcher.describe(c.astype(np.float64)) for c in self.contours
        ]
        self.signatures = np.stack([fourier_signature(c) for c in self.contours])

    @property
    def classes(self) -> list[str]:
        return sorted(set(self.labels))

    @classmethod
    def train(
        cls, examples: dict[str, list[np.ndarray]], settings: HeightSettings | None = None
    ) -> SilhouetteClassifier:
        """A model from masks by label; InputError naming the label and index of a bad mask."""
        settings = settings or HeightSettings()
        labels, contours = [], []
        for label, masks in sorted(examples.items()):
            for index, mask in enumerate(masks):
                try:
                    contours.append(shape_contour(np.asarray(mask), settings.points))
                except InputError as exc:
                    raise InputError(f"training silhouette {index} of {label!r}: {exc}") from None
                labels.append(label)
        return cls(labels, np.array(contours), settings)

    def save(self, path: str | Path) -> None:
        header = json.dumps({"format": FORMAT, "version": VERSION, "settings": asdict(self.settings)})
        with open(path, "wb") as stream:
            np.savez_compressed(
                stream, header=np.array(header), labels=np.array(self.labels), contours=self.contours
            )

    @classmethod
    def load(cls, path: str | Path) -> SilhouetteClassifier:
        try:
            with np.load(path, allow_pickle=False) as data:
                header = json.loads(str(data["header"]))
                labels = [str(x) for x in data["labels"]]
                contours = data["contours"]
        except (OSError, ValueError, KeyError) as exc:
            raise InputError(f"{path}: not a silhouette model ({exc})") from None
        if header.get("format") != FORMAT or header.get("version") != VERSION:
            raise InputError(f"{path}: not a version {VERSION} silhouette model")
        settings = HeightSettings(**header["settings"])
        if contours.ndim != 3 or contours.shape[1:] != (settings.points, 2):
            raise InputError(
                f"{path}: exemplar contours of shape {contours.shape}, expected (n, {settings.points}, 2)"
            )
        return cls(labels, contours, settings)

    @classmethod
    def builtin(cls) -> SilhouetteClassifier:
        """The shipped person / vehicle / cyclist / other model."""
        with resources.as_file(resources.files(__package__) / "data" / BUILTIN) as path:
            return cls.load(path)

    def _candidates(self, contour: np.ndarray) -> np.ndarray:
        if len(self.labels) <= CANDIDATES:
            return np.arange(len(self.labels))
        gap = np.abs(self.signatures - fourier_signature(contour)).sum(axis=1)
        return np.argsort(gap, kind="stable")[:CANDIDATES]

    def distances(self, mask: np.ndarray) -> dict[str, float]:
        """Nearest distance per label among the prefiltered exemplars (labels not reached: inf)."""
        contour = shape_contour(np.asarray(mask), self.settings.points)
        query = self.matcher.describe(contour)
        nearest = dict.fromkeys(self.classes, float("inf"))
        for index in self._candidates(contour):
            label = self.labels[index]
            nearest[label] = min(nearest[label], self.matcher.distance(query, self.descriptors[index]))
        return nearest

    def classify(self, mask: np.ndarray) -> tuple[str, float]:
        """(label, distance) of the nearest exemplar; InputError when the mask holds no shape."""
        nearest = self.distances(mask)
        label = min(nearest, key=lambda k: nearest[k])
        return label, nearest[label]

    def classify_sequence(self, masks: list[np.ndarray]) -> tuple[str, float]:
        """A track's label from its silhouettes: the lowest median of per-frame nearest distances."""
        if not masks:
            raise InputError("no silhouettes to classify")
        per_frame = [self.distances(m) for m in masks]
        medians = {label: float(np.median([d[label] for d in per_frame])) for label in self.classes}
        label = min(medians, key=lambda k: medians[k])
        return label, medians[label]

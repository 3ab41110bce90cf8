"""From a face to a person or a stranger: the face cropped and normalised, its feature, the
person models' scores and the stranger threshold.

Enrolment adds, besides each face, its mirror image and small shifts and scalings of both (a
face a few pixels off or a few per cent larger is the same person): the Fisher models then
learn the spread a person's face has under detection jitter instead of the five exact crops.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from appliance.estimators.visitor import face
from appliance.estimators.visitor.features import feature
from appliance.estimators.visitor.models import DEFAULT_FAR
from appliance.estimators.visitor.store import Enrolment

# (dx px, dy px, scale) of the enrolment variants, each also mirrored
JITTER = ((0, 0, 1.0), (2, 0, 1.0), (-2, 0, 1.0), (0, 2, 1.0), (0, -2, 1.0), (0, 0, 1.06), (0, 0, 0.94))
STRANGER = -1


def normalise(grey: np.ndarray) -> np.ndarray:
    """A face crop (grey, any size) as the canonical face: resized to ``face.ALIGNED_SIZE``."""
    if grey.ndim == 3:
        grey = cv2.cvtColor(grey, cv2.COLOR_BGR2GRAY)
    return cv2.resize(grey, face.ALIGNED_SIZE, interpolation=cv2.INTER_AREA)


def face_feature(crop: np.ndarray) -> np.ndarray:
    """The feature of one face crop."""
    return feature(normalise(crop))


def enrolment_features(crop: np.ndarray) -> np.ndarray:
    """The features of one enrolment face and its jittered, mirrored variants, (14, d)."""
    canonical = normalise(crop)
    h, w = canonical.shape
    rows = []
    for dx, dy, scale in JITTER:
        matrix = cv2.getRotationMatrix2D((w / 2.0, h / 2.0), 0.0, scale)
        matrix[:, 2] += (dx, dy)
        moved = cv2.warpAffine(canonical, matrix, (w, h), borderMode=cv2.BORDER_REPLICATE)
        rows += [feature(moved), feature(np.ascontiguousarray(moved[:, ::-1]))]
    return np.stack(rows)


@dataclass(frozen=True, slots=True)
class Answer:
    """Who a face is: ``person`` an index into the enrolled names or STRANGER; ``confidence``
    the probability that a stranger's face scores lower than this one (0-1)."""

    person: int
    confidence: float
    score: float


class Recognizer:
    """The enrolled people's models and the threshold for a target false-accept rate ``far``."""

    def __init__(self, enrolment: Enrolment, far: float = DEFAULT_FAR) -> None:
        self.names = enrolment.names
        self.models, self.rejection = enrolment.recogniser()
        self.far = far
        self.threshold = self.rejection.threshold(far)

    def identify(self, crop: np.ndarray) -> Answer:
        return self.identify_features(face_feature(crop)[None, :])[0]

    def identify_features(self, features: np.ndarray) -> list[Answer]:
        scores = self.models.score(features)
        best = scores.argmax(axis=1)
        answers = []
        for index, row in zip(best, scores, strict=True):
            score = float(row[index])
            person = int(index) if score >= self.threshold else STRANGER
            answers.append(Answer(person, self.rejection.confidence(score), score))
        return answers

    def label(self, answer: Answer) -> str:
        return "unknown" if answer.person == STRANGER else self.names[answer.person]

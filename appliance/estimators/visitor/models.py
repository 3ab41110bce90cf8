"""Individual discriminative models, one per enrolled person (after paper 09), and the
statistical rejection of strangers.

Each person's model is a one-dimensional Fisher projection that separates that person from
all other enrolled people: in the PCA space of the enrolled features, w_p = S_w^-1
(mu_p - mu_rest) with S_w the pooled within-person scatter (shrunk towards its mean variance),
scaled so the person's mean projects to +1 and the mean of the other people's means to -1. A
face scores max_p w_p . x; the best person claims it when that score clears the rejection
threshold.

The threshold comes from impostor scores: each enrolled person in turn is left out, the
models are rebuilt from the rest and score that person's faces, so every score is a stranger's
against models that never saw them. A normal fit to those scores gives the threshold for a
target false-accept rate (the share of strangers' faces a person claims), and a face's
confidence, the normal probability that a stranger scores lower.
"""

from __future__ import annotations

from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from appliance.errors import InputError

DEFAULT_FAR = 0.1  # target share of strangers' faces accepted; bench visitor's choice over all groups (docs)
SHRINK = 0.2  # weight of the mean variance in the within-person scatter (ridge)


@dataclass(frozen=True)
class PersonModels:
    """The enrolled people's projections: ``score(features)`` -> (n_faces, n_people)."""

    names: tuple[str, ...]
    mean: np.ndarray  # (d,) mean of all enrolled features
    directions: np.ndarray  # (d, n_people): projections folded through the PCA basis
    offsets: np.ndarray  # (n_people,)

    def score(self, features: np.ndarray) -> np.ndarray:
        return (np.atleast_2d(features) - self.mean) @ self.directions - self.offsets


def fit(features: np.ndarray, labels: np.ndarray, names: tuple[str, ...],
        shrink: float = SHRINK) -> PersonModels:
    """One-vs-rest Fisher models from ``features`` (n, d) whose row i belongs to person
    ``labels[i]`` (an index into ``names``). Needs two people or more."""
    if len(names) < 2:
        raise InputError("enrolment needs at least two people (each model is a person against the others)")
    mean, basis, z = _pca(features)
    directions, offsets = _fisher(z, labels, len(names), shrink)
    return PersonModels(tuple(names), mean, basis @ directions, offsets)


def impostor_scores(features: np.ndarray, labels: np.ndarray, people: int,
                    shrink: float = SHRINK) -> np.ndarray:
    """Each face's best score against the models of the other people, fitted without its
    person (leave one person out, in the PCA space of all faces); empty with fewer than three
    people (two are needed to fit)."""
    if people < 3:
        return np.empty(0)
    _, _, z = _pca(features)
    scores = []
    for p in range(people):
        others = labels != p
        relabel = np.cumsum(np.bincount(labels[others], minlength=people) > 0) - 1
        directions, offsets = _fisher(z[others], relabel[labels[others]], people - 1, shrink)
        scores.append((z[~others] @ directions - offsets).max(axis=1))
    return np.concatenate(scores)


def _pca(features: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, orthonormal basis (d, k) of the span of the centred rows, the rows in it), from
    the n x n Gram matrix (far fewer faces than feature dimensions)."""
    mean = features.mean(axis=0, dtype=np.float64)
    centred = features.astype(np.float64) - mean
    values, vectors = np.linalg.eigh(centred @ centred.T)
    keep = values > values[-1] * 1e-10
    basis = centred.T @ (vectors[:, keep] / np.sqrt(values[keep]))
    return mean, basis, centred @ basis


def _fisher(z: np.ndarray, labels: np.ndarray, people: int, shrink: float) -> tuple[np.ndarray, np.ndarray]:
    """Per person, the projection (columns, in z's space) taking their mean to +1 and the
    mean of the other people's means to -1, and its offsets."""
    k = z.shape[1]
    class_means = np.stack([z[labels == p].mean(axis=0) for p in range(people)])
    within = z - class_means[labels]
    scatter = within.T @ within / max(len(z) - people, 1)
    scatter = (1 - shrink) * scatter + shrink * np.trace(scatter) / k * np.eye(k)
    gaps = np.empty((k, people))
    mids = np.empty((k, people))
    for p in range(people):
        rest = np.delete(class_means, p, axis=0).mean(axis=0)
        gaps[:, p] = class_means[p] - rest
        mids[:, p] = (class_means[p] + rest) / 2.0
    directions = np.linalg.solve(scatter, gaps)
    directions *= 2.0 / np.maximum(np.einsum("kp,kp->p", directions, gaps), 1e-12)
    offsets = np.einsum("kp,kp->p", directions, mids)
    return directions, offsets


@dataclass(frozen=True)
class Rejection:
    """A normal fit (mean, std) of impostor scores: the threshold for a false-accept rate,
    and a score's confidence (the probability that a stranger scores lower)."""

    mean: float
    std: float

    @classmethod
    def from_scores(cls, scores: np.ndarray) -> Rejection:
        if len(scores) < 2:
            raise InputError("too few impostor scores to set the stranger threshold: "
                             "enrol three people or more")
        return cls(float(np.mean(scores)), max(float(np.std(scores, ddof=1)), 1e-6))

    def threshold(self, far: float) -> float:
        if not 0.0 < far < 1.0:
            raise InputError(f"false-accept rate {far}: must be between 0 and 1 (exclusive)")
        return self.mean + self.std * NormalDist().inv_cdf(1.0 - far)

    def confidence(self, score: float) -> float:
        return NormalDist(self.mean, self.std).cdf(score)

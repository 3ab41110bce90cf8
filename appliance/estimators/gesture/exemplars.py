"""Nearest-exemplar recognition (model version 3): dynamic time warping to every training gesture,
on trajectories freed of body size, position and extent, with a relative distance for ``unknown``.

A resampled gesture (samples x 10 columns, ``angles.FEATURE_NAMES``) becomes ``exemplar_features``:
the shoulder-relative elbow and wrist positions in the body frame (% of arm length: free of arm
length), centred on their mean over the gesture and scaled to a total spread of ``SPREAD`` (a small
and a large wave, or one made higher up, look alike), followed by their rate of change over t
times ``velocity`` / 5 (the direction of travel, which tells a throw from a swipe and a knock from
a wave). Resampling to t in [0, 1] removes the overall speed, the DTW band (dtaidistance,
Sakoe-Chiba, ``window`` samples) the rhythm.

The distance of a gesture to a class is the smallest DTW distance to the class's exemplars divided
by the norm of the gesture's own features: a relative misfit (0: identical, about 1: as far as from
standing still), comparable across gestures. The nearest class wins. Its novelty score is
d1 (d1 / d2) ^ ``contrast`` (d1, d2: the nearest and second-nearest class distances): far from
every class, or no nearer to the best than to the runner-up; past the threshold it is ``unknown``.

Training (``fit_exemplars``), all by leave-one-person-out over the training persons: ``velocity``
and ``window`` by accuracy; the confidence temperature by likelihood; then, leaving each pair of
classes out in turn, ``contrast`` by the share of the left-out pairs' gestures rejected when the
threshold sits at the (1 - ``known_loss``) quantile of the scores of correctly recognised gestures
of the other classes (Neyman-Pearson: at most ``known_loss`` of those lost to ``unknown``); the
threshold itself is that quantile over all classes.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass

import numpy as np

from appliance.errors import FieldsenseError
from appliance.estimators.gesture.calibration import fit_temperature

POSITIONS = slice(4, 10)  # elbow_x ... wrist_z in angles.FEATURE_NAMES
SPREAD = 50.0  # total spread the centred positions are scaled to (% of arm length)
SETTINGS_GRID = tuple({"velocity": v, "window": w} for v in (1.0, 2.0, 4.0) for w in (5, 10))
CONTRASTS = (0.0, 0.5, 1.0)


@dataclass(frozen=True, slots=True)
class ExemplarSettings:
    velocity: float = 2.0  # weight of the rate of change against the positions
    window: int = 10  # DTW band, samples of the t grid
    known_loss: float = 0.04  # share of correctly recognised left-out gestures the threshold may reject
    contrast: float = 0.5  # exponent of d1 / d2 in the novelty score

    def __post_init__(self) -> None:
        if not 0.0 <= self.velocity <= 100.0:
            raise ValueError(f"velocity {self.velocity} is not in [0, 100]")
        if not 1 <= self.window <= 1000:
            raise ValueError(f"window {self.window} is not in [1, 1000]")
        if not 0.0 < self.known_loss < 1.0:
            raise ValueError(f"known_loss {self.known_loss} is not in (0, 1)")
        if not 0.0 <= self.contrast <= 4.0:
            raise ValueError(f"contrast {self.contrast} is not in [0, 4]")


def novelty(distances: np.ndarray, contrast: float) -> np.ndarray:
    """(..., k) class distances -> (...) d1 (d1 / d2) ^ contrast (d1 alone with one class)."""
    d = np.sort(np.asarray(distances, float), axis=-1)
    if d.shape[-1] < 2 or contrast == 0.0:
        return d[..., 0]
    return d[..., 0] * (d[..., 0] / np.maximum(d[..., 1], 1e-12)) ** contrast


def position_features(positions: np.ndarray, velocity: float) -> np.ndarray:
    """(..., samples, 6) shoulder-relative elbow and wrist positions -> (..., samples, 12)."""
    x = np.asarray(positions, float)
    x = x - x.mean(axis=-2, keepdims=True)
    spread = np.sqrt(x.var(axis=-2).sum(axis=-1))[..., None, None]
    x = x * (SPREAD / (spread + 1.0))
    rate = np.gradient(x, axis=-2) * (x.shape[-2] - 1) * velocity / 5.0
    return np.concatenate([x, rate], axis=-1)


def exemplar_features(resampled: np.ndarray, velocity: float) -> np.ndarray:
    """(..., samples, 10) resampled features -> (..., samples, 12) exemplar features."""
    resampled = np.asarray(resampled, float)
    if resampled.shape[-1] != 10:
        raise FieldsenseError(f"exemplar features need 10 feature columns, got {resampled.shape[-1]}")
    return position_features(resampled[..., POSITIONS], velocity)


def _series(features: np.ndarray) -> list[np.ndarray]:
    return [np.ascontiguousarray(f, dtype=np.double) for f in features]


def relative_distances(features: np.ndarray, window: int) -> np.ndarray:
    """(m, samples, 12) -> (m, m) DTW distance of each row's gesture to each column's, divided by
    the row gesture's norm."""
    from dtaidistance import dtw_ndim

    matrix = np.asarray(dtw_ndim.distance_matrix(_series(features), window=window, use_c=True), float)
    norms = np.linalg.norm(np.asarray(features).reshape(len(features), -1), axis=1)
    return matrix / np.maximum(norms, 1e-9)[:, None]


class Exemplars:
    """Training gestures (their six position columns on the t grid), their labels, the settings,
    and the calibrated threshold and temperature."""

    def __init__(self, positions: np.ndarray, labels: list[str], settings: ExemplarSettings,
                 threshold: float = float("inf"), temperature: float = 1.0) -> None:
        self.positions = np.asarray(positions, float)
        self.labels = np.asarray(labels)
        if self.positions.ndim != 3 or self.positions.shape[-1] != 6 or len(self.positions) != len(labels):
            raise FieldsenseError(f"exemplars: expected (m, samples, 6) positions and m labels, got "
                                  f"{self.positions.shape} and {len(labels)}")
        self.settings, self.threshold, self.temperature = settings, threshold, temperature
        self.classes = tuple(sorted(set(self.labels.tolist())))
        self._index = {c: np.flatnonzero(self.labels == c) for c in self.classes}
        self._features = np.ascontiguousarray(position_features(self.positions, settings.velocity))

    def distances(self, resampled: np.ndarray) -> dict[str, float]:
        """A (samples, 10) resampled gesture -> {class: relative distance}."""
        from dtaidistance import dtw_ndim

        query = exemplar_features(resampled, self.settings.velocity)
        if query.shape != self._features.shape[1:]:
            raise FieldsenseError(f"exemplars: a gesture of {query.shape[0]} samples against "
                                  f"{self._features.shape[1]}")
        n = len(self._features)
        stack = np.empty((n + 1, *query.shape))  # one array: no per-series conversion in dtaidistance
        stack[0], stack[1:] = query, self._features
        d = np.asarray(dtw_ndim.distance_matrix(stack, window=self.settings.window, use_c=True,
                                                block=((0, 1), (1, n + 1)), compact=True), float)
        d /= max(float(np.linalg.norm(query)), 1e-9)
        return {c: float(d[idx].min()) for c, idx in self._index.items()}

    def novelty(self, distances: dict[str, float]) -> float:
        return float(novelty(np.array(list(distances.values())), self.settings.contrast))

    def to_dict(self) -> dict:
        return {"settings": asdict(self.settings), "threshold": self.threshold,
                "temperature": self.temperature, "labels": self.labels.tolist(),
                "positions": self.positions.round(2).tolist()}

    @classmethod
    def from_dict(cls, raw: dict) -> Exemplars:
        return cls(np.array(raw["positions"], float), list(raw["labels"]),
                   ExemplarSettings(**raw["settings"]), float(raw["threshold"]), float(raw["temperature"]))


# -- training: settings, temperature and threshold from left-out persons ----------------------------
def left_out(relative: np.ndarray, labels: np.ndarray, groups: np.ndarray,
             classes: tuple[str, ...]) -> np.ndarray:
    """(m, k) distance of each instance to each class over the instances of the other groups
    (of the other instances when there is only one group; inf when a class has none there)."""
    if len(set(groups.tolist())) > 1:
        others = groups[:, None] != groups[None, :]
    else:
        others = ~np.eye(len(labels), dtype=bool)
    out = np.full((len(labels), len(classes)), np.inf)
    for k, c in enumerate(classes):
        masked = np.where(others & (labels == c)[None, :], relative, np.inf)
        out[:, k] = masked.min(axis=1)
    return out


@dataclass(frozen=True, slots=True)
class LeftOut:
    """Left-out distances (m, k) to the classes, with the instances' true labels."""

    distances: np.ndarray
    labels: np.ndarray
    classes: tuple[str, ...]

    def accuracy(self) -> float:
        return float(np.mean(np.array(self.classes)[self.distances.argmin(axis=1)] == self.labels))

    def held(self) -> list[tuple[str, dict[str, float]]]:
        return [(str(label), dict(zip(self.classes, map(float, row), strict=True)))
                for label, row in zip(self.labels, self.distances, strict=True) if np.isfinite(row).all()]


def left_out_distances(positions: np.ndarray, labels: list[str], groups: list[str],
                       settings: ExemplarSettings) -> LeftOut:
    labels_a = np.asarray(labels)
    relative = relative_distances(position_features(positions, settings.velocity), settings.window)
    classes = tuple(sorted(set(labels)))
    return LeftOut(left_out(relative, labels_a, np.asarray(groups), classes), labels_a, classes)


def known_threshold(held: LeftOut, known_loss: float, contrast: float = 0.0) -> float:
    """The (1 - known_loss) quantile of the novelty of correctly recognised left-out gestures."""
    right = np.array(held.classes)[held.distances.argmin(axis=1)] == held.labels
    scores = novelty(held.distances[right], contrast)
    scores = scores[np.isfinite(scores)]
    return float(np.quantile(scores, 1.0 - known_loss)) if len(scores) else float("inf")


def open_set_scores(held: LeftOut, contrast: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Leaving each pair of classes out in turn: the novelty of every known gesture and whether
    its nearest remaining class is right, and the novelty of every gesture of the left-out pair."""
    known, right, novel = [], [], []
    names = np.array(held.classes)
    for pair in itertools.combinations(range(len(names)), 2):
        keep = np.setdiff1d(np.arange(len(names)), pair)
        d = held.distances[:, keep]
        score = novelty(d, contrast)
        out = np.isin(held.labels, names[list(pair)])
        known += list(score[~out])
        right += list(names[keep][d.argmin(axis=1)][~out] == held.labels[~out])
        novel += list(score[out])
    return np.array(known), np.array(right, bool), np.array(novel)


def open_set_rejection(held: LeftOut, contrast: float, known_loss: float) -> float:
    """Share of left-out pairs' gestures rejected at the threshold that loses ``known_loss`` of
    the correctly recognised others (``open_set_scores``); 0 with fewer than 4 classes."""
    if len(held.classes) < 4:
        return 0.0
    known, right, novel = open_set_scores(held, contrast)
    scores = known[right & np.isfinite(known)]
    if not len(scores):
        return 0.0
    return float(np.mean(novel > np.quantile(scores, 1.0 - known_loss)))


def fit_exemplars(positions: np.ndarray, labels: list[str], groups: list[str],
                  settings: ExemplarSettings | None = None,
                  grid: tuple[dict, ...] = SETTINGS_GRID,
                  contrasts: tuple[float, ...] = CONTRASTS) -> tuple[Exemplars, LeftOut]:
    """Training gestures -> calibrated exemplars and the left-out distances of the chosen settings
    (velocity and window from ``grid`` by left-out accuracy, contrast from ``contrasts`` by left-out
    open-set rejection, first on ties; empty: as in ``settings``)."""
    settings = settings or ExemplarSettings()
    if len(set(labels)) < 2:
        raise FieldsenseError("a gesture model needs at least two classes")
    best: tuple[float, ExemplarSettings, LeftOut] | None = None
    for entry in grid or ({},):
        trial = _replace(settings, entry)
        held = left_out_distances(positions, labels, groups, trial)
        if best is None or held.accuracy() > best[0]:
            best = (held.accuracy(), trial, held)
    _, chosen, held = best
    contrast = max(contrasts, key=lambda c: open_set_rejection(held, c, chosen.known_loss)) if contrasts \
        else chosen.contrast
    chosen = _replace(chosen, {"contrast": contrast})
    exemplars = Exemplars(positions, labels, chosen, known_threshold(held, chosen.known_loss, contrast),
                          fit_temperature(held.held()))
    return exemplars, held


def _replace(settings: ExemplarSettings, entry: dict) -> ExemplarSettings:
    return ExemplarSettings(**{**asdict(settings), **entry})

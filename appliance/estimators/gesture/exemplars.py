"""Nearest-exemplar recognition (model version 4; version 3 files still load): dynamic time warping
to every training gesture, on trajectories freed of body size, position and extent, with a relative
distance for ``unknown``.

A resampled gesture (samples x 10 columns, ``angles.FEATURE_NAMES``) gives two shape trajectories
(``shape_features``): the shoulder-relative elbow and wrist positions in the body frame (% of arm
length: free of arm length) and the four arm angles, each centred on its mean over the gesture and
scaled to a total spread of ``SPREAD`` (a small and a large wave, or one made higher up, look
alike), followed by its rate of change over t times ``velocity`` / 5 (the direction of travel,
which tells a throw from a swipe and a knock from a wave). Resampling to t in [0, 1] removes the
overall speed, the DTW band (dtaidistance, Sakoe-Chiba, ``window`` samples) the rhythm.

The distance of a gesture to an exemplar is the multi-dimensional DTW distance of the position
trajectories divided by the norm of the gesture's own (a relative misfit: 0 identical, about 1 as
far as from standing still), plus ``angles`` x the same for the angle trajectories (the forearm
twist the positions do not show), plus ``posture`` x the same for the four angles as measured, not
centred or scaled (where the arm works: a wave overhead against one in front, a punch against a
throw; angles are free of body size). A class's distance is the mean over its ``nearest`` closest
exemplars (one odd repetition does not make a class near). The nearest class wins. Its novelty
score is d1 (d1 / dr) ^ ``contrast`` (d1: the nearest class's distance, dr: that of the class
ranked ``reference``): far from every class, or no nearer to the best than to the others; past
the threshold it is ``unknown``. With ``tangent`` > 0 the novelty's class distances add ``tangent``
x the relative DTW distance of the direction of travel (``tangent_features``: the elbow's and the
wrist's unit tangents, free of speed), which keeps the corners a shape-and-rate distance lets the
warping smooth away (a triangle against a circle); the decision stays on the distances above.

Training (``fit_exemplars``): ``velocity`` 1, ``window`` 10, ``tangent`` 1 and ``contrast`` 0.5
are fixed (chosen by leave-one-subject-out over two real sets together; three or four training
persons choose them by chance). Only when asked: ``velocity`` and ``window`` over a grid by
leave-one-person-out accuracy, then, leaving each pair of classes out in turn, ``tangent`` and
``contrast`` together by the share of the left-out pairs' gestures rejected at the threshold the
rule below sets on the other classes' scores. The confidence temperature by likelihood.

The threshold (``Calibration``) is a split-conformal quantile: the novelty scores of every known
gesture scored by a model trained without its person are the nonconformity scores of people the fit
never saw; the threshold is their ceil((n + 1)(1 - ``false_reject``))-th smallest, so a known
gesture of a new person exchangeable with those is answered ``unknown`` with probability at most
``false_reject``. The scores are pooled over classes (per class, a 2 % target would need about 50
trials of each class). The model file keeps the sorted scores, so the threshold can be re-set at
another rate without retraining (``Calibration.threshold_at``).

With the gestures' ``body`` motion (``segment.body_motion``: the torso's path over the wrist's),
the nonconformity score is max(novelty / m_n, body / m_b), m_n and m_b the medians of the two
over the calibration gestures (m_b at least ``BODY_FLOOR``): a gesture is novel when its shape is
far from every class or when the body moved with it (bending, kicking, stepping), and one
conformal quantile of the combined score keeps the false-rejection target for both.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass

import numpy as np

from appliance.errors import FieldsenseError
from appliance.estimators.gesture.calibration import fit_temperature

ANGLES = slice(0, 4)  # shoulder_lift ... elbow in angles.FEATURE_NAMES
POSITIONS = slice(4, 10)  # elbow_x ... wrist_z
SPREAD = 50.0  # total spread a centred trajectory is scaled to (% of arm length or deg)
SETTINGS_GRID = tuple({"velocity": v, "window": w} for v in (1.0, 2.0, 4.0) for w in (5, 10))  # ``auto``
CONTRASTS = (0.0, 0.5, 1.0, 2.0)
TANGENTS = (0.0, 0.5, 1.0)  # weights of the direction of travel in the novelty searched in training
VERSION_3 = {"angles": 0.0, "nearest": 1, "reference": 2, "tangent": 0.0, "posture": 0.0}  # v3 decided so
BEFORE_POSTURE = {"posture": 0.0, "tangent": 0.0}  # what files without these keys decided with


@dataclass(frozen=True, slots=True)
class ExemplarSettings:
    velocity: float = 1.0  # weight of the rate of change against the shape
    window: int = 10  # DTW band, samples of the t grid
    false_reject: float = 0.02  # target share of known gestures of new people answered unknown
    contrast: float = 0.5  # exponent of d1 / dr in the novelty score
    angles: float = 0.5  # weight of the angle trajectories' relative distance
    nearest: int = 3  # a class's distance: mean over this many of its closest exemplars
    reference: int = 3  # rank of the class the nearest one is contrasted with (2: the runner-up)
    tangent: float = 1.0  # weight of the direction-of-travel distance in the novelty (0: none)
    posture: float = 0.5  # weight of the arm angles as measured (not centred): where the arm works

    def __post_init__(self) -> None:
        if not 0.0 <= self.velocity <= 100.0:
            raise ValueError(f"velocity {self.velocity} is not in [0, 100]")
        if not 1 <= self.window <= 1000:
            raise ValueError(f"window {self.window} is not in [1, 1000]")
        if not 0.0 < self.false_reject < 1.0:
            raise ValueError(f"false_reject {self.false_reject} is not in (0, 1)")
        if not 0.0 <= self.contrast <= 4.0:
            raise ValueError(f"contrast {self.contrast} is not in [0, 4]")
        if not 0.0 <= self.angles <= 10.0:
            raise ValueError(f"angles {self.angles} is not in [0, 10]")
        if not 1 <= self.nearest <= 100:
            raise ValueError(f"nearest {self.nearest} is not in [1, 100]")
        if not 2 <= self.reference <= 100:
            raise ValueError(f"reference {self.reference} is not in [2, 100]")
        if not 0.0 <= self.tangent <= 10.0:
            raise ValueError(f"tangent {self.tangent} is not in [0, 10]")
        if not 0.0 <= self.posture <= 10.0:
            raise ValueError(f"posture {self.posture} is not in [0, 10]")


def novelty(distances: np.ndarray, contrast: float, reference: int = 2,
            scored: np.ndarray | None = None) -> np.ndarray:
    """(..., k) class distances -> (...) d1 (d1 / dr) ^ contrast, dr the ``reference``-th smallest
    (the largest when there are fewer classes; d1 alone with one class). ``scored``: other (..., k)
    class distances the score is taken on (the novelty's, with the direction of travel), d1 that
    of the class nearest by ``distances``."""
    d = np.asarray(distances, float)
    if scored is None:
        d = np.sort(d, axis=-1)
        first = d[..., 0]
    else:
        first = np.take_along_axis(np.asarray(scored, float), d.argmin(axis=-1)[..., None], axis=-1)[..., 0]
        d = np.sort(np.asarray(scored, float), axis=-1)
    if d.shape[-1] < 2 or contrast == 0.0:
        return first
    ref = d[..., min(reference, d.shape[-1]) - 1]
    return first * (first / np.maximum(ref, 1e-12)) ** contrast


def shape_features(trajectory: np.ndarray, velocity: float) -> np.ndarray:
    """(..., samples, c) trajectory -> (..., samples, 2c): centred, scaled to a total spread of
    ``SPREAD``, then its rate of change over t x ``velocity`` / 5."""
    x = np.asarray(trajectory, float)
    x = x - x.mean(axis=-2, keepdims=True)
    spread = np.sqrt(x.var(axis=-2).sum(axis=-1))[..., None, None]
    x = x * (SPREAD / (spread + 1.0))
    rate = np.gradient(x, axis=-2) * (x.shape[-2] - 1) * velocity / 5.0
    return np.concatenate([x, rate], axis=-1)


position_features = shape_features  # (..., samples, 6) elbow and wrist -> (..., samples, 12)


def exemplar_features(resampled: np.ndarray, velocity: float) -> tuple[np.ndarray, np.ndarray]:
    """(..., samples, 10) resampled features -> position (..., samples, 12) and angle
    (..., samples, 8) shape features."""
    resampled = np.asarray(resampled, float)
    if resampled.shape[-1] != 10:
        raise FieldsenseError(f"exemplar features need 10 feature columns, got {resampled.shape[-1]}")
    return (shape_features(resampled[..., POSITIONS], velocity),
            shape_features(resampled[..., ANGLES], velocity))


def tangent_features(resampled: np.ndarray) -> np.ndarray:
    """(..., samples, 10) resampled features -> (..., samples, 6): the elbow's and the wrist's
    direction of travel over t (unit vectors; where the arm stops, shrunk toward 0 by a floor of
    1e-3 x the gesture's mean speed)."""
    rate = np.gradient(np.asarray(resampled, float)[..., POSITIONS], axis=-2)
    parts = []
    for joint in (slice(0, 3), slice(3, 6)):
        speed = np.linalg.norm(rate[..., joint], axis=-1, keepdims=True)
        parts.append(rate[..., joint] / (speed + 1e-3 * speed.mean(axis=-2, keepdims=True) + 1e-12))
    return np.concatenate(parts, axis=-1)


def tangent_distances(resampled: np.ndarray, window: int) -> np.ndarray:
    """(m, samples, 10) -> (m, m) relative DTW distance of the directions of travel."""
    return _relative_matrix(tangent_features(resampled), window)


def _relative_matrix(features: np.ndarray, window: int) -> np.ndarray:
    from dtaidistance import dtw_ndim

    series = [np.ascontiguousarray(f, dtype=np.double) for f in features]
    matrix = np.asarray(dtw_ndim.distance_matrix(series, window=window, use_c=True), float)
    norms = np.linalg.norm(np.asarray(features).reshape(len(features), -1), axis=1)
    return matrix / np.maximum(norms, 1e-9)[:, None]


def channel_distances(resampled: np.ndarray, settings: ExemplarSettings) -> tuple[np.ndarray, np.ndarray]:
    """(m, samples, 10) -> the (m, m) relative distances of the position and of the angle
    trajectories, each row's gesture to each column's."""
    positions, angles = exemplar_features(resampled, settings.velocity)
    return _relative_matrix(positions, settings.window), _relative_matrix(angles, settings.window)


def relative_distances(resampled: np.ndarray, settings: ExemplarSettings) -> np.ndarray:
    """(m, samples, 10) -> (m, m) relative distance of each row's gesture to each column's:
    positions + ``angles`` x the centred angles + ``posture`` x the angles as measured."""
    out = shape_distances(resampled, settings)
    if settings.posture:
        out = out + settings.posture * posture_distances(resampled, settings.window)
    return out


def shape_distances(resampled: np.ndarray, settings: ExemplarSettings) -> np.ndarray:
    """(m, samples, 10) -> (m, m) positions + ``angles`` x the centred angles (no posture)."""
    if not settings.angles:
        positions, _ = exemplar_features(resampled, settings.velocity)
        return _relative_matrix(positions, settings.window)
    positions, angles = channel_distances(resampled, settings)
    return positions + settings.angles * angles


def posture_distances(resampled: np.ndarray, window: int) -> np.ndarray:
    """(m, samples, 10) -> (m, m) relative DTW distance of the four angles as measured."""
    return _relative_matrix(np.asarray(resampled, float)[..., ANGLES], window)


def _query_distances(query: np.ndarray, library: np.ndarray, window: int) -> np.ndarray:
    """Relative DTW distance of a (samples, c) query to each of (n, samples, c) gestures."""
    from dtaidistance import dtw_ndim

    n = len(library)
    stack = np.empty((n + 1, *query.shape))  # one array: no per-series conversion in dtaidistance
    stack[0], stack[1:] = query, library
    d = np.asarray(dtw_ndim.distance_matrix(stack, window=window, use_c=True,
                                            block=((0, 1), (1, n + 1)), compact=True), float)
    return d / max(float(np.linalg.norm(query)), 1e-9)


def nearest_mean(distances: np.ndarray, nearest: int) -> np.ndarray:
    """(..., n) distances to one class's exemplars -> (...) mean of the ``nearest`` smallest finite
    ones (fewer when there are fewer; inf when there are none)."""
    d = np.sort(np.asarray(distances, float), axis=-1)[..., :nearest]
    finite = np.isfinite(d)
    total = np.where(finite, d, 0.0).sum(axis=-1)
    count = finite.sum(axis=-1)
    return np.where(count > 0, total / np.maximum(count, 1), np.inf)


def conformal_threshold(scores: np.ndarray, false_reject: float) -> float:
    """The split-conformal threshold of nonconformity ``scores`` (finite ones) at a target
    false-rejection rate: their ceil((n + 1)(1 - rate))-th smallest; inf when there are too few
    scores for the rate (n < 1 / rate - 1) or none."""
    s = np.sort(np.asarray(scores, float)[np.isfinite(scores)])
    rank = int(np.ceil((len(s) + 1) * (1.0 - false_reject)))
    return float(s[rank - 1]) if 1 <= rank <= len(s) else float("inf")


@dataclass(frozen=True, slots=True)
class Calibration:
    """How the ``unknown`` threshold was set: the sorted leave-one-person-out novelty scores of the
    known training gestures (``scores``), from how many ``persons``, and the target rate."""

    scores: tuple[float, ...]
    persons: int
    false_reject: float
    method: str = "split-conformal, pooled over classes, leave-one-person-out novelty scores"
    novelty_scale: float | None = None  # with body_scale: scores are max(novelty / this, body / that)
    body_scale: float | None = None

    def score(self, novelty_score: float, body: float) -> float:
        """The nonconformity score of a gesture from its novelty and body motion."""
        if self.novelty_scale is None or self.body_scale is None:
            return novelty_score
        return max(novelty_score / self.novelty_scale, body / self.body_scale)

    @property
    def threshold(self) -> float:
        return self.threshold_at(self.false_reject)

    def threshold_at(self, false_reject: float) -> float:
        return conformal_threshold(np.array(self.scores), false_reject)

    def at_rate(self, false_reject: float) -> Calibration:
        return Calibration(self.scores, self.persons, false_reject, self.method, self.novelty_scale,
                           self.body_scale)

    def to_dict(self) -> dict:
        raw = {"method": self.method, "false_reject": self.false_reject, "persons": self.persons,
               "n": len(self.scores), "threshold": self.threshold,
               "scores": [round(v, 5) for v in self.scores]}
        if self.novelty_scale is not None:
            raw.update(novelty_scale=self.novelty_scale, body_scale=self.body_scale)
        return raw

    @classmethod
    def from_dict(cls, raw: dict) -> Calibration:
        scores = tuple(sorted(float(v) for v in raw["scores"]))
        scales = [None if raw.get(k) is None else float(raw[k]) for k in ("novelty_scale", "body_scale")]
        return cls(scores, int(raw["persons"]), float(raw["false_reject"]), str(raw["method"]), *scales)


BODY_FLOOR = 0.1  # body motion scale at least: a torso path a tenth of the hand's counts as a still body
BODY_METHOD = ("split-conformal, pooled over classes, on max(novelty / median, body motion / median) "
               "of leave-one-person-out novelty scores and the gestures' body motion")


def calibrate(novelty_scores: np.ndarray, body: np.ndarray | None, persons: int,
              false_reject: float) -> Calibration:
    """The calibration of known gestures' left-out novelty scores (and their body motion when any
    is known: the combined score, ``Calibration.score``)."""
    n = np.asarray(novelty_scores, float)
    if body is None or not np.any(np.asarray(body, float) > 0):
        return Calibration(tuple(np.sort(n)), persons, false_reject)
    b = np.asarray(body, float)
    novelty_scale = max(float(np.median(n[np.isfinite(n)])), 1e-9)
    body_scale = max(float(np.median(b)), BODY_FLOOR)
    scores = np.maximum(n / novelty_scale, b / body_scale)
    return Calibration(tuple(np.sort(scores)), persons, false_reject, BODY_METHOD, novelty_scale, body_scale)


class Exemplars:
    """Training gestures (their six position and four angle columns on the t grid), their labels,
    the settings, and the calibrated threshold and temperature."""

    def __init__(self, resampled: np.ndarray, labels: list[str], settings: ExemplarSettings,
                 threshold: float = float("inf"), temperature: float = 1.0,
                 calibration: Calibration | None = None) -> None:
        self.resampled = np.asarray(resampled, float)
        self.labels = np.asarray(labels)
        if self.resampled.ndim != 3 or self.resampled.shape[-1] != 10 or len(self.resampled) != len(labels):
            raise FieldsenseError(f"exemplars: expected (m, samples, 10) features and m labels, got "
                                  f"{self.resampled.shape} and {len(labels)}")
        self.settings, self.threshold, self.temperature = settings, threshold, temperature
        self.calibration = calibration  # None: a file written before the conformal threshold
        self.classes = tuple(sorted(set(self.labels.tolist())))
        self._index = {c: np.flatnonzero(self.labels == c) for c in self.classes}
        positions, angles = exemplar_features(self.resampled, settings.velocity)
        self._positions = np.ascontiguousarray(positions)
        self._angles = np.ascontiguousarray(angles)
        self._posture = np.ascontiguousarray(self.resampled[..., ANGLES])
        self._tangents = (np.ascontiguousarray(tangent_features(self.resampled)) if settings.tangent
                          else None)

    @property
    def positions(self) -> np.ndarray:
        return self.resampled[..., POSITIONS]

    def set_false_reject(self, false_reject: float) -> None:
        """Re-set the threshold from the stored calibration scores at another target rate."""
        if self.calibration is None:
            raise FieldsenseError("this model file holds no calibration scores (written before the "
                                  "conformal threshold): retrain it to set false_reject")
        self.calibration = self.calibration.at_rate(false_reject)
        self.settings = _replace(self.settings, {"false_reject": false_reject})
        self.threshold = self.calibration.threshold

    def distances(self, resampled: np.ndarray) -> dict[str, float]:
        """A (samples, 10) resampled gesture -> {class: relative distance}."""
        return self.recognise(resampled)[0]

    def recognise(self, resampled: np.ndarray, body: float = 0.0) -> tuple[dict[str, float], float]:
        """A (samples, 10) resampled gesture and its body motion -> ({class: relative distance},
        nonconformity score: ``Calibration.score``). The decision's distances hold the posture; the
        novelty's do not, and add the direction of travel (where the arm works says which known
        gesture it is, not whether it is one)."""
        s = self.settings
        shape = self._shape_distances(resampled)
        d = shape
        if s.posture:
            measured = np.ascontiguousarray(np.asarray(resampled, float)[:, ANGLES])
            d = shape + s.posture * _query_distances(measured, self._posture, s.window)
        classes = np.array([nearest_mean(d[idx], s.nearest) for idx in self._index.values()])
        if s.contrast == 0.0 or len(classes) < 2:  # the novelty is the nearest class's alone
            idx = list(self._index.values())[int(np.argmin(classes))]
            score = float(nearest_mean(self._scored(resampled, shape, idx), s.nearest))
        else:
            scored = self._scored(resampled, shape, slice(None))
            others = np.array([nearest_mean(scored[idx], s.nearest) for idx in self._index.values()])
            score = float(novelty(classes, s.contrast, s.reference, others))
        if self.calibration is not None:
            score = self.calibration.score(score, body)
        return dict(zip(self.classes, map(float, classes), strict=True)), score

    def _scored(self, resampled: np.ndarray, shape: np.ndarray, rows: np.ndarray | slice) -> np.ndarray:
        """The novelty's distances to the exemplars ``rows``: the shape's plus ``tangent`` x the
        direction of travel (computed for those exemplars only)."""
        if self._tangents is None:
            return shape[rows]
        travel = _query_distances(tangent_features(resampled), self._tangents[rows], self.settings.window)
        return shape[rows] + self.settings.tangent * travel

    def _shape_distances(self, resampled: np.ndarray) -> np.ndarray:
        """(n,) relative distance of a gesture to each exemplar: positions + ``angles`` x angles."""
        s = self.settings
        positions, angles = exemplar_features(resampled, s.velocity)
        if positions.shape != self._positions.shape[1:]:
            raise FieldsenseError(f"exemplars: a gesture of {positions.shape[0]} samples against "
                                  f"{self._positions.shape[1]}")
        d = _query_distances(positions, self._positions, s.window)
        if s.angles:
            d += s.angles * _query_distances(angles, self._angles, s.window)
        return d

    def to_dict(self) -> dict:
        raw = {"settings": asdict(self.settings), "threshold": self.threshold,
               "temperature": self.temperature, "labels": self.labels.tolist(),
               "positions": self.resampled[..., POSITIONS].round(2).tolist(),
               "angles": self.resampled[..., ANGLES].round(2).tolist()}
        if self.calibration is not None:
            raw["calibration"] = self.calibration.to_dict()
        return raw

    @classmethod
    def from_dict(cls, raw: dict, version: int = 4) -> Exemplars:
        """A version 4 (or, deciding as before by positions alone, version 3) ``exemplars`` entry."""
        positions = np.array(raw["positions"], float)
        settings = dict(raw["settings"])
        if "known_loss" in settings:  # files from before the conformal threshold
            settings["false_reject"] = settings.pop("known_loss")
        settings = {**BEFORE_POSTURE, **settings}
        if version == 3:
            settings.update(VERSION_3)
            angles = np.zeros((*positions.shape[:-1], 4))
        else:
            angles = np.array(raw["angles"], float)
        if angles.shape[:-1] != positions.shape[:-1] or positions.ndim != 3:
            raise FieldsenseError(f"exemplars: angles {angles.shape} do not match positions "
                                  f"{positions.shape}")
        calibration = Calibration.from_dict(raw["calibration"]) if "calibration" in raw else None
        return cls(np.concatenate([angles, positions], axis=-1), list(raw["labels"]),
                   ExemplarSettings(**settings), float(raw["threshold"]), float(raw["temperature"]),
                   calibration)


# -- training: settings, temperature and threshold from left-out persons ----------------------------
def left_out(relative: np.ndarray, labels: np.ndarray, groups: np.ndarray,
             classes: tuple[str, ...], nearest: int = 1) -> np.ndarray:
    """(m, k) distance of each instance to each class (mean over its ``nearest`` closest exemplars)
    over the instances of the other groups (of the other instances when there is only one group;
    inf when a class has none there)."""
    if len(set(groups.tolist())) > 1:
        others = groups[:, None] != groups[None, :]
    else:
        others = ~np.eye(len(labels), dtype=bool)
    out = np.full((len(labels), len(classes)), np.inf)
    for k, c in enumerate(classes):
        masked = np.where(others & (labels == c)[None, :], relative, np.inf)
        out[:, k] = nearest_mean(masked, nearest)
    return out


@dataclass(frozen=True, slots=True)
class LeftOut:
    """Left-out distances (m, k) to the classes, with the instances' true labels, and the
    novelty's class distances when they differ (``scored``: without the posture, with the
    direction of travel)."""

    distances: np.ndarray
    labels: np.ndarray
    classes: tuple[str, ...]
    scored: np.ndarray | None = None

    def accuracy(self) -> float:
        return float(np.mean(np.array(self.classes)[self.distances.argmin(axis=1)] == self.labels))

    def held(self) -> list[tuple[str, dict[str, float]]]:
        return [(str(label), dict(zip(self.classes, map(float, row), strict=True)))
                for label, row in zip(self.labels, self.distances, strict=True) if np.isfinite(row).all()]


def left_out_distances(resampled: np.ndarray, labels: list[str], groups: list[str],
                       settings: ExemplarSettings, cache: dict | None = None) -> LeftOut:
    """Left-out class distances of (m, samples, 10) gestures, the decision's (``distances``, with
    the posture) and the novelty's (``scored``, without; ``_with_tangent`` adds the direction of
    travel). ``cache``: relative matrices by channel and settings, reused across a grid."""
    labels_a, groups_a = np.asarray(labels), np.asarray(groups)
    cache = {} if cache is None else cache
    shape_key = ("shape", settings.velocity, settings.window, settings.angles)
    posture_key = ("posture", settings.window)
    if shape_key not in cache:
        cache[shape_key] = shape_distances(resampled, settings)
    classes = tuple(sorted(set(labels)))
    shape = left_out(cache[shape_key], labels_a, groups_a, classes, settings.nearest)
    if not settings.posture:
        return LeftOut(shape, labels_a, classes)
    if posture_key not in cache:
        cache[posture_key] = posture_distances(resampled, settings.window)
    decision = cache[shape_key] + settings.posture * cache[posture_key]
    distances = left_out(decision, labels_a, groups_a, classes, settings.nearest)
    return LeftOut(distances, labels_a, classes, shape)


def known_scores(held: LeftOut, contrast: float = 0.0, reference: int = 2) -> np.ndarray:
    """The novelty (nonconformity) score of every left-out known gesture, right or wrong."""
    return novelty(held.distances, contrast, reference, held.scored)


def known_threshold(held: LeftOut, false_reject: float, contrast: float = 0.0, reference: int = 2) -> float:
    """The split-conformal threshold of the left-out known gestures' scores at ``false_reject``."""
    return conformal_threshold(known_scores(held, contrast, reference), false_reject)


def open_set_scores(held: LeftOut, contrast: float,
                    reference: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Leaving each pair of classes out in turn: the novelty of every known gesture and whether
    its nearest remaining class is right, and the novelty of every gesture of the left-out pair."""
    known, right, novel = [], [], []
    names = np.array(held.classes)
    for pair in itertools.combinations(range(len(names)), 2):
        keep = np.setdiff1d(np.arange(len(names)), pair)
        d = held.distances[:, keep]
        score = novelty(d, contrast, reference, None if held.scored is None else held.scored[:, keep])
        out = np.isin(held.labels, names[list(pair)])
        known += list(score[~out])
        right += list(names[keep][d.argmin(axis=1)][~out] == held.labels[~out])
        novel += list(score[out])
    return np.array(known), np.array(right, bool), np.array(novel)


def open_set_rejection(held: LeftOut, contrast: float, false_reject: float, reference: int = 2) -> float:
    """Share of left-out pairs' gestures rejected at the conformal threshold of the other classes'
    scores at ``false_reject`` (``open_set_scores``); 0 with fewer than 4 classes."""
    if len(held.classes) < 4:
        return 0.0
    known, _, novel = open_set_scores(held, contrast, reference)
    return float(np.mean(novel > conformal_threshold(known, false_reject)))


def fit_exemplars(resampled: np.ndarray, labels: list[str], groups: list[str],
                  settings: ExemplarSettings | None = None,
                  grid: tuple[dict, ...] = (),
                  contrasts: tuple[float, ...] = (),
                  tangents: tuple[float, ...] = (),
                  cache: dict | None = None, body: np.ndarray | None = None) -> tuple[Exemplars, LeftOut]:
    """Training gestures (m, samples, 10) -> calibrated exemplars and the left-out distances of the
    chosen settings (the entries of ``grid``, e.g. velocity and window, by left-out accuracy;
    tangent from ``tangents`` and contrast from ``contrasts`` together by left-out open-set
    rejection, first on ties; empty: as in ``settings``; ``cache``: precomputed matrices of these
    gestures, keyed as ``left_out_distances`` and ``_with_tangent`` do; ``body``: the gestures'
    body motion, calibrated with the novelty when given)."""
    settings = settings or ExemplarSettings()
    if len(set(labels)) < 2:
        raise FieldsenseError("a gesture model needs at least two classes")
    best: tuple[float, ExemplarSettings, LeftOut] | None = None
    cache = {} if cache is None else cache  # relative matrices by key (``left_out_distances``)
    for entry in grid or ({},):
        trial = _replace(settings, entry)
        held = left_out_distances(resampled, labels, groups, trial, cache)
        if best is None or held.accuracy() > best[0]:
            best = (held.accuracy(), trial, held)
    assert best is not None  # the grid has at least one entry
    _, chosen, held = best
    weights = tangents or (chosen.tangent,)
    scored = {t: _with_tangent(held, resampled, groups, chosen, t, cache) for t in weights}
    options = [(t, c) for t in weights for c in contrasts or (chosen.contrast,)]
    tangent, contrast = max(options, key=lambda o: open_set_rejection(
        scored[o[0]], o[1], chosen.false_reject, chosen.reference)) if len(options) > 1 else options[0]
    chosen = _replace(chosen, {"tangent": tangent, "contrast": contrast})
    held = scored[chosen.tangent]
    calibration = calibrate(known_scores(held, chosen.contrast, chosen.reference), body,
                            len(set(groups)), chosen.false_reject)
    exemplars = Exemplars(resampled, labels, chosen, calibration.threshold, fit_temperature(held.held()),
                          calibration)
    return exemplars, held


def _with_tangent(held: LeftOut, resampled: np.ndarray, groups: list[str], settings: ExemplarSettings,
                  tangent: float, cache: dict) -> LeftOut:
    """``held`` with the novelty's left-out class distances (the shape's, without the posture)
    plus ``tangent`` x the direction of travel (none at 0)."""
    if not tangent:
        return held
    key = ("tangent", settings.window)
    if key not in cache:
        cache[key] = tangent_distances(resampled, settings.window)
    relative = cache[("shape", settings.velocity, settings.window, settings.angles)] + tangent * cache[key]
    scored = left_out(relative, held.labels, np.asarray(groups), held.classes, settings.nearest)
    return LeftOut(held.distances, held.labels, held.classes, scored)


def _replace(settings: ExemplarSettings, entry: dict) -> ExemplarSettings:
    return ExemplarSettings(**{**asdict(settings), **entry})

"""Training a gesture model and recognising gestures with it.

Training: each instance is trimmed to its movement, turned into arm angles, resampled to t in
[0, 1]; per class, per-t statistics and key-frame primitives (``primitives.py``). Recognition
(which the paper leaves for future work): the squared Mahalanobis distance of a resampled
gesture to each class at that class's primitives, averaged over the primitives, with the per-t
covariance plus ``floor_deg``^2 on the diagonal. The nearest class wins unless the distance
exceeds that class's rejection threshold (between its left-out training instances' distances
and the other classes' distances), which gives ``unknown``. Confidence: exp(-D/2) normalised
over the classes (D: mean squared distance per primitive); for ``unknown``, how far past the
threshold it is.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.stats import chi2

from appliance.errors import FieldsenseError
from appliance.gesture.angles import arm_angles, frame_from_axes, hang_angle
from appliance.gesture.primitives import ClassStats, class_stats, select_primitives
from appliance.gesture.segment import Segment, SegmentParams, resample, segment_stream, trim_to_motion
from appliance.gesture.trials import Trial

UNKNOWN = "unknown"
MODEL_VERSION = 1


@dataclass(frozen=True, slots=True)
class ModelParams:
    samples: int = 50  # points on the t grid
    primitives: int = 6
    density: str = "inverse"
    optimise: bool = False  # section 6.1 helps reconstruction, not necessarily recognition
    floor_deg: float = 4.0
    reject_factor: float = 3.0
    frame: str = "x,y,z"
    stations: str = "torso=1,shoulder=2,elbow=3,wrist=4"
    segment: SegmentParams = field(default_factory=SegmentParams)


@dataclass(frozen=True, slots=True)
class Recognition:
    label: str
    confidence: float
    distance: float
    distances: dict[str, float]


def trial_features(times: np.ndarray, positions: np.ndarray, torso_q: np.ndarray | None,
                   frame: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Wrist position relative to the shoulder (n, 3) cm, arm angles (n, 4) deg, hang (n,) deg."""
    angles = arm_angles(positions, torso_q, frame)
    return positions[:, 3] - positions[:, 1], angles, hang_angle(positions, torso_q, frame)


def trial_segment(trial: Trial, params: ModelParams) -> Segment:
    """The one gesture a training file holds, without its rests."""
    wrist, angles, hang = trial_features(trial.times, trial.positions, trial.torso_quaternion,
                                         frame_from_axes(params.frame))
    return trim_to_motion(trial.times, wrist, angles, hang, params.segment)


@dataclass
class GestureClass:
    label: str
    stats: ClassStats
    primitives: tuple[int, ...]
    errors: tuple[float, ...]
    reject: float = float("inf")
    count: int = 0

    def prepare(self, floor_deg: float) -> None:
        """Cache the mean and inverse regularised covariance at the primitives."""
        idx = list(self.primitives)
        cov = self.stats.cov[idx] + np.eye(self.stats.mean.shape[1]) * floor_deg**2
        self._inv = np.linalg.inv(cov)
        self._mu = self.stats.mean[idx]

    def distance(self, trajectory: np.ndarray) -> float:
        gap = trajectory[list(self.primitives)] - self._mu
        return float(np.mean(np.einsum("ki,kij,kj->k", gap, self._inv, gap)))


class GestureModel:
    def __init__(self, classes: list[GestureClass], params: ModelParams) -> None:
        if not classes:
            raise FieldsenseError("a gesture model needs at least one class")
        self.classes = classes
        self.params = params
        for c in classes:
            c.prepare(params.floor_deg)

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(c.label for c in self.classes)

    def classify(self, trajectory: np.ndarray) -> Recognition:
        """A resampled (samples, 4) gesture -> label (or ``unknown``), confidence, distances."""
        distances = {c.label: c.distance(trajectory) for c in self.classes}
        d = np.array(list(distances.values()))
        best = int(np.argmin(d))
        posterior = np.exp(-(d - d[best]) / 2.0)
        confidence = float(posterior[best] / posterior.sum())
        chosen = self.classes[best]
        if d[best] > chosen.reject:
            over = d[best] / chosen.reject - 1.0
            return Recognition(UNKNOWN, float(1.0 - np.exp(-over)), float(d[best]), distances)
        return Recognition(chosen.label, confidence, float(d[best]), distances)

    def classify_segment(self, segment: Segment) -> Recognition:
        return self.classify(resample(segment.times, segment.angles, self.params.samples))

    def recognize_trial(self, trial: Trial) -> list[tuple[Segment, Recognition]]:
        """Every gesture in a recording, each with its recognition."""
        wrist, angles, hang = trial_features(trial.times, trial.positions, trial.torso_quaternion,
                                             frame_from_axes(self.params.frame))
        found = segment_stream(trial.times, wrist, angles, hang, self.params.segment)
        return [(s, self.classify_segment(s)) for s in found]

    # -- files ------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {"version": MODEL_VERSION, "params": asdict(self.params),
                "classes": [{"label": c.label, "primitives": list(c.primitives), "errors": list(c.errors),
                             "reject": c.reject, "count": c.count, "mean": c.stats.mean.round(4).tolist(),
                             "cov": c.stats.cov.round(4).tolist()} for c in self.classes]}

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict()), encoding="utf-8")

    @classmethod
    def load(cls, path: str | Path) -> GestureModel:
        try:
            raw = json.loads(Path(path).read_text(encoding="utf-8"))
            if raw.get("version") != MODEL_VERSION:
                raise ValueError(f"version {raw.get('version')!r} is not {MODEL_VERSION}")
            params = dict(raw["params"])
            params["segment"] = SegmentParams(**params["segment"])
            classes = [GestureClass(c["label"], ClassStats(np.array(c["mean"]), np.array(c["cov"])),
                                    tuple(c["primitives"]), tuple(c["errors"]), float(c["reject"]),
                                    int(c["count"])) for c in raw["classes"]]
            return cls(classes, ModelParams(**params))
        except OSError as exc:
            raise FieldsenseError(f"gesture model {path}: {exc.strerror}") from exc
        except (ValueError, KeyError, TypeError) as exc:
            raise FieldsenseError(f"gesture model {path}: not a gesture model ({exc})") from exc


def train_resampled(data: dict[str, np.ndarray], params: ModelParams | None = None) -> GestureModel:
    """{label: (m, samples, 4) resampled instances} -> model."""
    params = params or ModelParams()
    classes = []
    for label, instances in data.items():
        stats = class_stats(instances)
        selection = select_primitives(stats, params.primitives, density=params.density,
                                      optimise=params.optimise)
        classes.append(GestureClass(label, stats, selection.primitives, selection.errors,
                                    count=len(instances)))
    model = GestureModel(classes, params)
    for gesture in classes:
        others = [gesture.distance(x) for label, xs in data.items() if label != gesture.label for x in xs]
        gesture.reject = _rejection(data[gesture.label], gesture.primitives, others, params)
    return model


def _rejection(instances: np.ndarray, primitives: tuple[int, ...], others: list[float],
               params: ModelParams) -> float:
    """Rejection threshold: the geometric mean of the 95th percentile of each instance's distance
    to its class trained without it and the 5th percentile of the other classes' instances'
    distances (``reject_factor`` x the former when there are no others); never below the
    chi-square 99.9 % point."""
    idx = list(primitives)
    x = np.asarray(instances)[:, idx]
    m = len(x)
    floor = chi2.ppf(0.999, 4 * len(idx)) / len(idx)
    if m < 3:
        return float(params.reject_factor * floor)
    own = []
    for i in range(m):
        rest = np.delete(x, i, axis=0)
        mu = rest.mean(axis=0)
        c = rest - mu
        cov = np.einsum("mki,mkj->kij", c, c) / (m - 2) + np.eye(x.shape[2]) * params.floor_deg**2
        gap = x[i] - mu
        own.append(np.mean(np.einsum("ki,kij,kj->k", gap, np.linalg.inv(cov), gap)))
    inside = float(np.quantile(own, 0.95))
    if others and np.quantile(others, 0.05) > inside:
        return float(max(floor, np.sqrt(inside * np.quantile(others, 0.05))))
    return float(max(floor, params.reject_factor * inside))


FLOORS_DEG = (2.0, 4.0, 8.0, 12.0, 16.0)


def person_of(path: str) -> str:
    """The group a file belongs to: its name up to the first ``_`` (``s3_t2.csv`` -> ``s3``)."""
    return Path(path).stem.split("_")[0]


def choose_floor(data: dict[str, np.ndarray], groups: dict[str, list[str]], params: ModelParams,
                 floors: tuple[float, ...] = FLOORS_DEG) -> float:
    """The covariance floor (deg) that recognises left-out groups best (nearest class): leave one
    group out when there are 3 or more groups, else 4 interleaved folds over the instances."""
    names = sorted({g for gs in groups.values() for g in gs})
    if len(names) >= 3:
        folds = [{label: np.array([g == name for g in gs]) for label, gs in groups.items()} for name in names]
    else:
        folds = [{label: np.arange(len(gs)) % 4 == k for label, gs in groups.items()} for k in range(4)]
    scores = []
    for floor in floors:
        trial = replace(params, floor_deg=floor)
        right = total = 0
        for held in folds:
            train = {label: data[label][~held[label]] for label in data}
            if any(len(v) < 2 for v in train.values()) or not any(h.any() for h in held.values()):
                continue
            model = train_resampled(train, trial)
            for label in data:
                for x in data[label][held[label]]:
                    distances = model.classify(x).distances
                    right += min(distances, key=distances.get) == label
                    total += 1
        scores.append(right / total if total else 0.0)
    return floors[int(np.argmax(scores))]


def train_trials(trials: dict[str, list[Trial]], params: ModelParams | None = None,
                 auto_floor: bool = False) -> GestureModel:
    """{label: recordings, one gesture each} -> model; ``auto_floor`` picks ``floor_deg`` by
    cross-validation over persons (file name prefixes)."""
    params = params or ModelParams()
    data, groups = {}, {}
    for label, items in trials.items():
        if len(items) < 2:
            raise FieldsenseError(f"class {label!r}: needs at least two instances, has {len(items)}")
        segments = [trial_segment(t, params) for t in items]
        data[label] = np.array([resample(s.times, s.angles, params.samples) for s in segments])
        groups[label] = [person_of(t.path) for t in items]
    if auto_floor:
        params = replace(params, floor_deg=choose_floor(data, groups, params))
    return train_resampled(data, params)

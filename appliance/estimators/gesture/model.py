"""Training a gesture model and recognising gestures with it.

Training: each instance is trimmed to its movement, turned into features (``features``: the four
arm angles, the shoulder-relative elbow and wrist positions in % of arm length, or both) and
resampled to t in [0, 1]. With ``align`` each class's repetitions are warped by DTW onto their
common mean (``align.py``) before the per-t statistics and the key-frame primitives
(``primitives.py``); the paper compares linearly resampled repetitions.

Recognition (which the paper leaves for future work): the gesture (warped onto each class mean
when ``align``) is compared with each class by the squared Mahalanobis distance, averaged over the
comparison points: the class's primitives (``at = "primitives"``) or every t sample (``"all"``;
the primitives then compress the model and the dense set recognises). The covariance is
``(1 - shrink) C(t) + shrink P + floor^2 I`` with P the covariance pooled over classes and t
(Ledoit-Wolf style shrinkage; version 1 models: shrink 0, floor only). The nearest class wins
unless its distance exceeds its rejection threshold, which gives ``unknown``. Confidence: the
softmax of -D / (2 T); T and the threshold are calibrated on left-out persons inside the training
set (``calibrate``); for ``unknown``, how far past the threshold it is.

Version 4 (``exemplars.py``, the default of ``train_trials``; version 3 files, positions only,
still load) decides by DTW to every training gesture on size- and extent-free positions and arm
angles with their velocity, with one relative-distance threshold for ``unknown``; the version 2
statistics and primitives above stay in the file as the compressed model and the explanation of
each class (``gesture primitives``).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.stats import chi2

from appliance.errors import FieldsenseError, InputError
from appliance.estimators.gesture import UNKNOWN
from appliance.estimators.gesture.align import align_class, warp_onto
from appliance.estimators.gesture.angles import arm_features, frame_from_axes, hang_angle
from appliance.estimators.gesture.calibration import Held, fit_temperature
from appliance.estimators.gesture.exemplars import (
    Exemplars,
    ExemplarSettings,
    fit_exemplars,
)
from appliance.estimators.gesture.primitives import ClassStats, class_stats, select_primitives
from appliance.estimators.gesture.segment import (
    Segment,
    SegmentParams,
    resample,
    segment_stream,
    trim_to_motion,
)
from appliance.estimators.gesture.trials import Trial

MODEL_VERSION = 4
VERSIONS = (1, 2, 3, 4)
FEATURES = {"angles": slice(0, 4), "positions": slice(4, 10), "angles+positions": slice(0, 10)}
COMPARE_AT = ("all", "primitives")
V1_PARAMS = {"features": "angles", "align": False, "shrink": 0.0, "at": "primitives", "temperature": 1.0}


@dataclass(frozen=True, slots=True)
class ModelParams:
    samples: int = 50  # points on the t grid
    primitives: int = 6
    density: str = "inverse"
    optimise: bool = False  # section 6.1 helps reconstruction, not necessarily recognition
    floor_deg: float = 1.0  # added to every variance (deg or % of arm length), keeps C invertible
    reject_factor: float = 3.0
    frame: str = "x,y,z"
    stations: str = "torso=1,shoulder=2,elbow=3,wrist=4"
    segment: SegmentParams = field(default_factory=SegmentParams)
    features: str = "angles+positions"
    align: bool = True
    window: int = 10  # DTW band, samples of the t grid (20 % of 50)
    shrink: float = 0.3  # weight of the pooled covariance
    at: str = "all"
    temperature: float = 1.0  # confidence softmax temperature (calibrated by ``calibrate``)
    reject_quantile: float = 0.99  # of left-out known gestures' distances, for ``unknown``

    def __post_init__(self) -> None:
        if self.features not in FEATURES:
            raise ValueError(f"features {self.features!r} is not one of {tuple(FEATURES)}")
        if self.at not in COMPARE_AT:
            raise ValueError(f"at {self.at!r} is not one of {COMPARE_AT}")
        if not 0.0 <= self.shrink <= 1.0:
            raise ValueError(f"shrink {self.shrink} is not in [0, 1]")


@dataclass(frozen=True, slots=True)
class Recognition:
    label: str
    confidence: float
    distance: float
    distances: dict[str, float]


def decide(distances: dict[str, float], temperature: float, novelty: float,
           threshold: float) -> Recognition:
    """The nearest class, or ``unknown`` when ``novelty`` exceeds ``threshold``. Confidence: the
    softmax of -D / (2 T) for the nearest class; for ``unknown``, how far past the threshold it is
    (1 - exp(-excess))."""
    d = np.array(list(distances.values()))
    best = int(np.argmin(d))
    if novelty > threshold:
        excess = novelty / threshold - 1.0
        return Recognition(UNKNOWN, float(1.0 - np.exp(-excess)), float(d[best]), distances)
    posterior = np.exp(-(d - d[best]) / (2.0 * temperature))
    confidence = float(posterior[best] / posterior.sum())
    return Recognition(list(distances)[best], confidence, float(d[best]), distances)


def trial_features(times: np.ndarray, positions: np.ndarray, torso_q: np.ndarray | None,
                   frame: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Wrist position relative to the shoulder (n, 3) cm, features (n, 10) (the four arm angles in
    deg, then elbow and wrist in % of arm length, ``angles.FEATURE_NAMES``), hang (n,) deg."""
    return (positions[:, 3] - positions[:, 1], arm_features(positions, torso_q, frame),
            hang_angle(positions, torso_q, frame))


def select_features(x: np.ndarray, features: str) -> np.ndarray:
    """The ``features`` columns of (..., 10) feature arrays ((..., 4) angle arrays pass as angles)."""
    x = np.asarray(x, float)
    if x.shape[-1] == 4 and features == "angles":
        return x
    if x.shape[-1] != 10:
        raise FieldsenseError(f"features {features!r} need 10 feature columns, got {x.shape[-1]}")
    return x[..., FEATURES[features]]


def trial_segment(trial: Trial, params: ModelParams) -> Segment:
    """The one gesture a training file holds, without its rests."""
    wrist, features, hang = trial_features(trial.times, trial.positions, trial.torso_quaternion,
                                           frame_from_axes(params.frame))
    return trim_to_motion(trial.times, wrist, features, hang, params.segment, _torso(trial))


def _torso(trial: Trial) -> np.ndarray | None:
    """The torso's positions when the recording has them (for ``segment.body_motion``)."""
    torso = trial.positions[:, 0]
    return torso if np.isfinite(torso).all() else None


@dataclass
class GestureClass:
    label: str
    stats: ClassStats
    primitives: tuple[int, ...]
    errors: tuple[float, ...]
    reject: float = float("inf")
    count: int = 0

    def prepare(self, params: ModelParams, pooled: np.ndarray, scale: np.ndarray) -> None:
        """Cache the comparison points, the mean and the inverse shrunk covariance there."""
        self._idx = list(self.primitives) if params.at == "primitives" else list(range(len(self.stats.mean)))
        eye = np.eye(self.stats.mean.shape[1])
        cov = ((1.0 - params.shrink) * self.stats.cov[self._idx] + params.shrink * pooled
               + eye * params.floor_deg**2)
        self._inv = np.linalg.inv(cov)
        self._mu = self.stats.mean[self._idx]
        self._align = (scale, params.window) if params.align else None

    def distance(self, trajectory: np.ndarray) -> float:
        """Mean squared Mahalanobis distance of a resampled (samples, d) gesture at the points."""
        if self._align is not None:
            trajectory = warp_onto(self.stats.mean, trajectory, *self._align)
        gap = trajectory[self._idx] - self._mu
        return float(np.mean(np.einsum("ki,kij,kj->k", gap, self._inv, gap)))


class GestureModel:
    def __init__(self, classes: list[GestureClass], params: ModelParams,
                 scale: np.ndarray | None = None, exemplars: Exemplars | None = None) -> None:
        if not classes:
            raise FieldsenseError("a gesture model needs at least one class")
        self.classes = classes
        self.params = params
        self.exemplars = exemplars  # versions 3 and 4: these decide; the classes explain
        dims = classes[0].stats.mean.shape[1]
        self.scale = np.ones(dims) if scale is None else np.asarray(scale, float)
        pooled = np.mean([c.stats.cov.mean(axis=0) for c in classes], axis=0)
        for c in classes:
            c.prepare(params, pooled, self.scale)

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(c.label for c in self.classes)

    @property
    def version(self) -> int:
        return MODEL_VERSION if self.exemplars is not None else 2

    def classify(self, trajectory: np.ndarray, body: float = 0.0) -> Recognition:
        """A resampled (samples, d) gesture (d: the model's features, or all 10; versions 3 and 4
        need all 10) and its body motion (``segment.body_motion``; used by models calibrated with
        it) -> label (or ``unknown``), confidence, distances."""
        if (e := self.exemplars) is not None:
            distances, score = e.recognise(trajectory, body)
            return decide(distances, e.temperature, score, e.threshold)
        if np.shape(trajectory)[-1] != len(self.scale):
            trajectory = select_features(trajectory, self.params.features)
        distances = {c.label: c.distance(trajectory) for c in self.classes}
        nearest = min(distances, key=distances.__getitem__)
        reject = next(c.reject for c in self.classes if c.label == nearest)
        return decide(distances, self.params.temperature, distances[nearest], reject)

    def classify_segment(self, segment: Segment) -> Recognition:
        return self.classify(resample(segment.times, segment.angles, self.params.samples), segment.body)

    def recognize_trial(self, trial: Trial) -> list[tuple[Segment, Recognition]]:
        """Every gesture in a recording, each with its recognition."""
        wrist, features, hang = trial_features(trial.times, trial.positions, trial.torso_quaternion,
                                               frame_from_axes(self.params.frame))
        found = segment_stream(trial.times, wrist, features, hang, self.params.segment, _torso(trial))
        return [(s, self.classify_segment(s)) for s in found]

    # -- files ------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        raw = {"version": self.version, "params": asdict(self.params), "scale": self.scale.tolist(),
               "classes": [{"label": c.label, "primitives": list(c.primitives), "errors": list(c.errors),
                            "reject": c.reject, "count": c.count, "mean": c.stats.mean.round(4).tolist(),
                            "cov": c.stats.cov.round(4).tolist()} for c in self.classes]}
        if self.exemplars is not None:
            raw["exemplars"] = self.exemplars.to_dict()
        return raw

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict()), encoding="utf-8")

    @classmethod
    def load(cls, path: str | Path) -> GestureModel:
        """Versions 4, 3 (positions only), 2 and 1 (angles, linear time, floor-only covariance at the
        primitives)."""
        try:
            raw = json.loads(Path(path).read_text(encoding="utf-8"))
            version = raw.get("version") if isinstance(raw, dict) else None
            if version not in VERSIONS:
                raise ValueError(f"version {version!r} is not supported (1, 2, 3 or 4)")
            params = dict(raw["params"])
            if version == 1:
                params.update(V1_PARAMS)
            params["segment"] = SegmentParams(**params["segment"])
            classes = [GestureClass(c["label"], ClassStats(np.array(c["mean"]), np.array(c["cov"])),
                                    tuple(c["primitives"]), tuple(c["errors"]), float(c["reject"]),
                                    int(c["count"])) for c in raw["classes"]]
            exemplars = Exemplars.from_dict(raw["exemplars"], version) if version >= 3 else None
            return cls(classes, ModelParams(**params), raw.get("scale"), exemplars)
        except OSError as exc:
            raise InputError(f"gesture model {path}: {exc.strerror}") from exc
        except (ValueError, KeyError, TypeError, IndexError, np.linalg.LinAlgError, FieldsenseError) as exc:
            raise InputError(f"gesture model {path}: not a gesture model ({exc})") from exc


def train_resampled(data: dict[str, np.ndarray], params: ModelParams | None = None,
                    select: bool = True) -> GestureModel:
    """{label: (m, samples, 10 or 4) resampled instances} -> model (``select=False`` skips the
    primitive selection when the model compares at every sample, for cross-validation)."""
    params = params or ModelParams()
    data = {label: select_features(x, params.features) for label, x in data.items()}
    scale = np.concatenate([x.reshape(-1, x.shape[-1]) for x in data.values()]).std(axis=0) + 1e-9
    classes = []
    for label, instances in data.items():
        if len(instances) < 2:
            raise FieldsenseError(f"class {label!r}: needs at least two instances, has {len(instances)}")
        stats = class_stats(align_class(instances, scale, params.window) if params.align else instances)
        if select or params.at == "primitives":
            dims = stats.mean.shape[1]
            selection = select_primitives(stats, params.primitives, density=params.density,
                                          optimise=params.optimise, weights=tuple(np.full(dims, 1.0 / dims)))
            primitives, errors = selection.primitives, selection.errors
        else:
            primitives, errors = (), ()
        classes.append(GestureClass(label, stats, primitives, errors, count=len(instances)))
    model = GestureModel(classes, params, scale)
    if _is_v1(params):
        for gesture in classes:
            others = [gesture.distance(x) for label, xs in data.items() if label != gesture.label for x in xs]
            gesture.reject = _rejection(data[gesture.label], gesture.primitives, others, params)
    return model


def _is_v1(params: ModelParams) -> bool:
    return not params.align and params.shrink == 0.0 and params.at == "primitives"


def _rejection(instances: np.ndarray, primitives: tuple[int, ...], others: list[float],
               params: ModelParams) -> float:
    """Version 1 rejection threshold: the geometric mean of the 95th percentile of each instance's
    distance to its class trained without it and the 5th percentile of the other classes'
    instances' distances (``reject_factor`` x the former when there are no others); never below
    the chi-square 99.9 % point."""
    idx = list(primitives)
    x = np.asarray(instances)[:, idx]
    m, dims = len(x), x.shape[2]
    floor = chi2.ppf(0.999, dims * len(idx)) / len(idx)
    if m < 3:
        return float(params.reject_factor * floor)
    own = []
    for i in range(m):
        rest = np.delete(x, i, axis=0)
        mu = rest.mean(axis=0)
        c = rest - mu
        cov = np.einsum("mki,mkj->kij", c, c) / (m - 2) + np.eye(dims) * params.floor_deg**2
        gap = x[i] - mu
        own.append(np.mean(np.einsum("ki,kij,kj->k", gap, np.linalg.inv(cov), gap)))
    inside = float(np.quantile(own, 0.95))
    if others and np.quantile(others, 0.05) > inside:
        return float(max(floor, np.sqrt(inside * np.quantile(others, 0.05))))
    return float(max(floor, params.reject_factor * inside))


# -- choosing settings and calibrating on left-out persons ----------------------------------------
FLOORS_DEG = (2.0, 4.0, 8.0, 12.0, 16.0)
SETTINGS_GRID = tuple({"features": f, "shrink": a} for f in ("angles+positions", "positions", "angles")
                      for a in (0.1, 0.3, 0.6))


def person_of(path: str) -> str:
    """The group a file belongs to: its name up to the first ``_`` (``s3_t2.csv`` -> ``s3``)."""
    return Path(path).stem.split("_")[0]


def _folds(groups: dict[str, list[str]]) -> list[dict[str, np.ndarray]]:
    """Leave one group out when there are 3 or more groups, else 4 interleaved folds."""
    names = sorted({g for gs in groups.values() for g in gs})
    if len(names) >= 3:
        return [{label: np.array([g == name for g in gs]) for label, gs in groups.items()} for name in names]
    return [{label: np.arange(len(gs)) % 4 == k for label, gs in groups.items()} for k in range(4)]


def cross_validate(data: dict[str, np.ndarray], groups: dict[str, list[str]], params: ModelParams) -> Held:
    """Distances of every left-out instance to every class of a model trained without its group."""
    held: Held = []
    for fold in _folds(groups):
        train = {label: data[label][~fold[label]] for label in data}
        if any(len(v) < 2 for v in train.values()) or not any(f.any() for f in fold.values()):
            continue
        model = train_resampled(train, params, select=False)
        held += [(label, model.classify(x).distances) for label in data for x in data[label][fold[label]]]
    return held


def nearest_accuracy(held: Held) -> float:
    return float(np.mean([min(d, key=d.__getitem__) == label for label, d in held])) if held else 0.0


def choose_settings(data: dict[str, np.ndarray], groups: dict[str, list[str]], params: ModelParams,
                    grid: tuple[dict, ...] = SETTINGS_GRID) -> tuple[ModelParams, Held]:
    """The grid entry whose left-out groups are recognised best (nearest class; first on ties)."""
    best: tuple[float, ModelParams, Held] | None = None
    for entry in grid:
        trial = replace(params, **entry)
        held = cross_validate(data, groups, trial)
        score = nearest_accuracy(held)
        if best is None or score > best[0]:
            best = (score, trial, held)
    assert best is not None  # the grid has at least one entry
    return best[1], best[2]


def choose_floor(data: dict[str, np.ndarray], groups: dict[str, list[str]], params: ModelParams,
                 floors: tuple[float, ...] = FLOORS_DEG) -> float:
    """The covariance floor (deg) that recognises left-out groups best (version 1 models)."""
    return choose_settings(data, groups, params, tuple({"floor_deg": f} for f in floors))[0].floor_deg


def reject_threshold(held: Held, quantile: float) -> float:
    """The ``unknown`` threshold from left-out instances: the ``quantile`` of their distances to
    their own class, or, when their distances to the other classes lie beyond that (well separated
    classes, few instances), the geometric mean of it and the (1 - ``quantile``) quantile of those."""
    own = [d[label] for label, d in held if label in d]
    others = [v for label, d in held for k, v in d.items() if k != label]
    if not own:
        return float("inf")
    threshold = float(np.quantile(own, quantile))
    if others and (apart := float(np.quantile(others, 1.0 - quantile))) > threshold:
        threshold = float(np.sqrt(threshold * apart))
    return threshold


def calibrate(model: GestureModel, held: Held) -> GestureModel:
    """Temperature (``fit_temperature``) and rejection threshold (``reject_threshold`` at the
    model's ``reject_quantile``) from left-out instances."""
    model.params = replace(model.params, temperature=fit_temperature(held))
    threshold = reject_threshold(held, model.params.reject_quantile)
    for c in model.classes:
        c.reject = threshold
    return model


def fit(data: dict[str, np.ndarray], groups: dict[str, list[str]], params: ModelParams | None = None,
        grid: tuple[dict, ...] = ()) -> GestureModel:
    """Train on {label: (m, samples, 10)} and calibrate on left-out groups; with a ``grid``, the
    settings too (chosen by the same left-out groups, never by test data)."""
    params = params or ModelParams()
    if grid:
        params, held = choose_settings(data, groups, params, grid)
    else:
        held = cross_validate(data, groups, params)
    model = train_resampled(data, params)
    return model if _is_v1(params) else calibrate(model, held)


def trial_data(trials: dict[str, list[Trial]], params: ModelParams) -> tuple[dict, dict, dict]:
    """{label: recordings} -> ({label: (m, samples, 10) resampled features}, {label: persons},
    {label: (m,) body motion})."""
    data, groups, bodies = {}, {}, {}
    for label, items in trials.items():
        if len(items) < 2:
            raise FieldsenseError(f"class {label!r}: needs at least two instances, has {len(items)}")
        segments = [trial_segment(t, params) for t in items]
        data[label] = np.array([resample(s.times, s.angles, params.samples) for s in segments])
        groups[label] = [person_of(t.path) for t in items]
        bodies[label] = np.array([s.body for s in segments])
    return data, groups, bodies


def fit_exemplar_model(data: dict[str, np.ndarray], groups: dict[str, list[str]], params: ModelParams,
                       settings: ExemplarSettings | None = None,
                       grid: tuple[dict, ...] = (),
                       tangents: tuple[float, ...] = (),
                       bodies: dict[str, np.ndarray] | None = None,
                       contrasts: tuple[float, ...] = ()) -> GestureModel:
    """Version 4 from {label: (m, samples, 10)}: the exemplars decide (their settings as in
    ``settings``, or searched over ``grid``, ``tangents`` and ``contrasts`` where given;
    temperature and threshold by leave-one-person-out, ``exemplars.fit_exemplars``); the version 2
    classes at ``params`` (uncalibrated) hold the primitives that explain each class."""
    model = train_resampled(data, params)
    resampled = np.concatenate([np.asarray(data[label]) for label in model.labels])
    labels = [label for label in model.labels for _ in data[label]]
    persons = [g for label in model.labels for g in groups[label]]
    body = None if bodies is None else np.concatenate([np.asarray(bodies[label]) for label in model.labels])
    model.exemplars, _ = fit_exemplars(resampled, labels, persons, settings, grid, contrasts=contrasts,
                                       tangents=tangents, body=body)
    return model


def train_trials(trials: dict[str, list[Trial]], params: ModelParams | None = None,
                 auto: bool = False, grid: tuple[dict, ...] = SETTINGS_GRID,
                 exemplars: ExemplarSettings | None = None,
                 exemplar_grid: tuple[dict, ...] = (),
                 exemplar_tangents: tuple[float, ...] = (),
                 exemplar_contrasts: tuple[float, ...] = ()) -> GestureModel:
    """{label: recordings, one gesture each} -> calibrated model: version 4 with ``exemplars``
    (settings from ``exemplar_grid`` by cross-validation over persons, file-name prefixes), else
    version 2 (``auto``: its settings in ``grid`` by the same cross-validation)."""
    params = params or ModelParams()
    data, groups, bodies = trial_data(trials, params)
    if exemplars is not None:
        return fit_exemplar_model(data, groups, params, exemplars, exemplar_grid, exemplar_tangents, bodies,
                                  exemplar_contrasts)
    return fit(data, groups, params, grid if auto else ())

"""``gesture``: one-arm gestures from a four-sensor tracker (paper 04 primitives + recognition).

Every tracker cycle (a record from each mapped station) gives the four arm angles and the
shoulder-relative elbow and wrist positions (the model picks its features); the streaming
segmenter cuts gestures between rest poses and each finished gesture is classified with the
model (``model`` = a file from ``fieldsense gesture train``; empty = the built-in model shipped in
``data/builtin_model.json``, the simulated performer's eight gestures, written by ``make
gesture-model``). Outputs: the last gesture as a class number
(labels: 0 none yet, 1 unknown, then the model's classes), its confidence, its end time, how many
gestures so far, whether the arm is moving, and the four current arm angles. Operator command
``reset`` clears the last gesture and the count.
"""

from __future__ import annotations

import copy
import functools
import json
import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from appliance.errors import ConfigError, EstimatorError, FieldsenseError
from appliance.estimator import (
    CommandSpec,
    Estimator,
    EstimatorContext,
    OutputSpec,
    Result,
    Status,
)
from appliance.estimators.gesture import PAPER_GESTURES, PARTS, UNKNOWN
from appliance.validate import bounded
from drivers.samples import DeviceKind, Sample, TrackerBatch, TrackerRecord

if TYPE_CHECKING:
    from appliance.estimators.gesture.model import GestureModel
    from appliance.estimators.gesture.segment import Segment

Vector = tuple[float, float, float]

INCH_CM = 2.54
FIXED_LABELS = ("none", UNKNOWN)


def _outputs(labels: tuple[str, ...]) -> tuple[OutputSpec, ...]:
    return (
        OutputSpec("gesture", "", "uint16", 0, len(labels) - 1, "last gesture recognised (class number)",
                   labels=labels),
        OutputSpec("confidence", "", "float32", 0.0, 1.0, "confidence of the last gesture"),
        OutputSpec("gesture_time", "s", "uint32", 0, 2**32 - 1, "epoch time the last gesture ended"),
        OutputSpec("gesture_count", "", "uint32", 0, 2**32 - 1, "gestures recognised since start"),
        OutputSpec("moving", "", "uint16", 0, 1, "1 while a gesture is in progress"),
        OutputSpec("shoulder_lift", "deg", "float32", -180.0, 180.0,
                   "shoulder swing about the body's side axis"),
        OutputSpec("shoulder_side", "deg", "float32", -180.0, 180.0,
                   "shoulder swing about the vertical axis"),
        OutputSpec("shoulder_twist", "deg", "float32", -180.0, 180.0,
                   "forearm twist about the upper arm x sin(elbow)"),
        OutputSpec("elbow", "deg", "float32", 0.0, 180.0, "elbow flexion (0 straight)"),
    )


@dataclass(frozen=True, slots=True)
class GestureParams:
    model: str = bounded("", help="gesture model JSON from `fieldsense gesture train`; empty: built-in")
    stations: str = bounded("torso=1,shoulder=2,elbow=3,wrist=4", help="which station is which body part")
    frame: str = bounded("", help="body forward,side,down in tracker axes, e.g. x,y,z, used without torso "
                                  "orientation (empty: the model's)")
    torso_orientation: bool = bounded(True, help="use the torso sensor's orientation as the body frame")
    false_reject: float = bounded(0.02, low=0.001, high=0.5,
                                  help="target share of known gestures of new people answered unknown "
                                       "(the threshold from the model's calibration scores)")


BUILTIN_MODEL = Path(__file__).resolve().parent / "data" / "builtin_model.json"


@functools.lru_cache(maxsize=1)
def builtin_model() -> GestureModel:
    """The paper's eight gestures by three simulated persons x 5 repetitions (``make gesture-model``:
    ``fieldsense simulate gestures`` then ``fieldsense gesture train``)."""
    from appliance.estimators.gesture.model import GestureModel  # scipy: not at import

    return GestureModel.load(BUILTIN_MODEL)


def _labels(params: GestureParams) -> tuple[str, ...]:
    """The ``gesture`` output's labels: fixed ones, then the model's classes in its order (the
    built-in model's keep the paper's order: docs/registers.md numbers them)."""
    if not params.model:
        return (*FIXED_LABELS, *PAPER_GESTURES)
    try:
        classes = json.loads(Path(params.model).read_text(encoding="utf-8"))["classes"]
        return (*FIXED_LABELS, *(str(c["label"]) for c in classes))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"gesture model {params.model}: cannot read its classes ({exc})") from exc


def _at_rate(model: GestureModel, false_reject: float) -> GestureModel:
    """A copy of ``model`` whose ``unknown`` threshold is the conformal one at ``false_reject``
    (models without calibration scores keep their threshold)."""
    exemplars = model.exemplars
    if exemplars is None or exemplars.calibration is None or exemplars.settings.false_reject == false_reject:
        return model
    model, exemplars = copy.copy(model), copy.copy(exemplars)
    exemplars.set_false_reject(false_reject)
    model.exemplars = exemplars
    return model


class GestureEstimator(Estimator):
    type_name = "gesture"
    inputs = {"tracker": DeviceKind.TRACKER}
    outputs = _outputs((*FIXED_LABELS, *PAPER_GESTURES))
    commands = (CommandSpec("reset", 0, 1, "1: forget the last gesture and set the count to zero"),)
    Params = GestureParams
    stale_after_s = 2.0

    @classmethod
    def declared_outputs(cls, params: GestureParams) -> tuple[OutputSpec, ...]:
        """With a model file, the ``gesture`` labels are its classes (read from the file alone)."""
        return _outputs(_labels(params))

    def __init__(self, params: GestureParams, context: EstimatorContext) -> None:
        super().__init__(params, context)
        # the algorithms (scipy) are imported when the estimator is built, not with its declarations
        from appliance.estimators.gesture.angles import frame_from_axes
        from appliance.estimators.gesture.model import GestureModel
        from appliance.estimators.gesture.segment import StreamingSegmenter
        from appliance.estimators.gesture.trials import parse_stations

        try:
            self.model = _at_rate(GestureModel.load(params.model) if params.model else builtin_model(),
                                  params.false_reject)
            self.stations = parse_stations(params.stations)
            self.frame = frame_from_axes(params.frame or self.model.params.frame)
        except (FieldsenseError, ValueError) as exc:
            raise ConfigError(f"estimators.{context.name}: {exc}") from exc
        self.labels = (*FIXED_LABELS, *(self.model.labels if params.model else PAPER_GESTURES))
        self.segmenter = StreamingSegmenter(self.model.params.segment)
        self._part_of = {station: PARTS.index(part) for part, station in self.stations.items()}
        self._cycle_station = max(s for p, s in self.stations.items() if p != "torso")
        self._latest: dict[int, TrackerRecord] = {}
        self._label, self._confidence, self._time, self._count = 0, 0.0, 0.0, 0
        self._angles = np.zeros(4)
        self._frame_rows = tuple(tuple(float(c) for c in row) for row in self.frame)
        self._data_time: float | None = None
        self._track: deque[tuple[float, Vector | None, Vector]] = deque()  # (t, torso, wrist - shoulder)

    def command(self, name: str, value: int) -> None:
        """``reset``: forget the last gesture and set the count to zero."""
        if name != "reset":
            super().command(name, value)
        self._label, self._confidence, self._time, self._count = 0, 0.0, 0.0, 0

    def _estimate(self, inputs: Mapping[str, Sample | None], now: float) -> Result:
        batch = inputs["tracker"]
        if not isinstance(batch, TrackerBatch):
            raise EstimatorError(f"{self.context.name}: expected tracker records")
        for record in batch.records:
            if record.station not in self._part_of:
                continue
            self._latest[record.station] = record
            if record.station == self._cycle_station:
                self._pose(record.timestamp)
        values = {"gesture": self._label, "confidence": self._confidence,
                  "gesture_time": int(self._time), "gesture_count": self._count,
                  "moving": int(self.segmenter.moving),
                  **dict(zip(("shoulder_lift", "shoulder_side", "shoulder_twist", "elbow"),
                             (float(a) for a in self._angles), strict=True))}
        if self._data_time is None:
            return Result(values, Status.NO_DATA, 0.0, None, "waiting for a record from every station")
        message = f"last gesture {self.labels[self._label]}" if self._count else "no gesture yet"
        return Result(values, Status.VALID, 1.0, self._data_time, message)

    def _pose(self, timestamp: float) -> None:
        # one sample in plain floats (angles.pose_features): a tenth of the array functions' cost
        from appliance.estimators.gesture.angles import pose_features, quaternion_frame

        points: list[tuple[float, float, float] | None] = [None] * len(PARTS)
        frame = self._frame_rows
        for station, part in self._part_of.items():
            record = self._latest.get(station)
            if record is None:
                if PARTS[part] != "torso":
                    return
                continue
            scale = INCH_CM if record.units == "in" else 1.0
            points[part] = (record.position[0] * scale, record.position[1] * scale,
                            record.position[2] * scale)
            if PARTS[part] == "torso" and self.params.torso_orientation and record.quaternion is not None:
                try:
                    frame = quaternion_frame(record.quaternion)
                except ValueError as exc:
                    raise EstimatorError(f"{self.context.name}: station {station}: {exc}") from exc
        shoulder, elbow, wrist = points[1], points[2], points[3]
        assert shoulder is not None and elbow is not None and wrist is not None  # or returned above
        features_list, hang = pose_features(shoulder, elbow, wrist, frame)
        if not all(map(math.isfinite, features_list)):
            return
        features = np.array(features_list)
        self._angles = features[:4]
        self._data_time = timestamp
        wrist_rel = np.array((wrist[0] - shoulder[0], wrist[1] - shoulder[1], wrist[2] - shoulder[2]))
        self._keep_track(timestamp, points[0], wrist_rel)
        segment = self.segmenter.push(timestamp, wrist_rel, features, hang)
        if segment is not None:
            segment = self._with_body(segment)
            result = self.model.classify_segment(segment)
            self._label = self.labels.index(result.label)
            self._confidence = result.confidence
            self._time = segment.end_s
            self._count += 1

    def _keep_track(self, timestamp: float, torso: Vector | None, wrist_rel: np.ndarray) -> None:
        """The torso and the wrist over the longest gesture the segmenter keeps (for its body motion)."""
        wrist = (float(wrist_rel[0]), float(wrist_rel[1]), float(wrist_rel[2]))
        self._track.append((timestamp, torso, wrist))
        horizon = self.model.params.segment.max_duration_s + 1.0
        while self._track and timestamp - self._track[0][0] > horizon:
            self._track.popleft()

    def _with_body(self, segment: Segment) -> Segment:
        from appliance.estimators.gesture.segment import body_motion

        span = [entry for entry in self._track if segment.start_s <= entry[0] <= segment.end_s]
        if not span or any(torso is None for _, torso, _ in span):
            return segment
        body = body_motion(np.array([t for t, _, _ in span]), np.array([torso for _, torso, _ in span]),
                           np.array([w for _, _, w in span]))
        return replace(segment, body=body)

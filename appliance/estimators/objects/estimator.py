"""``objects``: people and vehicles at the site, tracked, counted and named.

Reads the shadow estimator's latest result (``shadow = "<shadow estimator>"``: its object mask,
shadows removed, in ``extra["object_labels"]``) and the camera frame; keeps tracks
(``tracker.py``: paper 06's contour likelihoods, a Kalman or a Condensation filter). Outputs:
tracks and counts by class, the ``nearest`` tracks (nearest the camera: on the ground plane when
the camera's pose is given, else lowest in the image), and for each of ``lines`` the crossings
each way since start. A scene with nothing in it is VALID with zero counts; while the shadow
estimator learns its background this one is CALIBRATING.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np

from appliance.errors import EstimatorError
from appliance.estimator import Estimator, EstimatorContext, OutputSpec, Result, Status
from appliance.estimators.objects.classes import CLASSES, ShapeClassifier, classifier_named
from appliance.estimators.objects.geometry import GroundPlane, LineCounter
from appliance.estimators.objects.tracker import Track, Tracker, TrackerConfig
from appliance.estimators.shadow import OBJECT, SHADOW
from appliance.estimators.shadow.estimator import ObjectLabels
from appliance.validate import bounded
from drivers.samples import DeviceKind, Frame, Sample

MAX_LINES = 8
MAX_NEAREST = 8
COUNTED = ("person", "vehicle", "cyclist", "other")
Line = tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class ObjectsParams:
    filter: Literal["kalman", "condensation"] = "kalman"
    likelihood: Literal["marginal", "blur"] = bounded("marginal", help="paper 06's MLR or BObs model")
    nearest: int = bounded(3, low=0, high=MAX_NEAREST, help="tracks published, nearest the camera first")
    lines: tuple[Line, ...] = bounded((), help="counting lines [x1, y1, x2, y2], fractions of the frame")
    min_object_px: int = bounded(30, low=1, high=1_000_000, help="smaller blobs of the mask are not tracked")
    sigma_px: float = bounded(2.0, low=0.5, high=20.0, help="contour deformation (px of the mask)")
    max_missed_s: float = bounded(0.8, low=0.0, high=60.0, help="a track unseen this long ends")
    particles: int = bounded(64, low=8, high=4096, help="Condensation particles a track")
    classifier: Literal["silhouette", "size"] = bounded(
        "silhouette", help="silhouette: exemplars of shapes (the shipped model or shape_model); "
        "size: height-to-width and fill only")
    shape_model: str = bounded("", help="a model from `fieldsense shapes train` (empty: shipped)")
    classify_every: int = bounded(8, low=1, high=1000, help="a track's silhouette is classified "
                                  "at birth and every this many matched frames")
    still_s: float = bounded(0.0, low=0.0, high=600.0, help="foreground still this long with no "
                             "moving track over it is background (0: off)")
    camera_height_m: float | None = bounded(None, low=0.1, high=500.0, help="camera over flat ground")
    camera_pitch_deg: float | None = bounded(None, low=0.0, high=90.0, help="camera pitch below the horizon")
    focal_px: float | None = bounded(None, low=1.0, high=1e5, help="focal length at the frame's size "
                                                                  "(default: the frame's intrinsics)")

    def __post_init__(self) -> None:
        if len(self.lines) > MAX_LINES:
            raise ValueError(f"lines: {len(self.lines)} lines, at most {MAX_LINES}")
        for index, line in enumerate(self.lines):
            if not all(0.0 <= v <= 1.0 for v in line) or line[:2] == line[2:]:
                raise ValueError(f"lines[{index}]: {list(line)} is not a line inside the frame "
                                 "(two different points, fractions 0..1)")
        if (self.camera_height_m is None) != (self.camera_pitch_deg is None):
            raise ValueError("camera_height_m and camera_pitch_deg go together (the camera's pose)")


NEAREST_FIELDS = (
    ("id", "", "uint32", 0, 2**32 - 1, "track id (0: no track)"),
    ("class", "", "uint16", 0, len(CLASSES) - 1, "class"),
    ("x", "px", "float32", -1e5, 1e5, "foot point (bottom centre of the box), image x"),
    ("y", "px", "float32", -1e5, 1e5, "foot point, image y"),
    ("ground_x", "m", "float32", -1e5, 1e5, "ground position right of the camera (0 without a pose)"),
    ("ground_y", "m", "float32", -1e5, 1e5, "ground position ahead of the camera (0 without a pose)"),
    ("speed", "px/s", "float32", 0.0, 1e6, "image speed"),
    ("ground_speed", "m/s", "float32", 0.0, 1e4, "ground speed (0 without a pose)"),
    ("heading", "deg", "float32", -180.0, 180.0, "image direction of motion (0 right, 90 down)"),
    ("w", "px", "float32", 0.0, 1e5, "box width"),
    ("h", "px", "float32", 0.0, 1e5, "box height"),
    ("age", "s", "float32", 0.0, 1e9, "time since the track began"),
)


def _outputs(params: ObjectsParams) -> tuple[OutputSpec, ...]:
    specs = [OutputSpec("tracks", "", "uint16", 0, 65535, "objects tracked in view")]
    specs += [OutputSpec(f"count_{name}", "", "uint16", 0, 65535, f"{name}s tracked in view")
              for name in COUNTED]
    for rank in range(1, params.nearest + 1):
        for name, unit, dtype, low, high, text in NEAREST_FIELDS:
            labels = CLASSES if name == "class" else ()
            specs.append(OutputSpec(f"near{rank}_{name}", unit, dtype, low, high,
                                    f"track {rank} nearest the camera: {text}", labels))
    for index in range(1, len(params.lines) + 1):
        for way in ("ab", "ba"):
            specs.append(OutputSpec(f"line{index}_{way}", "", "uint32", 0, 2**32 - 1,
                                    f"crossings of line {index} {way} since start"))
    return tuple(specs)


class ObjectsEstimator(Estimator):
    type_name = "objects"
    inputs = {"camera": DeviceKind.CAMERA}
    result_inputs = {"shadow": "shadow"}
    outputs = _outputs(ObjectsParams(nearest=MAX_NEAREST, lines=((0.0, 0.0, 1.0, 1.0),) * MAX_LINES))
    Params = ObjectsParams

    def __init__(self, params: ObjectsParams, context: EstimatorContext,
                 classifier: ShapeClassifier | None = None) -> None:
        super().__init__(params, context)
        config = TrackerConfig(params.filter, params.likelihood, params.min_object_px, params.sigma_px,
                               max_missed_s=params.max_missed_s, particles=params.particles,
                               classify_every=params.classify_every, still_s=params.still_s)
        if classifier is None:
            classifier = classifier_named(params.classifier, params.shape_model)
        self._tracker = Tracker(config, classifier, context.rate_hz)
        self._lines: LineCounter | None = None  # made at the first frame's size
        self._last: Result | None = None

    @classmethod
    def declared_outputs(cls, params: ObjectsParams) -> tuple[OutputSpec, ...]:
        return _outputs(params)

    def _estimate(self, inputs: Mapping[str, Sample | None], now: float) -> Result:
        frame = inputs["camera"]
        if not isinstance(frame, Frame):
            raise EstimatorError(f"{self.context.name}: camera input is not a frame")
        shadow = inputs.get("shadow")
        if not isinstance(shadow, Result):
            return Result({}, Status.CALIBRATING, 0.0, frame.timestamp, "waiting for the shadow estimator")
        mask = shadow.extra.get("object_labels") if shadow.extra else None
        if shadow.status != Status.VALID or not isinstance(mask, ObjectLabels):
            return Result({}, Status.CALIBRATING, 0.0, frame.timestamp,
                          shadow.message or "waiting for the shadow estimator's object mask")
        if self._last is not None and self._last.data_time == shadow.data_time:
            return self._last  # the shadow estimator has not moved on: nothing new to track
        labels = mask.labels
        scale = frame.image.shape[1] / labels.shape[1]
        if self._tracker.ground is None and (ground := self._ground(frame)) is not None:
            self._tracker.ground = ground.scaled(1.0 / scale)  # the tracker works at the mask's size
        tracks = [tr for tr in self._tracker.step(labels == OBJECT, _grey(frame.image, labels.shape),
                                                   float(shadow.data_time or frame.timestamp),
                                                   labels == SHADOW) if tr.reported]
        self._last = Result(self._values(tracks, scale, frame), Status.VALID, 1.0, shadow.data_time)
        return self._last

    def _values(self, tracks: list[Track], scale: float, frame: Frame) -> dict[str, float | int]:
        values: dict[str, float | int] = {"tracks": len(tracks)}
        for name in COUNTED:
            values[f"count_{name}"] = sum(1 for tr in tracks if tr.vote.label == name)
        height, width = frame.image.shape[:2]
        ground = self._ground(frame)
        rows = [self._row(tr, scale, ground) for tr in tracks]
        self._count_lines(rows, (width, height))
        if ground is not None:
            rows.sort(key=lambda r: math.hypot(r["ground_x"], r["ground_y"]) if r["ground_ok"] else math.inf)
        else:
            rows.sort(key=lambda r: -r["y"])
        for rank in range(1, self.params.nearest + 1):
            row = rows[rank - 1] if rank <= len(rows) else {}
            for name, *_ in NEAREST_FIELDS:
                values[f"near{rank}_{name}"] = row.get(name, 0)
        for index, (ab, ba) in enumerate(self._lines.counts if self._lines else [], start=1):
            values[f"line{index}_ab"], values[f"line{index}_ba"] = ab, ba
        return values

    def _row(self, track: Track, scale: float, ground: GroundPlane | None) -> dict[str, float | int]:
        cx, cy, w, h = (float(v) * scale for v in track.box)
        vx, vy = (float(v) * scale for v in track.filter.velocity)
        foot = (cx, cy + h / 2)
        row: dict[str, float | int] = {
            "id": track.id, "class": track.vote.code, "x": foot[0], "y": foot[1], "w": w, "h": h,
            "speed": math.hypot(vx, vy), "heading": math.degrees(math.atan2(vy, vx)),
            "age": max(0.0, track.last_time - track.born), "ground_x": 0.0, "ground_y": 0.0,
            "ground_speed": 0.0, "ground_ok": 0}
        here = ground.locate(*foot) if ground is not None else None
        later = ground.locate(foot[0] + vx, foot[1] + vy) if ground is not None else None
        if here is not None:
            row.update(ground_x=here[0], ground_y=here[1], ground_ok=1)
            if later is not None:
                row["ground_speed"] = math.hypot(later[0] - here[0], later[1] - here[1])
        return row

    def _count_lines(self, rows: list[dict[str, float | int]], size: tuple[int, int]) -> None:
        if self._lines is None or self._lines.size != size:
            self._lines = LineCounter(self.params.lines, size)
        self._lines.update({int(r["id"]): ((float(r["x"]), float(r["y"])), float(r["h"])) for r in rows})
        self._lines.forget({tr.id for tr in self._tracker.tracks})

    def _ground(self, frame: Frame) -> GroundPlane | None:
        p = self.params
        if p.camera_height_m is None or p.camera_pitch_deg is None:
            return None
        h, w = frame.image.shape[:2]
        focal = p.focal_px or (frame.intrinsics.fx if frame.intrinsics is not None else None)
        if focal is None:
            return None
        known = frame.intrinsics
        cx, cy = (known.cx, known.cy) if known is not None else (w / 2, h / 2)
        return GroundPlane(p.camera_height_m, p.camera_pitch_deg, focal, cx, cy)


def _grey(image: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """The frame in grey at the mask's size (h, w)."""
    import cv2

    grey = cv2.cvtColor(image[..., :3], cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    if grey.shape[:2] != shape[:2]:
        grey = cv2.resize(grey, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
    return grey

"""``visitor``: who stands in front of a kiosk. Finds frontal faces (OpenCV's Haar cascade),
recognises the largest by the enrolled people's models (``fieldsense visitor enroll``), and
reports a stranger when no model claims it at the operator's false-accept rate; times how long
a face has been in front of the camera. Frames are used and dropped: nothing is stored.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from appliance.errors import ConfigError, EstimatorError, InputError
from appliance.estimator import CommandSpec, Estimator, EstimatorContext, OutputSpec, Result, Status
from appliance.validate import bounded
from drivers.samples import DeviceKind, Frame, Sample

if TYPE_CHECKING:
    import numpy as np

    from appliance.estimators.visitor.face import Box
    from appliance.estimators.visitor.live import LiveEnrolment
    from appliance.estimators.visitor.recognizer import Recognizer

log = logging.getLogger(__name__)

NO_PERSON = -1  # identity when the face is a stranger's or there is no face


@dataclass(frozen=True, slots=True)
class VisitorParams:
    model_file: str = bounded("", help="enrolment file from 'fieldsense visitor enroll' (empty or "
                                       "missing: faces found and timed, everyone a stranger)")
    far: float = bounded(0.1, low=1e-4, high=0.9999,
                         help="target false-accept rate: share of strangers' faces taken for someone")
    detect_scale: float = bounded(0.5, low=0.1, high=1.0,
                                  help="faces are searched on the frame scaled by this (faster)")
    min_face_px: int = bounded(60, low=20, high=2000, help="smallest face side found (frame px)")
    full_search_s: float = bounded(0.5, low=0.0, high=60.0,
                                   help="the whole frame is searched this often (s); between, only "
                                        "around the last face")
    gone_after_s: float = bounded(1.0, low=0.0, high=60.0,
                                  help="a face missing this long (s) has left: the dwell time restarts")
    live_enrolment: bool = bounded(False, help="allow the enroll_face and remove_person commands "
                                               "(they rewrite model_file)")
    enrol_frames: int = bounded(5, low=1, high=50, help="faces an enroll_face command captures")
    enrol_interval_s: float = bounded(0.3, low=0.0, high=10.0,
                                      help="least time (s) between two captured faces")
    enrol_timeout_s: float = bounded(10.0, low=0.5, high=600.0,
                                     help="an enrol capture with no face this long (s) fails")


class VisitorEstimator(Estimator):
    type_name = "visitor"
    inputs = {"camera": DeviceKind.CAMERA}
    outputs = (
        OutputSpec("face_present", "", "uint16", 0, 1, "1 when a face is in front of the kiosk",
                   labels=("no_face", "face")),
        OutputSpec("face_count", "", "uint16", 0, 100, "frontal faces in the frame"),
        OutputSpec("identity", "", "int16", -1, 32767,
                   "enrolled person's index (enrolment order, 0-based) of the largest face; -1 stranger "
                   "or no face"),
        OutputSpec("confidence", "", "float32", 0.0, 1.0,
                   "probability that a stranger's face scores lower than the largest face"),
        OutputSpec("box_x", "px", "float32", 0.0, 1e5, "largest face box, left edge (frame px)"),
        OutputSpec("box_y", "px", "float32", 0.0, 1e5, "largest face box, top edge (frame px)"),
        OutputSpec("box_w", "px", "float32", 0.0, 1e5, "largest face box width (frame px)"),
        OutputSpec("box_h", "px", "float32", 0.0, 1e5, "largest face box height (frame px)"),
        OutputSpec("dwell_s", "s", "float32", 0.0, 1e7, "time a face has been in front of the kiosk"),
        OutputSpec("people_enrolled", "", "uint16", 0, 65535, "people in the enrolment file"),
        OutputSpec("enrol_state", "", "uint16", 0, 3, "live enrolment: the last enroll_face's state",
                   labels=("idle", "capturing", "enrolled", "failed")),
    )
    commands = (CommandSpec("reload_model", 1, 1,
                            "1: read the enrolment file again (after enroll or remove)"),
                CommandSpec("enroll_face", 0, 9999,
                            "N: capture the face in front of the kiosk (enrol_frames faces, features "
                            "only) as person N (an enrolled N is replaced, the next free N added); "
                            "refused unless live_enrolment"),
                CommandSpec("remove_person", 0, 9999,
                            "N: remove person N from model_file (later ones move down one); refused "
                            "unless live_enrolment"))
    Params = VisitorParams

    def __init__(self, params: VisitorParams, context: EstimatorContext) -> None:
        super().__init__(params, context)
        self.recognizer = self._load()
        self.live: LiveEnrolment | None = None
        self._box: Box | None = None  # the face followed between whole-frame searches
        self._searched: float | None = None  # frame time of the last whole-frame search
        self._count = 0  # faces found by that search
        self._first_seen: float | None = None
        self._last_seen: float | None = None

    def _load(self) -> Recognizer | None:
        self._people = 0  # people in the file (recognised from three on)
        if not self.params.model_file:
            return None
        from appliance.estimators.visitor import store  # numpy work: not at import
        from appliance.estimators.visitor.recognizer import Recognizer

        path = Path(self.params.model_file)
        if not path.exists():  # erased, or nobody enrolled yet: everyone is a stranger
            log.warning("%s: no enrolment file %s: every face is a stranger", self.context.name, path)
            return None
        try:
            enrolment = store.load(path, "model_file")
            self._people = len(enrolment.names)
            if len(enrolment.names) < 3:
                log.warning("%s: %d enrolled in %s, three are needed: every face is a stranger",
                            self.context.name, len(enrolment.names), path)
                return None
            return Recognizer(enrolment, self.params.far)
        except InputError as exc:
            raise ConfigError(f"estimators.{self.context.name}.model_file: {exc}") from exc

    def command(self, name: str, value: int) -> None:
        if name == "reload_model":
            self._reload()
        elif name in ("enroll_face", "remove_person"):
            live = self._live(name)
            if name == "enroll_face":
                live.start(value)
            else:
                live.remove(value)
                self._reload()
        else:
            super().command(name, value)

    def _reload(self) -> None:
        try:
            self.recognizer = self._load()
        except ConfigError as exc:
            raise EstimatorError(str(exc)) from exc

    def _live(self, command: str) -> LiveEnrolment:
        if not self.params.live_enrolment:
            raise EstimatorError(f"{self.context.name}: {command} refused: live_enrolment is off")
        if not self.params.model_file:
            raise EstimatorError(f"{self.context.name}: {command} needs model_file")
        if self.live is None:
            from appliance.estimators.visitor.live import LiveEnrolment

            p = self.params
            self.live = LiveEnrolment(Path(p.model_file), p.enrol_frames, p.enrol_interval_s,
                                      p.enrol_timeout_s)
        return self.live

    def _estimate(self, inputs: Mapping[str, Sample | None], now: float) -> Result:
        frame = inputs["camera"]
        if not isinstance(frame, Frame):
            raise EstimatorError(f"{self.context.name}: camera input is not a frame")
        import cv2

        from appliance.estimators.visitor import face

        image = frame.image
        grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        box, count = self._find(grey, frame.timestamp)
        crop = face.face_crop(grey, box) if box is not None else None
        if self.live is not None and self.live.offer(crop, frame.timestamp):
            self._reload()
        enrol = int(self.live.state) if self.live is not None else 0
        people = self._people
        dwell = self._dwell(frame.timestamp, box is not None)
        if box is None or crop is None:
            return Result({"face_present": 0, "face_count": 0, "identity": NO_PERSON, "confidence": 0.0,
                           "box_x": 0.0, "box_y": 0.0, "box_w": 0.0, "box_h": 0.0, "dwell_s": 0.0,
                           "people_enrolled": people, "enrol_state": enrol}, Status.NOT_VISIBLE, 0.0,
                          frame.timestamp, "no face")
        identity, confidence = NO_PERSON, 0.0
        if self.recognizer is not None:
            answer = self.recognizer.identify(crop)
            identity, confidence = answer.person, answer.confidence
        values = {"face_present": 1, "face_count": min(count, 100), "identity": identity,
                  "confidence": confidence, "box_x": float(box.x), "box_y": float(box.y),
                  "box_w": float(box.w), "box_h": float(box.h), "dwell_s": dwell,
                  "people_enrolled": people, "enrol_state": enrol}
        return Result(values, Status.VALID, confidence, frame.timestamp)

    def _find(self, grey: np.ndarray, t: float) -> tuple[Box | None, int]:
        """The largest face and the face count: the whole frame searched every
        ``full_search_s`` and whenever the face is lost, otherwise only around the last box."""
        from appliance.estimators.visitor import face

        p = self.params
        if self._box is not None and self._searched is not None and t - self._searched < p.full_search_s:
            near = face.detect_near(grey, self._box, p.min_face_px)
            if near is not None:
                self._box = near
                return near, max(self._count, 1)
        boxes = face.detect_faces(grey, p.min_face_px, p.detect_scale)
        self._searched, self._count = t, len(boxes)
        self._box = boxes[0] if boxes else None
        return self._box, len(boxes)

    def _dwell(self, t: float, present: bool) -> float:
        """Seconds since the present face arrived (0 without one); absences shorter than
        ``gone_after_s`` (a missed detection, a turned head) do not restart it."""
        if not present:
            if self._last_seen is not None and t - self._last_seen > self.params.gone_after_s:
                self._first_seen = self._last_seen = None
            return 0.0
        arrived = self._last_seen is None or t - self._last_seen > self.params.gone_after_s
        if arrived or self._first_seen is None:
            self._first_seen = t
        self._last_seen = t
        return max(t - self._first_seen, 0.0)

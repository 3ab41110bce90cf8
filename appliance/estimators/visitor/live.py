"""Enrolment from the kiosk camera: the operator's ``enroll_face`` command captures the largest
face in a few frames, spaced apart so they differ (pose, expression), and stores their features
(never the frames) under a person index; ``remove_person`` deletes a person's rows. Both rewrite
the model file (mode 0600, atomically, ``store.save``) and are refused unless the estimator's
``live_enrolment`` is on.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path

import numpy as np

from appliance.errors import EstimatorError, InputError, OutputError
from appliance.estimators.visitor import store
from appliance.estimators.visitor.recognizer import enrolment_features

log = logging.getLogger(__name__)


class EnrolState(IntEnum):
    """The ``enrol_state`` output."""

    IDLE = 0
    CAPTURING = 1
    ENROLLED = 2  # the last capture was written to the model file
    FAILED = 3  # no face for ``timeout_s``, or the file could not be written (see the log)


@dataclass
class Capture:
    """One capture under way: the person index, the feature rows so far and when it started
    and last took a face (frame time, s)."""

    index: int
    started: float | None = None
    taken: float | None = None
    rows: list[np.ndarray] = field(default_factory=list)


@dataclass
class LiveEnrolment:
    """Captures and removals on ``path``: ``frames`` faces at least ``interval_s`` apart, a
    capture failing when no face has been taken for ``timeout_s``."""

    path: Path
    frames: int
    interval_s: float
    timeout_s: float
    state: EnrolState = EnrolState.IDLE
    capture: Capture | None = None

    def start(self, index: int) -> None:
        """Begin a capture for person ``index`` (an enrolled index is replaced, the next free one
        added); checked against the file now so a bad index is refused at once."""
        self._check_index(index, adding=True)
        self.capture = Capture(index)
        self.state = EnrolState.CAPTURING
        log.info("visitor: capturing %d faces for person %d", self.frames, index)

    def remove(self, index: int) -> None:
        """Delete person ``index``'s rows from the model file (later indices move down one)."""
        self._check_index(index, adding=False)
        try:
            store.save(store.load(self.path, "model_file").remove_at(index), self.path)
        except (InputError, OutputError) as exc:
            raise EstimatorError(f"remove_person {index}: {exc}") from exc
        log.info("visitor: person %d removed from %s", index, self.path)

    def offer(self, crop: np.ndarray | None, t: float) -> bool:
        """Give the capture this step's largest face (None: no face) at frame time ``t``;
        True when the model file was rewritten (the caller reloads it)."""
        capture = self.capture
        if capture is None:
            return False
        if capture.started is None:
            capture.started = capture.taken = t
        if crop is not None and (not capture.rows or t - (capture.taken or t) >= self.interval_s):
            capture.rows.append(enrolment_features(crop))
            capture.taken = t
        if len(capture.rows) >= self.frames:
            return self._finish(capture)
        if t - (capture.taken or t) > self.timeout_s:
            log.error("visitor: enrolment of person %d failed: no face for %.0f s", capture.index,
                      self.timeout_s)
            self.capture, self.state = None, EnrolState.FAILED
        return False

    def _finish(self, capture: Capture) -> bool:
        self.capture = None
        try:
            enrolment = store.load(self.path, "model_file") if self.path.exists() else store.EMPTY
            store.save(enrolment.put(capture.index, np.concatenate(capture.rows)), self.path)
        except (InputError, OutputError) as exc:
            log.error("visitor: enrolment of person %d failed: %s", capture.index, exc)
            self.state = EnrolState.FAILED
            return False
        log.info("visitor: person %d enrolled from %d faces into %s", capture.index,
                 len(capture.rows), self.path)
        self.state = EnrolState.ENROLLED
        return True

    def _check_index(self, index: int, adding: bool) -> None:
        try:
            people = len(store.load(self.path, "model_file").names) if self.path.exists() else 0
        except InputError as exc:
            raise EstimatorError(str(exc)) from exc
        if index > people or (index == people and not adding):
            raise EstimatorError(f"person index {index}: {people} enrolled"
                                 + (f", the next is {people}" if adding else ""))

"""Body motion (the torso's path over the wrist's) as part of the conformal nonconformity score: a
known arm movement made while the body moves (bending, stepping, jogging) is no gesture."""

from __future__ import annotations

import numpy as np
import pytest

from appliance.clock import RealClock
from appliance.estimator import EstimatorContext
from appliance.estimators.gesture.estimator import GestureEstimator, GestureParams
from appliance.estimators.gesture.exemplars import BODY_FLOOR, Calibration, calibrate
from appliance.estimators.gesture.segment import body_motion
from drivers.samples import TrackerBatch, TrackerRecord
from simulator.performer import Performer, Person


def _circle(n: int = 40) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0.0, 2.0, n)
    wrist = np.stack([30 * np.cos(np.pi * t), 30 * np.sin(np.pi * t), 0 * t], axis=1)
    return t, wrist


def test_body_motion_is_the_torso_path_over_the_wrist_path():
    t, wrist = _circle()
    still = np.zeros((len(t), 3))
    assert body_motion(t, still, wrist) == pytest.approx(0.0, abs=1e-12)
    assert body_motion(t, wrist, wrist) == pytest.approx(1.0, rel=1e-6)  # torso travels as the hand
    assert body_motion(t, 0.25 * wrist, wrist) == pytest.approx(0.25, rel=1e-6)
    # the same motion at half the frame rate: the same figure (both paths on one t grid)
    assert body_motion(t[::2], 0.25 * wrist[::2], wrist[::2]) == pytest.approx(0.25, rel=0.05)
    assert body_motion(t, None, wrist) == 0.0
    assert body_motion(t, np.full((len(t), 3), np.nan), wrist) == 0.0


def test_the_combined_score_rejects_body_motion_at_the_conformal_rate():
    rng = np.random.default_rng(0)
    novelty, body = rng.uniform(0.5, 1.5, 200), rng.uniform(0.01, 0.2, 200)
    c = calibrate(novelty, body, persons=4, false_reject=0.02)
    assert c.novelty_scale == pytest.approx(np.median(novelty))
    assert c.body_scale == pytest.approx(max(np.median(body), BODY_FLOOR))
    assert np.mean([c.score(n, b) > c.threshold for n, b in zip(novelty, body, strict=True)]) <= 0.02
    typical = float(np.median(novelty))
    assert c.score(typical, 0.05) <= c.threshold  # an arm gesture with the body still
    assert c.score(typical, 0.8) > c.threshold  # the same shape while the body moves
    again = Calibration.from_dict(c.to_dict())
    assert again.score(typical, 0.8) == pytest.approx(c.score(typical, 0.8))
    assert again.at_rate(0.1).body_scale == c.body_scale
    # no body motion known (a recording without a torso): the novelty alone, as before
    plain = calibrate(novelty, np.zeros(200), persons=4, false_reject=0.02)
    assert plain.body_scale is None and plain.score(typical, 0.8) == typical


def test_the_live_estimator_measures_the_body_motion_of_each_gesture():
    estimator = GestureEstimator(GestureParams(), EstimatorContext("gesture", None, RealClock(), 30.0))
    take = Performer(Person.random(11, 0)).take(["point_right", "raise_hand"])
    shift = np.zeros((len(take.times), 3))
    shift[:, 0] = 40.0 * np.sin(2 * np.pi * 1.5 * take.times)  # the whole body swaying 40 cm at 1.5 Hz
    found = []
    for moved in (False, True):
        estimator.command("reset", 0)
        for k, t in enumerate(take.times):
            offset = shift[k] if moved else np.zeros(3)
            time_s = 1000.0 + 60 * moved + float(t)
            records = tuple(TrackerRecord(s + 1, tuple(take.positions[k, s] + offset), time_s,
                                          tuple(take.quaternions[k, s])) for s in range(4))
            before = estimator._count
            result = estimator.step({"tracker": TrackerBatch(records, timestamp=time_s, sequence=k + 1)}, 0.0)
            if estimator._count > before:
                found.append((moved, estimator.labels[result.values["gesture"]]))
    still = [label for moved, label in found if not moved]
    assert still == ["point_right", "raise_hand"]
    swaying = [label for moved, label in found if moved]
    assert swaying and set(swaying) == {"unknown"}

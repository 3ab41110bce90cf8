"""The tracker on drawn masks: births, ids kept through a merge and a split, deaths; both filters
and both of paper 06's likelihoods."""

import numpy as np
import pytest

from appliance.estimators.objects.classes import SizeAspectClassifier
from appliance.estimators.objects.contour import contour_of, observation_image, refine
from appliance.estimators.objects.tracker import Tracker, TrackerConfig

H, W = 80, 160


def _frame(boxes):
    """Mask and grey frame with filled rectangles (x, y, w, h, grey level)."""
    mask = np.zeros((H, W), bool)
    grey = np.full((H, W), 100, np.uint8)
    for x, y, w, h, level in boxes:
        mask[y:y + h, x:x + w] = True
        grey[y:y + h, x:x + w] = level
    return mask, grey


@pytest.mark.parametrize("likelihood", ["marginal", "blur"])
def test_refine_moves_a_contour_onto_its_object(likelihood):
    mask, grey = _frame([(60, 20, 12, 30, 200)])
    contour = contour_of(mask[20:50, 60:72])
    obs = observation_image(grey, mask)
    box, _ = refine(obs, contour, np.array([66.0 + 3, 35.0 - 2, 12, 30]), 2.0, likelihood, rounds=5)
    assert abs(box[0] - 66.0) < 1.0 and abs(box[1] - 35.0) < 1.0


def _run(filter_name, likelihood, frames=60):
    """Two people walk towards each other, overlap (one blob) and part."""
    tracker = Tracker(TrackerConfig(filter_name, likelihood, min_object_px=20), SizeAspectClassifier(), 10.0)
    seen = []
    for k in range(frames):
        a = (10 + 2 * k, 30, 10, 28, 220)
        b = (140 - 2 * k, 34, 10, 28, 40)
        mask, grey = _frame([a, b])
        tracks = tracker.step(mask, grey, k / 10.0)
        seen.append({tr.id: (tr.box.copy(), tr.state) for tr in tracks if tr.reported})
    return seen


@pytest.mark.parametrize("filter_name,likelihood", [("kalman", "marginal"), ("kalman", "blur"),
                                                     ("condensation", "marginal")])
def test_ids_survive_meeting_and_parting(filter_name, likelihood):
    seen = _run(filter_name, likelihood)
    before, after = seen[15], seen[-1]
    assert len(before) == 2 and len(after) == 2
    left_before = min(before, key=lambda i: before[i][0][0])
    right_after = max(after, key=lambda i: after[i][0][0])
    assert left_before == right_after  # the one that walked right kept its id
    assert any(state == "merged" for frame in seen for _, state in frame.values())
    assert set(after) == set(before)  # no new ids were born


def test_tracks_need_confirming_and_die_when_gone():
    tracker = Tracker(TrackerConfig(min_object_px=20, max_missed_s=0.3), SizeAspectClassifier(), 10.0)
    mask, grey = _frame([(50, 20, 10, 28, 220)])
    reported = [sum(tr.reported for tr in tracker.step(mask, grey, k / 10.0)) for k in range(4)]
    assert reported == [0, 0, 1, 1]  # confirmed on its third frame
    empty, grey = _frame([])
    for k in range(4, 10):
        tracks = tracker.step(empty, grey, k / 10.0)
    assert tracks == []


def test_class_vote_names_a_standing_person_and_a_car():
    tracker = Tracker(TrackerConfig(min_object_px=20), SizeAspectClassifier(), 10.0)
    for k in range(5):
        mask, grey = _frame([(10 + k, 20, 10, 30, 220), (90 + 3 * k, 50, 50, 20, 30)])
        tracks = tracker.step(mask, grey, k / 10.0)
    labels = sorted(tr.vote.label for tr in tracks)
    assert labels == ["person", "vehicle"]

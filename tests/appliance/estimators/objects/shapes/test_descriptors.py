"""The descriptors: a shape is nearest to itself turned, scaled and mirrored, not to another."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from appliance.errors import InputError
from appliance.estimators.objects.shapes import keypoints, symmetry
from appliance.estimators.objects.shapes.contour import outer_contour, read_mask, resample, shape_contour
from appliance.estimators.objects.shapes.height import HeightMatcher

from .conftest import draw


def test_contour_is_counter_clockwise_equally_spaced_and_the_largest_part():
    mask = draw("blob")
    mask[2:5, 2:5] = True  # a speck
    points = resample(outer_contour(mask), 64)
    assert points.shape == (64, 2)
    x, y = points[:, 0], points[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0
    steps = np.hypot(*np.diff(points, axis=0).T)
    assert steps.std() < 0.05 * steps.mean()
    assert points[:, 0].min() > 20  # the speck is not the shape


def test_read_mask_names_the_file_and_the_problem(tmp_path):
    empty, text = tmp_path / "empty.png", tmp_path / "notes.png"
    cv2.imwrite(str(empty), np.zeros((20, 20), np.uint8))
    text.write_text("not an image")
    with pytest.raises(InputError, match=r"empty\.png: the image has no shape"):
        read_mask(str(empty))
    with pytest.raises(InputError, match=r"notes\.png: not an image"):
        read_mask(str(text))


def _check_invariance(describe, distance):
    hand = describe(draw("hand"))
    changed = [
        describe(draw("hand", turn_deg=70)),
        describe(draw("hand", scale=0.5)),
        describe(draw("hand", mirror=True, turn_deg=-30)),
    ]
    others = [describe(draw("star")), describe(draw("blob"))]
    assert distance(hand, hand) == pytest.approx(0.0, abs=1e-6)
    worst_same = max(distance(hand, c) for c in changed)
    best_other = min(distance(hand, o) for o in others)
    assert worst_same < best_other


def test_height_functions_are_invariant_to_rotation_scale_and_mirror():
    matcher = HeightMatcher()
    _check_invariance(lambda m: matcher.describe(shape_contour(m, matcher.settings.points)), matcher.distance)


def test_height_distance_is_symmetric_enough_and_positive():
    matcher = HeightMatcher()
    a = matcher.describe(shape_contour(draw("hand"), 100))
    b = matcher.describe(shape_contour(draw("star"), 100))
    assert matcher.distance(a, b) > 0
    assert matcher.distance(a, b) == pytest.approx(matcher.distance(b, a), rel=0.25)


def test_symmetry_strings_link_curvature_extrema_and_match():
    star = symmetry.symmetry_string(shape_contour(draw("star"), 200))
    assert len(star.weights) >= 5 and star.weights.sum() == pytest.approx(2.0, abs=1.01)
    assert np.all(np.diff(star.positions) >= 0)
    turned = symmetry.symmetry_string(shape_contour(draw("star", turn_deg=40, scale=0.7), 200))
    blob = symmetry.symmetry_string(shape_contour(draw("blob"), 200))
    assert symmetry.string_distance(star, star) == pytest.approx(0.0, abs=1e-9)
    assert symmetry.string_distance(star, turned) < symmetry.string_distance(star, blob)


def test_attributed_keypoints_are_corners_coded_in_90_samples():
    codes = keypoints.describe(draw("star"))
    assert codes.codes.shape[1:] == (90, 2) and 5 <= len(codes.codes) <= keypoints.MAX_KEYPOINTS
    assert codes.codes.max() < keypoints.LEVELS
    _check_invariance(keypoints.describe, keypoints.distance)


def test_keypoint_votes_go_to_the_matching_exemplar():
    exemplars = [("hand", keypoints.describe(draw("hand"))), ("star", keypoints.describe(draw("star")))]
    tally = keypoints.votes(keypoints.describe(draw("hand", turn_deg=25)), exemplars)
    assert max(tally, key=tally.get) == "hand"

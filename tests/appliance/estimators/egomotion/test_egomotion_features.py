"""Feature detection: FAST run only over the buckets that still need corners finds the corners
a whole-image FAST finds there, and full buckets get none."""

import cv2
import numpy as np
import pytest

from appliance.estimators.egomotion import features
from appliance.estimators.egomotion.features import FeatureParams
from simulator.stereo_world import StereoWorld


def whole_image(image, params, occupied):
    """The reference: FAST over the whole image, then the same bucketing."""
    keypoints = cv2.FastFeatureDetector_create(params.fast_threshold, True).detect(image)
    points = np.array([k.pt for k in keypoints], np.float32)
    strength = np.array([k.response for k in keypoints], np.float32)
    border = params.window_px // 2 + 1
    h, w = image.shape
    inside = ((points[:, 0] >= border) & (points[:, 0] < w - border)
              & (points[:, 1] >= border) & (points[:, 1] < h - border))
    points = np.vstack([occupied, points[inside]])
    strength = np.concatenate([np.full(len(occupied), np.inf, np.float32), strength[inside]])
    keep = features.bucket(points, strength, (h, w), params.bucket_px, params.per_bucket)
    return points[keep[keep >= len(occupied)]]


def sorted_rows(points):
    return points[np.lexsort((points[:, 1], points[:, 0]))]


@pytest.mark.parametrize("whole_image_share", [0.0, 1.1])  # one detection / one per run
def test_detection_over_open_buckets_equals_whole_image_detection(whole_image_share, monkeypatch):
    monkeypatch.setattr(features, "WHOLE_IMAGE_SHARE", whole_image_share)
    image = features.grey(StereoWorld("lab", seed=0).render_index(3)[0])
    params = FeatureParams()
    first = features.detect(image, params)
    occupied = first[::3]  # some buckets full, some part full, some empty
    occupied = np.vstack([occupied, np.repeat(first[:1], params.per_bucket, axis=0)])
    found = features.detect(image, params, occupied)
    assert len(found) > 50
    assert np.array_equal(sorted_rows(found), sorted_rows(whole_image(image, params, occupied)))
    cell = lambda p: tuple(map(tuple, (p // params.bucket_px).astype(int)))  # noqa: E731
    assert cell(first[:1])[0] not in set(cell(found))  # a full bucket gets no new corner


def test_bucket_keeps_the_strongest_per_square_carried_first_ties_in_order():
    points = np.array([[1, 1], [2, 2], [3, 3], [50, 1], [51, 2], [4, 4], [52, 3]], float)
    strength = np.array([5.0, 9.0, 7.0, 1.0, 1.0, np.inf, 1.0])
    kept = features.bucket(points, strength, (48, 96), 48, 2)
    assert list(kept) == [5, 1, 3, 4]  # square 0: the carried (inf), then 9; square 1: first two ties

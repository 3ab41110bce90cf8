"""Detections kept only where their outline is an edge in the frame; line counts with hysteresis."""

import numpy as np

from appliance.estimators.objects.blobs import find_blobs, gradient, with_edges
from appliance.estimators.objects.geometry import LineCounter


def _textured(h=60, w=120, seed=0):
    rng = np.random.default_rng(seed)
    return np.clip(100 + rng.normal(0, 8, (h, w)), 0, 255).astype(np.uint8)


def test_a_ghost_in_the_mask_is_dropped_and_a_seen_object_kept_on_texture():
    grey = _textured()
    mask = np.zeros(grey.shape, bool)
    mask[20:40, 10:30] = True  # an object the frame shows
    grey[20:40, 10:30] = 180
    mask[20:40, 70:90] = True  # a ghost: in the mask, the frame there is the same texture
    blobs = find_blobs(mask, 20)
    kept = with_edges(blobs, gradient(grey), mask)
    assert len(blobs) == 2 and len(kept) == 1
    assert kept[0].box[0] < 60


def test_a_dark_object_on_darker_texture_is_an_edge_too():
    grey = _textured(seed=1) // 3
    mask = np.zeros(grey.shape, bool)
    mask[10:50, 50:62] = True
    grey[10:50, 50:62] = 8
    assert len(with_edges(find_blobs(mask, 20), gradient(grey), mask)) == 1


def _walk(counter, ys, height=20.0):
    for y in ys:
        counter.update({1: ((50.0, float(y)), height)})


def test_a_foot_that_lands_on_the_line_is_counted_once_and_jitter_adds_nothing():
    counter = LineCounter([(0.0, 0.5, 1.0, 0.5)], (100, 100))  # across at y = 50
    _walk(counter, [40, 45, 50, 50, 55, 60, 70])  # stops on the line, goes on
    assert counter.counts == [[1, 0]]  # drawn left to right: moving down is "ab"
    _walk(counter, [70, 52, 48, 53, 49, 54])  # a box bottom jittering about the line
    assert counter.total == 1


def test_walking_back_over_a_line_counts_again_and_tracks_count_apart():
    counter = LineCounter([(0.5, 0.0, 0.5, 1.0)], (100, 100))  # down the middle
    for x in (30, 40, 60, 70, 60, 40, 30):
        counter.update({1: ((float(x), 50.0), 20.0), 2: ((float(100 - x), 80.0), 20.0)})
    assert counter.counts == [[2, 2]]


def test_a_shadow_region_without_a_caster_beside_it_is_taken_for_a_dark_object():
    from appliance.estimators.objects.blobs import dark_objects

    objects = np.zeros((60, 120), bool)
    shadow = np.zeros((60, 120), bool)
    objects[10:30, 10:25] = True  # a light car ...
    shadow[24:34, 25:40] = True  # ... and its cast shadow beside it
    shadow[20:40, 80:100] = True  # a black car the segmenter called shadow, nothing beside it
    found = dark_objects(objects, shadow, find_blobs(objects, 20), 20)
    assert [tuple(b.box) for b in found] == [(90.0, 30.0, 20.0, 20.0)]


def test_the_tracker_follows_a_car_the_segmenter_calls_shadow():
    from appliance.estimators.objects.classes import SizeAspectClassifier
    from appliance.estimators.objects.tracker import Tracker, TrackerConfig

    tracker = Tracker(TrackerConfig(min_object_px=20), SizeAspectClassifier(), 10.0)
    for k in range(6):
        grey = _textured(seed=k)
        shadow = np.zeros(grey.shape, bool)
        shadow[20:40, 20 + 3 * k:40 + 3 * k] = True
        grey[shadow] = 10
        objects = np.zeros(grey.shape, bool)
        seen = [tr for tr in tracker.step(objects, grey, k / 10.0, shadow) if tr.reported]
    assert len(seen) == 1 and abs(seen[0].box[0] - 45.0) < 2.0  # last frame: x 35..55
    blind = Tracker(TrackerConfig(min_object_px=20, dark_objects=False), SizeAspectClassifier(), 10.0)
    for k in range(6):
        tracks = blind.step(objects, grey, k / 10.0, shadow)
    assert tracks == []


def test_a_mask_a_pixel_inside_or_outside_the_objects_edge_still_passes():
    grey = _textured(seed=2)
    grey[15:45, 40:70] = 170
    for grow in (-1, 1, 2):
        mask = np.zeros(grey.shape, bool)
        mask[15 - grow:45 + grow, 40 - grow:70 + grow] = True
        assert len(with_edges(find_blobs(mask, 20), gradient(grey), mask)) == 1, grow

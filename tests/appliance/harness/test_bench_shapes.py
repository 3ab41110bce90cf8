"""bench shapes: the protocols' scores read off a distance matrix, and a run on a tiny set laid
out as MPEG-7 (class folders of 01.png-10.png)."""

from __future__ import annotations

import argparse

import cv2
import numpy as np

from appliance.harness.bench import shapes
from tests.appliance.estimators.objects.shapes.conftest import draw


def test_bullseye_counts_class_mates_among_the_nearest_without_the_query():
    labels = np.repeat(np.arange(3), 10)
    matrix = np.where(labels[:, None] == labels[None, :], 0.1, 1.0)
    score, per_shape = shapes.bullseye(matrix, labels, np.arange(30))
    assert score == 1.0 and per_shape.shape == (30,)
    shuffled = np.random.default_rng(0).permutation(labels)
    wrong = np.where(shuffled[:, None] == shuffled[None, :], 0.1, 1.0)
    worse, _ = shapes.bullseye(wrong, labels, np.arange(30))
    assert worse < 0.7


def test_nearest_neighbour_uses_halves_as_gallery_and_queries():
    labels = np.repeat(np.arange(2), 10)
    instances = np.tile(np.arange(1, 11), 2)
    matrix = np.where(labels[:, None] == labels[None, :], 0.1, 1.0)
    assert shapes.nearest_neighbour(matrix, labels, instances, np.arange(20)) == 1.0
    matrix[:, instances <= 5] = 0.0  # gallery 1-5 all at 0: the first (class 0) wins every query
    assert shapes.nearest_neighbour(matrix, labels, instances, np.arange(20)) == 0.75  # (5 + 10) / 20


def test_a_run_on_a_small_set_reports_both_folds(tmp_path):
    for name, kind in (("a_hand", "hand"), ("b_star", "star"), ("c_blob", "blob")):
        (tmp_path / name).mkdir()
        for i in range(1, 11):
            mask = draw(kind, size=60, turn_deg=17 * i, scale=0.7 + 0.03 * i, mirror=i % 2 == 0)
            cv2.imwrite(str(tmp_path / name / f"{i:02d}.png"), mask.astype(np.uint8) * 255)
    args = argparse.Namespace(mpeg7=tmp_path, datasets=None, methods="hu,height", every=1, sim_seeds="",
                              sim_per_class=0, within_folds=False, timing_pairs=50, timing_only=False)
    out = shapes.run(args)
    assert out["classes"] == 3
    assert set(out["methods"]) == {"hu", *(f"height:{s:g}" for s in shapes.SKIPS)}
    assert out["methods"]["height:0.3"]["all"]["nn"] == 1.0
    assert set(out["height_chosen"]) == {"A", "B"}
    assert set(out["timing"]) == {"hu", "height"} and all(ms > 0 for ms in out["timing"].values())
    assert any("(held out)" in line for line in out["report"])

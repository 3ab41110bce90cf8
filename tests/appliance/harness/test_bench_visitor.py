import argparse

import cv2
import numpy as np
import pytest

from appliance.errors import DatasetError
from appliance.harness.bench import visitor
from tests.appliance.estimators.visitor.kiosk_faces import crops


def test_without_the_dataset_the_bench_says_it_skipped():
    figures = visitor.run(argparse.Namespace(orl=None, datasets=None))
    assert figures["report"] == ["orl: no dataset given (--orl DIR, or --datasets DIR), skipped"]


def test_a_folder_that_is_not_orl_is_an_error(tmp_path):
    with pytest.raises(DatasetError, match="s01"):
        visitor.run(argparse.Namespace(orl=str(tmp_path), datasets=None))


@pytest.mark.parametrize("peer", sorted(visitor.PEERS))
def test_the_peers_name_the_nearest_person(peer):
    faces = {i: [cv2.resize(c, (92, 112)) for c in crops(i, 4, 3)] for i in range(4)}
    images = [faces[i][k] for i in faces for k in range(3)]
    labels = np.repeat(np.arange(4), 3)
    model = visitor.PEERS[peer](images, labels)
    named = [model.nearest(faces[i][3])[0] for i in faces]
    assert sum(n == i for n, i in zip(named, faces, strict=True)) >= 3


def test_the_peer_threshold_gives_the_asked_known_accuracy():
    known = [(1, 1, 0.1), (1, 1, 0.3), (2, 2, 0.2), (2, 1, 0.05)]  # (truth, guess, distance)
    assert visitor.threshold_for(known, 0.5) == pytest.approx(0.2)
    assert visitor.threshold_for(known, 1.0) == float("inf")  # one is wrong at any threshold

"""SilhouetteClassifier: trained from masks by label, saved and loaded, names new masks."""

from __future__ import annotations

import numpy as np
import pytest

from appliance.errors import InputError
from appliance.estimators.objects.shapes.classifier import SilhouetteClassifier

from .conftest import draw


def _examples():
    return {
        "hand": [draw("hand"), draw("hand", turn_deg=20)],
        "star": [draw("star"), draw("star", scale=0.8)],
        "blob": [draw("blob")],
    }


def test_trained_model_names_new_masks_and_survives_a_round_trip(tmp_path):
    model = SilhouetteClassifier.train(_examples())
    assert model.classes == ["blob", "hand", "star"]
    label, distance = model.classify(draw("hand", turn_deg=-60, mirror=True, scale=0.6))
    assert label == "hand" and distance >= 0
    model.save(tmp_path / "model.npz")
    loaded = SilhouetteClassifier.load(tmp_path / "model.npz")
    assert loaded.labels == model.labels and loaded.settings == model.settings
    assert loaded.classify(draw("star", turn_deg=33)) == model.classify(draw("star", turn_deg=33))


def test_a_track_is_named_by_its_silhouettes_over_time():
    model = SilhouetteClassifier.train(_examples())
    frames = [draw("star", turn_deg=a) for a in (0, 15, 30)] + [draw("blob")]  # one frame spoilt
    assert model.classify_sequence(frames)[0] == "star"
    with pytest.raises(InputError):
        model.classify_sequence([])


def test_bad_masks_and_files_are_named(tmp_path):
    with pytest.raises(InputError, match="training silhouette 1 of 'hand'"):
        SilhouetteClassifier.train({"hand": [draw("hand"), np.zeros((30, 30), bool)]})
    model = SilhouetteClassifier.train(_examples())
    with pytest.raises(InputError, match="no shape"):
        model.classify(np.zeros((40, 40), bool))
    bad = tmp_path / "model.npz"
    bad.write_bytes(b"not a model")
    with pytest.raises(InputError, match=r"model\.npz: not a silhouette model"):
        SilhouetteClassifier.load(bad)

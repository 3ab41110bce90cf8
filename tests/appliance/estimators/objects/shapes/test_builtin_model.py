"""The built-in silhouette model is the shipped file `make shapes-model` writes, and it names
simulated silhouettes of a seed it was not trained on."""

from __future__ import annotations

import numpy as np

from appliance.cli import main
from appliance.estimators.objects.shapes.classifier import SilhouetteClassifier
from simulator.silhouettes import CLASSES, silhouette


def test_the_shipped_file_is_what_the_commands_write(tmp_path):
    sim, written = tmp_path / "sim", tmp_path / "model.npz"
    assert main(["simulate", "silhouettes", "--per-class", "40", "--seed", "0", "--out", str(sim)]) == 0
    assert main(["shapes", "train", str(sim), "--out", str(written)]) == 0
    fresh, shipped = SilhouetteClassifier.load(written), SilhouetteClassifier.builtin()
    assert shipped.labels == fresh.labels and shipped.settings == fresh.settings
    assert set(shipped.classes) == set(CLASSES)
    assert np.allclose(shipped.contours, fresh.contours, atol=1e-3)


def test_the_built_in_model_names_new_simulated_silhouettes():
    model = SilhouetteClassifier.builtin()
    rng = np.random.default_rng(7)
    right = sum(model.classify(silhouette(label, rng) > 0)[0] == label for label in CLASSES for _ in range(4))
    assert right >= 12  # of 16; the held-out figure is in docs/shapes.md

"""The built-in gesture model is a shipped data file written by the offline commands (``make
gesture-model``), and the runtime does not import the simulator."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from appliance.cli import main
from appliance.estimators.gesture import PAPER_GESTURES
from appliance.estimators.gesture.estimator import BUILTIN_MODEL, builtin_model
from appliance.estimators.gesture.model import GestureModel
from appliance.harness.gesture_training import simulated_instances


def test_the_shipped_file_is_what_the_commands_write(tmp_path):
    sim, written = tmp_path / "sim", tmp_path / "model.json"
    assert main(["simulate", "gestures", "--persons", "3", "--reps", "5", "--seed", "0",
                 "--out", str(sim)]) == 0
    assert main(["gesture", "train", str(sim), "--out", str(written)]) == 0
    fresh, shipped = GestureModel.load(written), GestureModel.load(BUILTIN_MODEL)
    assert shipped.version == 4 and shipped.labels == fresh.labels
    assert set(shipped.labels) == set(PAPER_GESTURES)
    assert shipped.params == fresh.params
    a, b = shipped.exemplars, fresh.exemplars
    assert a.settings == b.settings and list(a.labels) == list(b.labels)
    assert a.resampled == pytest.approx(b.resampled, abs=0.011)
    assert a.threshold == pytest.approx(b.threshold, rel=1e-3)
    assert a.temperature == pytest.approx(b.temperature, rel=1e-2)
    for x, y in zip(shipped.classes, fresh.classes, strict=True):
        assert x.primitives == y.primitives
        assert np.allclose(x.stats.mean, y.stats.mean, atol=1e-3)


def test_the_built_in_model_recognises_a_new_simulated_person():
    model = builtin_model()
    results = [(g, model.classify(x)) for g, xs in simulated_instances(9, 2, seed=4).items() for x in xs]
    assert np.mean([r.label == g for g, r in results]) >= 0.85
    assert all(min(r.distances, key=r.distances.get) == g for g, r in results)


def test_the_runtime_does_not_import_the_simulator():
    code = ("import sys, appliance.estimators.gesture.estimator as e; e.builtin_model(); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'simulator'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"

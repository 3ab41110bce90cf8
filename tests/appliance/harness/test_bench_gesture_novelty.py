"""The novelty-score replay: its v4 score must learn what ``fit_exemplars`` learns, and every score
must give shares and an AUC from nested folds on simulated persons."""

from dataclasses import replace

import numpy as np
import pytest

from appliance.estimators.gesture.exemplars import (
    SETTINGS_GRID,
    ExemplarSettings,
    channel_distances,
    fit_exemplars,
    relative_distances,
)
from appliance.harness.bench.gesture_novelty import SCORES, _fit, study, v4
from tests.appliance.harness.gesture_sets import simulated_rows

GESTURES = ("stop", "point_forward", "point_right", "move_closer", "raise_hand")


def test_channel_distances_add_up_to_the_models_distances():
    resampled, _, _ = simulated_rows(2, 1, GESTURES)
    settings = ExemplarSettings()
    positions, angles = channel_distances(resampled, settings)
    assert positions + settings.angles * angles == pytest.approx(relative_distances(resampled, settings))


def test_v4_score_learns_the_models_settings_and_threshold():
    resampled, labels, subjects = simulated_rows(3, 2)
    settings = ExemplarSettings()
    matrices = {(e["velocity"], e["window"]): channel_distances(resampled, replace(settings, **e))
                for e in SETTINGS_GRID}
    classes = np.array(sorted(set(labels.tolist())))
    key, _, threshold = _fit(v4, matrices, labels, subjects, np.arange(len(labels)), classes, settings)
    model, _ = fit_exemplars(resampled, labels.tolist(), [str(s) for s in subjects], settings,
                             tangents=(0.0,))  # the replay is the second round's score
    assert key == (model.settings.velocity, model.settings.window)
    assert threshold == pytest.approx(model.threshold)


def test_every_score_gives_shares_and_an_auc_from_the_nested_folds():
    resampled, labels, subjects = simulated_rows(3, 2, GESTURES)
    report: list[str] = []
    out = study(resampled, labels, subjects, report, ExemplarSettings())
    assert set(out) == set(SCORES) and len(report) == 1 + len(SCORES)
    for figures in out.values():
        assert len(figures["chosen"]) == 3 and len(figures["lost"]) == 3  # one fit per held-out person
        for share in ("closed", "known", "rejected"):
            assert 0.0 <= figures[share] <= 1.0
        assert set(figures["auc"]) == {"pooled", "s0", "s1", "s2"}
        assert all(0.0 <= v <= 1.0 for v in figures["auc"].values() if np.isfinite(v))

"""The threshold-rule replay: its version 4 rule must learn what ``fit_exemplars`` learns, and every
rule must give a curve of shares from nested folds on simulated persons."""

from dataclasses import replace

import numpy as np
import pytest

from appliance.estimators.gesture.exemplars import (
    SETTINGS_GRID,
    ExemplarSettings,
    fit_exemplars,
    relative_distances,
)
from appliance.harness.bench.gesture_threshold import RULES, _fit, pooled_quantile, study
from tests.appliance.harness.gesture_sets import simulated_rows

GESTURES = ("stop", "point_forward", "point_right", "move_closer")


def test_pooled_rule_learns_the_models_settings_and_threshold():
    resampled, labels, subjects = simulated_rows(3, 2)
    settings = ExemplarSettings()
    matrices = {(e["velocity"], e["window"]): relative_distances(resampled, replace(settings, **e))
                for e in SETTINGS_GRID}
    classes = np.array(sorted(set(labels.tolist())))
    key, contrast, threshold, _ = _fit(pooled_quantile, matrices, labels, subjects,
                                       np.arange(len(labels)), classes, settings)
    model, _ = fit_exemplars(resampled, labels.tolist(), [str(s) for s in subjects], settings,
                             tangents=(0.0,))  # the replay is the second round's score
    assert key == (model.settings.velocity, model.settings.window)
    assert contrast == model.settings.contrast
    assert threshold == pytest.approx(model.threshold)


def test_every_rule_gives_shares_from_the_nested_folds():
    resampled, labels, subjects = simulated_rows(3, 2, GESTURES)
    report: list[str] = []
    out = study(resampled, labels, subjects, report, ExemplarSettings())
    assert set(out) == set(RULES)
    for figures in out.values():
        assert len(figures["chosen"]) == 3  # one fit per held-out person
        for _scale, closed, known, rejected in figures["curve"]:
            assert 0.0 <= closed <= 1.0 and 0.0 <= known <= 1.0 and 0.0 <= rejected <= 1.0
        closed = [c for _, c, _, _ in figures["curve"]]
        assert closed == sorted(closed)  # a higher threshold rejects no more known gestures
    assert len(report) == 1 + len(RULES)

from concurrent.futures import Future

import numpy as np
import pytest

from appliance.estimators.shadow.evaluate import Counts
from appliance.harness.bench import shadow, shadow_cv


def test_sizes_take_the_videos_own_size_by_name():
    assert shadow.parse_size("native") is None
    assert shadow.parse_size("320x240") == (320, 240)
    with pytest.raises(SystemExit, match="not WxH"):
        shadow.parse_size("big")


def _counts(object_right: float, shadow_right: float) -> Counts:
    """Counts of one frame: 100 object and 100 shadow pixels, the given shares labelled right."""
    gt = np.zeros((10, 30), np.uint8)
    gt[:, :10], gt[:, 10:20] = 255, 50
    pred = gt.copy()
    pred[: round(10 * (1 - object_right)), :10] = 50
    pred[: round(10 * (1 - shadow_right)), 10:20] = 255
    counts = Counts()
    counts.add(pred, gt)
    return counts


def _done(method_counts: dict[str, Counts]) -> Future:
    future: Future = Future()
    future.set_result(("key", [], {m: {"counts": c, "ms_per_frame": 1.0} for m, c in method_counts.items()}))
    return future


def test_each_fold_chooses_on_a_users_source_and_reports_only_held_out_sources():
    # candidate a is better on the video, b on the simulated cases
    good, bad = _counts(0.9, 0.9), _counts(0.6, 0.6)
    pending = {}
    for name, video, sim in (("a", good, bad), ("b", bad, good)):
        pending[(name, "cdnet")] = [(_done({"best": video}), "best")]
        pending[(name, "cdnet@320")] = [(_done({"best": video}), "best")]
        job = _done({"best": sim, "best+light": sim})
        pending[(name, "sim")] = [(job, "best")]
        pending[(name, "sim+light")] = [(job, "best+light")]
    figures, text = shadow_cv.collect(pending)
    folds = figures["folds"]
    assert set(folds) == {"chosen on cdnet, held-out sim", "chosen on cdnet, held-out sim+light",
                          "chosen on sim, held-out cdnet", "chosen on sim, held-out cdnet@320"}
    assert folds["chosen on cdnet, held-out sim"]["candidate"] == "a"
    assert folds["chosen on sim, held-out cdnet"]["candidate"] == "b"
    assert folds["chosen on sim, held-out cdnet"]["F"] == pytest.approx(figures["table"]["b"]["cdnet"]["F"])
    assert any("training figure on sim" in line for line in text)


def test_every_cross_validation_candidate_is_a_valid_configuration():
    from appliance.estimators.shadow.foreground import Foreground
    from appliance.estimators.shadow.presets import preset

    for name, overrides in shadow_cv.GRID.items():
        config = preset("best", overrides)
        Foreground(config.foreground)  # raises ConfigError on a bad value
        for key, value in overrides.items():
            part, _, field = key.rpartition(".")
            assert getattr(getattr(config, part) if part else config, field) == value, name

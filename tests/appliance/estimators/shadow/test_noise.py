"""KNN's threshold from the camera's noise: a clean camera sees small differences."""

import numpy as np
import pytest

from appliance.errors import ConfigError
from appliance.estimators.shadow.foreground import Foreground, ForegroundConfig
from appliance.estimators.shadow.noise import noise_level

from .conftest import textured_background

PATCH = (slice(30, 60), slice(50, 90))


def test_noise_level_is_the_90th_percentile_of_the_squared_distance():
    rng = np.random.default_rng(0)
    background = np.full((240, 320, 3), 100.0, np.float32)
    frame = np.clip(background + rng.normal(0, 3.0, background.shape), 0, 255).astype(np.uint8)
    level = noise_level(frame, background, np.zeros((240, 320), np.uint8))
    # chi-square with 3 degrees of freedom: 90th percentile 6.25 (rounding to DN adds 1/12 a channel)
    assert level == pytest.approx(6.25 * (9.0 + 1 / 12), rel=0.15)


def test_noise_level_leaves_out_the_foreground_and_needs_samples():
    background = np.full((240, 320, 3), 100.0, np.float32)
    frame = background.astype(np.uint8)
    mask = np.zeros((240, 320), np.uint8)
    frame[:, :160] = 200  # a large object the mask holds
    mask[:, :160] = 255
    assert noise_level(frame, background, mask) == 0.0
    assert noise_level(frame, background, np.full((240, 320), 255, np.uint8)) is None


def _share_seen(config: ForegroundConfig) -> float:
    """A clean camera (1 DN noise); a patch 8 DN brighter in each channel (192 DN^2) appears."""
    ground = textured_background(96, 160, cell=16)
    rng = np.random.default_rng(1)
    model = Foreground(config)
    for index in range(122):
        frame = ground + rng.normal(0, 1.0, ground.shape)
        if index >= 120:
            frame[PATCH] += 8.0
        fg, _ = model.apply(np.clip(frame, 0, 255).astype(np.uint8))
    return float(fg[PATCH].mean())


def test_a_clean_camera_sees_small_differences_with_the_noise_threshold():
    assert _share_seen(ForegroundConfig(subtractor="knn", history=60)) < 0.1  # 192 < 400 DN^2
    assert _share_seen(ForegroundConfig(subtractor="knn", history=60, noise_threshold=4.0)) > 0.9


def test_the_noise_threshold_needs_knn_and_a_positive_factor():
    with pytest.raises(ConfigError, match="noise_threshold"):
        Foreground(ForegroundConfig(subtractor="mog2", noise_threshold=4.0))
    with pytest.raises(ConfigError, match="noise_threshold"):
        Foreground(ForegroundConfig(subtractor="knn", noise_threshold=-1.0))

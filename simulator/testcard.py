"""Test-card scenes: a colour gradient with a moving box (mono camera) and a textured wall seen
by a rectified stereo pair. Deterministic for a seed; each frame's truth is known."""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

from drivers.samples import Intrinsics, StereoCalibration
from simulator.scenario import Scenario

NOISE_BANK = 8  # precomputed noise frames, picked by frame index (cheap and deterministic)


def _intrinsics(device: dict[str, Any]) -> Intrinsics:
    width, height = int(device.get("width", 640)), int(device.get("height", 480))
    return Intrinsics(float(device.get("fx", 600.0)), float(device.get("fy", 600.0)),
                      width / 2.0, height / 2.0, width, height)


class TestCard:
    """BGR frames: gradient background, a box moving left to right, brightness gain
    ``1 - depth * (1 - cos(2 pi t / period)) / 2``; truth is the noiseless per-channel mean."""

    def __init__(self, scenario: Scenario, seed: int, **overrides: Any) -> None:
        device = {**scenario.device, **overrides}
        self.params = dict(scenario.scene_params)
        self.intrinsics = _intrinsics(device)
        self.fps = float(device.get("fps", 30.0))
        h, w = self.intrinsics.height, self.intrinsics.width
        rng = np.random.default_rng(seed)
        y, x = np.mgrid[0:h, 0:w].astype(np.float32)
        phase = rng.uniform(0, 1, 3)
        self._base = np.stack([
            60 + 120 * ((x / w + phase[0]) % 1.0),
            60 + 120 * ((y / h + phase[1]) % 1.0),
            60 + 120 * (((x + y) / (w + h) + phase[2]) % 1.0),
        ], axis=-1).astype(np.float32)
        self._box_colour = rng.uniform(20, 240, 3).astype(np.float32)
        sigma = float(self.params.get("noise_dn", 2.0))
        self._noise = rng.normal(0, sigma, (NOISE_BANK, h, w, 3)).astype(np.float32)

    def gain(self, t: float) -> float:
        period = float(self.params.get("swing_period_s", 20.0))
        depth = float(self.params.get("swing_depth", 0.25))
        return 1.0 - depth * (1.0 - math.cos(2 * math.pi * t / period)) / 2.0

    def clean(self, t: float) -> np.ndarray:
        h, w = self.intrinsics.height, self.intrinsics.width
        image = self._base.copy()
        size = max(8, h // 6)
        speed = float(self.params.get("box_speed_px_s", 80.0))
        x0 = int(speed * t) % max(1, w - size)
        y0 = h // 2 - size // 2
        image[y0:y0 + size, x0:x0 + size] = self._box_colour
        return image * self.gain(t)

    def render(self, t: float, index: int) -> np.ndarray:
        image = self.clean(t) + self._noise[index % NOISE_BANK]
        return np.clip(image, 0, 255).astype(np.uint8)

    def truth(self, t: float) -> dict[str, float]:
        b, g, r = self.clean(t).reshape(-1, 3).mean(axis=0)
        return {"mean_r": float(r), "mean_g": float(g), "mean_b": float(b), "gain": self.gain(t)}


class TestCardStereo:
    """A random-texture wall at ``depth_m``: the right image is the left shifted by the
    disparity ``fx * baseline / depth`` pixels; the texture drifts sideways."""

    def __init__(self, scenario: Scenario, seed: int, **overrides: Any) -> None:
        device = {**scenario.device, **overrides}
        self.params = dict(scenario.scene_params)
        intrinsics = _intrinsics(device)
        self.calibration = StereoCalibration(intrinsics, float(device.get("baseline_m", 0.075)))
        self.fps = float(device.get("fps", 30.0))
        rng = np.random.default_rng(seed)
        h, w = intrinsics.height, intrinsics.width
        coarse = rng.uniform(0, 255, (h // 4 + 2, w + 2)).astype(np.float32)
        self._texture = cv2.resize(coarse, (4 * w, h), interpolation=cv2.INTER_CUBIC)
        sigma = float(self.params.get("noise_dn", 2.0))
        self._noise = rng.normal(0, sigma, (NOISE_BANK, 2, h, w)).astype(np.float32)

    def disparity_px(self) -> float:
        k = self.calibration.intrinsics
        return k.fx * self.calibration.baseline_m / float(self.params.get("depth_m", 2.0))

    def render(self, t: float, index: int) -> tuple[np.ndarray, np.ndarray]:
        w = self.calibration.intrinsics.width
        offset = int(float(self.params.get("drift_px_s", 10.0)) * t) % (2 * w)
        d = round(self.disparity_px())
        left = self._texture[:, offset: offset + w]  # x_left - x_right = d
        right = self._texture[:, offset + d: offset + d + w]
        noise = self._noise[index % NOISE_BANK]
        return (np.clip(left + noise[0], 0, 255).astype(np.uint8),
                np.clip(right + noise[1], 0, 255).astype(np.uint8))

    def truth(self, t: float) -> dict[str, float]:
        return {"disparity_px": float(round(self.disparity_px())),
                "depth_m": float(self.params.get("depth_m", 2.0))}

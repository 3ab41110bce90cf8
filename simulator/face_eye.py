"""A face camera looking at a drawn face (``sim://face-eye``): skin-toned oval on a darker
background, brows, nose, mouth and two eye regions rendered by the eye scene
(:class:`simulator.eye.EyeScene`, both eyes share one gaze). The face drifts sideways and up and
down, so the eye regions must be tracked. OpenCV's Haar face and eye cascades fire on it.

The truth per frame gives, for the left and right eye in the image, the eye box (x, y, w, h)
and the pupil centre (frame pixels, origin top-left).
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

from drivers.samples import Intrinsics
from simulator.eye import EyeScene
from simulator.scenario import Scenario

BACKGROUND_DN, SKIN_DN, BROW_DN, NOSE_DN, MOUTH_DN = 90.0, 185.0, 105.0, 165.0, 70.0


class FaceEyeScene:
    """Renderer for the ``face_eye`` scene; grey uint8 frames of the device's width x height."""

    def __init__(self, scenario: Scenario, seed: int, **overrides: Any) -> None:
        device = {**scenario.device, **overrides}
        params = dict(scenario.scene_params)
        self.fps = float(device.get("fps", 15.0))
        self.width, self.height = int(device.get("width", 320)), int(device.get("height", 240))
        self.intrinsics = Intrinsics(float(device.get("fx", 300.0)), float(device.get("fy", 300.0)),
                                     self.width / 2, self.height / 2, self.width, self.height)
        self.size = float(params.get("face_px", 200.0))  # face height is 1.1 times this
        self.drift_px = tuple(params.get("drift_px", [30.0, 10.0]))  # amplitude x, y
        self.drift_hz = float(params.get("drift_hz", 0.2))
        self.eye_w, self.eye_h = int(0.26 * self.size), int(0.16 * self.size)
        eye_params = {k[4:]: v for k, v in params.items() if k.startswith("eye_")}
        eye_scenario = Scenario("face-eye/eye", scenario.kind, "eye", "eye regions of a face",
                                {"fps": self.fps}, eye_params)
        self.eye = EyeScene(eye_scenario, seed, width=self.eye_w, height=self.eye_h)
        self._noise = np.random.default_rng(seed).normal(0, float(params.get("noise_dn", 2.0)),
                                                         (4, self.height, self.width)).astype(np.float32)

    def centre(self, t: float) -> tuple[int, int]:
        """Face centre (px) at time ``t`` (s)."""
        phase = 2 * math.pi * self.drift_hz * t
        return (round(self.width / 2 + self.drift_px[0] * math.sin(phase)),
                round(self.height / 2 + self.drift_px[1] * math.sin(2 * phase)))

    def eye_boxes(self, t: float) -> list[tuple[int, int, int, int]]:
        """Left then right eye box in the image (x, y, w, h)."""
        cx, cy = self.centre(t)
        y = cy - int(0.12 * self.size) - self.eye_h // 2
        return [(cx + side * int(0.19 * self.size) - self.eye_w // 2, y, self.eye_w, self.eye_h)
                for side in (-1, 1)]

    def render(self, t: float, index: int) -> np.ndarray:
        s = self.size
        cx, cy = self.centre(t)
        image = np.full((self.height, self.width), BACKGROUND_DN, np.float32)
        cv2.ellipse(image, (cx, cy), (int(0.42 * s), int(0.55 * s)), 0, 0, 360, SKIN_DN, -1)
        eye = self.eye.render(t, index).astype(np.float32)
        for x, y, w, h in self.eye_boxes(t):
            image[y:y + h, x:x + w] = eye
            cv2.line(image, (x, y - int(0.06 * s)), (x + w, y - int(0.07 * s)), BROW_DN, max(2, int(s) // 30))
        cv2.ellipse(image, (cx, cy + int(0.08 * s)), (int(0.05 * s), int(0.1 * s)), 0, 0, 360, NOSE_DN, -1)
        cv2.ellipse(image, (cx, cy + int(0.3 * s)), (int(0.13 * s), int(0.035 * s)), 0, 0, 360, MOUTH_DN, -1)
        image = cv2.GaussianBlur(image, (0, 0), 1.0) + self._noise[index % len(self._noise)]
        return np.clip(image, 0, 255).astype(np.uint8)

    def truth(self, t: float) -> dict[str, Any]:
        eye = self.eye.truth(t)
        boxes = self.eye_boxes(t)
        out: dict[str, Any] = {"found": eye["found"]}
        for name, (x, y, w, h) in zip(("left", "right"), boxes, strict=True):
            out[f"{name}_box"] = (x, y, w, h)
            out[f"{name}_cx"], out[f"{name}_cy"] = x + eye["cx"], y + eye["cy"]
        return out

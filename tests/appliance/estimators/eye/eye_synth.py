"""Synthetic eye pictures the tests draw themselves (supersampled, so edges are sub-pixel)."""

from __future__ import annotations

import math

import cv2
import numpy as np

SS = 8


def draw(shape: tuple[int, int], ellipses: list[tuple[tuple[float, float, float, float, float], float]],
         background: float = 120.0, noise: float = 0.0, seed: int = 0,
         glints: tuple[tuple[float, float, float], ...] = ()) -> np.ndarray:
    """Filled ellipses ((cx, cy, semi-a, semi-b, theta rad), grey) in order, then glints
    (x, y, radius) at 250, noise sigma in DN; pixel centres at integer coordinates."""
    h, w = shape
    big = np.full((h * SS, w * SS), background, np.float32)
    for (cx, cy, a, b, th), grey in ellipses:
        centre = ((cx + 0.5) * SS - 0.5, (cy + 0.5) * SS - 0.5)
        cv2.ellipse(big, (centre, (2 * a * SS, 2 * b * SS), math.degrees(th)), float(grey), -1)
    for x, y, r in glints:
        cv2.circle(big, (round((x + 0.5) * SS), round((y + 0.5) * SS)), round(r * SS), 250.0, -1)
    small = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), 0.7)
    if noise:
        small = small + np.random.default_rng(seed).normal(0, noise, small.shape)
    return np.clip(small, 0, 255).astype(np.uint8)


def blink_sequence(tracker) -> list[tuple[bool, bool]]:
    """(pupil visible in truth, tracker found it) for frames 40-69 of the simulated ``eye``
    scene (seed 0), which hold a blink, fed to ``tracker`` in order."""
    from simulator.eye import EyeScene
    from simulator.scenario import load_scenario

    scene = EyeScene(load_scenario("eye"), 0)
    seen = []
    for index in range(40, 70):
        t = index / scene.fps
        detection = tracker.track(scene.render(t, index + 1))
        seen.append((bool(scene.truth(t)["found"]), detection.found))
    return seen

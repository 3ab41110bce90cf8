"""Synthetic frames: a textured background, a shadow (the same texture darker and bluer) and
an object (a new dark texture), each given as a mask."""

from __future__ import annotations

import cv2
import numpy as np
import pytest


def textured_background(h: int = 192, w: int = 320, seed: int = 0, cell: int = 4) -> np.ndarray:
    rng = np.random.default_rng(seed)
    coarse = rng.uniform(0, 1, (h // cell, w // cell, 3)).astype(np.float32)
    texture = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    return np.clip(90 + 110 * texture, 0, 255).astype(np.float32)


@pytest.fixture
def scene() -> dict[str, np.ndarray]:
    """background (float BGR), frame (uint8), shadow mask, object mask; 320 px wide (the
    nominal width the size-dependent settings are written for)."""
    bg = textured_background()
    h, w = bg.shape[:2]
    shadow = np.zeros((h, w), bool)
    shadow[40:140, 25:125] = True
    obj = np.zeros((h, w), bool)
    obj[40:140, 190:290] = True
    frame = bg.copy()
    frame[shadow] *= np.array([0.6, 0.5, 0.45], np.float32)  # B, G, R: darker and bluer
    other = textured_background(seed=7, cell=2)
    frame[obj] = 0.45 * other[obj]
    noise = np.random.default_rng(1).normal(0, 1.0, frame.shape)
    frame = np.clip(frame + noise, 0, 255).astype(np.uint8)
    return {"background": bg, "frame": frame, "shadow": shadow, "object": obj}

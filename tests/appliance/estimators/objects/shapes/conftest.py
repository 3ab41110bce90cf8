"""Small drawn silhouettes for the shape tests."""

from __future__ import annotations

import cv2
import numpy as np


def draw(
    kind: str, size: int = 120, turn_deg: float = 0.0, scale: float = 1.0, mirror: bool = False
) -> np.ndarray:
    """A binary mask of a simple shape: 'star', 'hand' (a palm with three fingers), 'blob'."""
    img = np.zeros((size * 2, size * 2), np.uint8)
    c = np.array([size, size], float)
    r = size * 0.6 * scale
    if kind == "star":
        angles = np.linspace(0, 2 * np.pi, 10, endpoint=False)
        radii = np.where(np.arange(10) % 2 == 0, r, r * 0.45)
        pts = c + np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)
        cv2.fillPoly(img, [pts.astype(np.int32)], 255)
    elif kind == "hand":
        cv2.rectangle(
            img, (int(c[0] - r * 0.5), int(c[1])), (int(c[0] + r * 0.5), int(c[1] + r * 0.7)), 255, -1
        )
        for k, dx in enumerate((-0.38, 0.0, 0.38)):
            top = c[1] - r * (0.6 + 0.25 * (k == 1))
            cv2.rectangle(
                img,
                (int(c[0] + dx * r - r * 0.1), int(top)),
                (int(c[0] + dx * r + r * 0.1), int(c[1])),
                255,
                -1,
            )
        cv2.rectangle(
            img,
            (int(c[0] + r * 0.5), int(c[1] + r * 0.1)),
            (int(c[0] + r * 0.9), int(c[1] + r * 0.25)),
            255,
            -1,
        )  # a thumb: the shape is not mirror symmetric
    else:
        cv2.ellipse(img, (int(c[0]), int(c[1])), (int(r), int(r * 0.5)), 0, 0, 360, 255, -1)
    if mirror:
        img = np.ascontiguousarray(img[:, ::-1])
    turn = cv2.getRotationMatrix2D((size, size), turn_deg, 1.0)
    return cv2.warpAffine(img, turn, img.shape[::-1]) > 127

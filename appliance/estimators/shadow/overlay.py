"""A picture a user can look at: the frame with objects and shadows tinted and boxes drawn."""

from __future__ import annotations

import cv2
import numpy as np

from appliance.estimators.shadow import OBJECT, SHADOW

OBJECT_TINT = (0, 0, 255)  # BGR: red
SHADOW_TINT = (255, 128, 0)  # BGR: blue
OBJECT_BOX = (0, 255, 0)  # the object alone
WITH_SHADOW_BOX = (0, 255, 255)  # the object with its cast shadow
ALPHA = 0.45


def draw_overlay(frame: np.ndarray, labels: np.ndarray, min_object_px: int = 30) -> np.ndarray:
    """``frame`` (BGR uint8) with object pixels tinted red, shadow pixels blue; per foreground
    blob holding at least ``min_object_px`` object pixels, a green box round the object and a
    yellow one round the object with its shadow."""
    out = frame.copy()
    for code, tint in ((OBJECT, OBJECT_TINT), (SHADOW, SHADOW_TINT)):
        mask = labels == code
        if mask.any():
            blend = (1.0 - ALPHA) * out[mask] + ALPHA * np.array(tint, np.float32)
            out[mask] = blend.astype(np.uint8)
    _, blobs, stats, _ = cv2.connectedComponentsWithStats((labels > 0).astype(np.uint8), connectivity=8)
    for blob in range(1, len(stats)):
        x, y, w, h = (int(v) for v in stats[blob, :4])
        mine = (blobs[y:y + h, x:x + w] == blob) & (labels[y:y + h, x:x + w] == OBJECT)
        if int(mine.sum()) < min_object_px:
            continue
        ys, xs = np.nonzero(mine)
        cv2.rectangle(out, (x, y), (x + w - 1, y + h - 1), WITH_SHADOW_BOX, 1)
        cv2.rectangle(out, (x + int(xs.min()), y + int(ys.min())),
                      (x + int(xs.max()), y + int(ys.max())), OBJECT_BOX, 1)
    return out

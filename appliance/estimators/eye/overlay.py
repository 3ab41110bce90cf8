"""Overlays for ``eye track --overlay DIR``: the frame in colour with the fitted ellipse (green
when found, red when not), its centre, the glints (cyan crosses) and the confidence."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from appliance.errors import OutputError
from appliance.estimators.eye.detect import Detection

FOUND_BGR = (0, 220, 0)
MISSED_BGR = (0, 0, 255)
GLINT_BGR = (255, 255, 0)


def draw(image: np.ndarray, detection: Detection, offset: tuple[int, int] = (0, 0)) -> np.ndarray:
    """A BGR copy of ``image`` with the detection drawn on it; ``offset`` of the eye region (px)."""
    canvas = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image[..., :3].copy()
    thick = max(1, round(min(canvas.shape[:2]) / 240))
    colour = FOUND_BGR if detection.found else MISSED_BGR
    e = detection.ellipse
    if e is not None and np.isfinite(e.vector()).all():
        e = e.shifted(*offset)
        points = np.round(e.points(96)).astype(np.int32)
        cv2.polylines(canvas, [points], True, colour, thick, cv2.LINE_AA)
        cv2.drawMarker(canvas, (round(e.cx), round(e.cy)), colour, cv2.MARKER_CROSS, 4 * thick + 2, thick)
    for x, y in detection.glints:
        cv2.drawMarker(canvas, (round(x + offset[0]), round(y + offset[1])), GLINT_BGR,
                       cv2.MARKER_TILTED_CROSS, 4 * thick + 2, thick)
    label = f"{'found' if detection.found else 'none'} {detection.confidence:.2f}"
    scale = max(0.35, min(canvas.shape[:2]) / 500)
    cv2.putText(canvas, label, (3, 3 + math.ceil(22 * scale)), cv2.FONT_HERSHEY_SIMPLEX, scale, colour,
                thick, cv2.LINE_AA)
    return canvas


def write(folder: Path, name: str, canvas: np.ndarray) -> Path:
    """Write ``canvas`` as ``folder/<stem of name>.png`` (video frames: ``video_<index>.png``)."""
    stem = Path(name.replace(":", "_")).stem
    path = folder / f"{stem}.png"
    if not cv2.imwrite(str(path), canvas):
        raise OutputError(f"--overlay {folder}: cannot write {path.name}")
    return path

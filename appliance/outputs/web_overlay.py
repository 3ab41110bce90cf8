"""Pictures for the page: each device's latest sample with its estimators' results drawn over it.

A camera frame gets the overlays of every estimator reading that camera (the pupil ellipse,
objects and their cast shadows in two colours, the sun's direction and the sun/sky ratio, the
stereo features tracked and the rig's motion); a tracker, which has no image, gets a drawing of
the wrist's path with the last gesture label. Everything is drawn on a copy, in BGR.
"""

from __future__ import annotations

import functools
import math
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

import cv2
import numpy as np

from appliance.estimator import Result
from drivers.samples import Frame, StereoFrame, TrackerBatch

OBJECT_BGR = (40, 40, 230)  # red: moving objects
SHADOW_BGR = (230, 120, 30)  # blue: their cast shadows
TEXT_BGR = (255, 255, 255)
ACCENT_BGR = (40, 220, 255)  # yellow: pupil, sun, features
TRACK_SIZE = (320, 240)  # the tracker drawing, px
COLOUR_DRAWINGS = ("shadow",)  # tints that mean nothing in grey
PATH_LENGTH = 240  # wrist positions kept for the drawing (2 s at 120 records/s)


def ink(image: np.ndarray, colour: tuple[int, int, int]) -> tuple[int, ...]:
    """``colour`` on a colour image; white on a grey one (drawn and encoded as one channel)."""
    return colour if image.ndim == 3 else (255,)


def bgr(image: np.ndarray) -> np.ndarray:
    """A BGR uint8 copy of a grey or colour image."""
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    return np.ascontiguousarray(image[..., :3]).copy()


def text(image: np.ndarray, line: int, words: str) -> None:
    """Write ``words`` on line ``line`` (0 at the top), white on a dark band."""
    y = 18 + 18 * line
    (width, _), _ = cv2.getTextSize(words, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
    cv2.rectangle(image, (4, y - 13), (10 + width, y + 5), (0, 0, 0), -1)
    cv2.putText(image, words, (7, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, ink(image, TEXT_BGR), 1,
                cv2.LINE_AA)


def _value(result: Result | None, name: str) -> float | None:
    if result is None or name not in result.values:
        return None
    value = float(result.values[name])
    return value if math.isfinite(value) else None


def draw_eye(image: np.ndarray, result: Result | None, line: int) -> None:
    if result is None:
        return
    found = _value(result, "found")
    x, y = _value(result, "pupil_x"), _value(result, "pupil_y")
    major, minor, angle = (_value(result, k) for k in ("axis_major", "axis_minor", "angle"))
    if found and x is not None and y is not None and major and minor and angle is not None:
        centre = (round(x), round(y))
        axes = (max(1, round(major / 2)), max(1, round(minor / 2)))
        cv2.ellipse(image, centre, axes, angle, 0, 360, ink(image, ACCENT_BGR), 2, cv2.LINE_AA)
        cv2.drawMarker(image, centre, ink(image, ACCENT_BGR), cv2.MARKER_CROSS, 10, 1)
    confidence = _value(result, "confidence")
    text(image, line, f"eye: {result.status.name.lower()}"
         + (f", confidence {confidence:.2f}" if confidence is not None else ""))


@functools.lru_cache(maxsize=4)
def _tint(labels: _Labels) -> tuple[tuple[slice, slice], np.ndarray, np.ndarray]:
    """The box holding every labelled pixel of a label image, with its colour layer and mask
    there (computed once per label image)."""
    mask = (labels.image > 0).astype(np.uint8)
    x, y, w, h = cv2.boundingRect(mask)
    box = (slice(y, y + h), slice(x, x + w))
    layer = np.zeros((h, w, 3), np.uint8)
    layer[labels.image[box] == 255] = OBJECT_BGR
    layer[labels.image[box] == 50] = SHADOW_BGR
    return box, layer, mask[box]


class _Labels:
    """A label image, hashed by identity (the estimator publishes a new array each time)."""

    def __init__(self, image: np.ndarray) -> None:
        self.image = image

    def __hash__(self) -> int:
        return id(self.image)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _Labels) and other.image is self.image


def draw_shadow(image: np.ndarray, result: Result | None, labels: np.ndarray | None,
                line: int) -> None:
    if labels is not None and labels.shape[:2] == image.shape[:2]:
        box, layer, mask = _tint(_Labels(labels))
        if mask.size:
            region = image[box]
            blended = cv2.addWeighted(layer, 0.45, region, 0.55, 0.0)
            cv2.copyTo(blended, mask, region)
    if result is None:
        return
    objects = _value(result, "objects")
    shadow = _value(result, "shadow_fraction")
    text(image, line, f"shadow: {result.status.name.lower()}"
         + (f", {int(objects)} objects" if objects is not None else "")
         + (f", shadow {100 * shadow:.1f} %" if shadow is not None else "")
         + "  (red object, blue shadow)")


def draw_illumination(image: np.ndarray, result: Result | None, line: int) -> None:
    if result is None:
        return
    azimuth, elevation = _value(result, "sun_azimuth_deg"), _value(result, "sun_elevation_deg")
    ratio = _value(result, "direct_ambient_ratio")
    width = image.shape[1]
    centre, radius = (width - 40, 40), 30
    cv2.circle(image, centre, radius, ink(image, TEXT_BGR), 1, cv2.LINE_AA)
    cv2.putText(image, "N", (centre[0] - 4, centre[1] - radius - 3), cv2.FONT_HERSHEY_SIMPLEX,
                0.35, ink(image, TEXT_BGR), 1, cv2.LINE_AA)
    if azimuth is not None and elevation is not None and elevation > -5.0:
        reach = radius * math.cos(math.radians(max(elevation, 0.0)))  # the zenith at the centre
        tip = (round(centre[0] + reach * math.sin(math.radians(azimuth))),
               round(centre[1] - reach * math.cos(math.radians(azimuth))))
        cv2.line(image, centre, tip, ink(image, ACCENT_BGR), 2, cv2.LINE_AA)
        cv2.circle(image, tip, 4, ink(image, ACCENT_BGR), -1, cv2.LINE_AA)
    words = f"light: {result.status.name.lower()}"
    if azimuth is not None and elevation is not None:
        words += f", sun az {azimuth:.0f} el {elevation:.0f} deg"
    if ratio is not None:
        words += f", sun/sky {ratio:.2f}"
    text(image, line, words)


def draw_egomotion(image: np.ndarray, result: Result | None, line: int) -> None:
    if result is None:
        return
    features = result.extra.get("features") if result.extra else None
    if isinstance(features, np.ndarray) and features.ndim == 2 and features.shape[1] == 2:
        mark(image, features)
    speed, inliers = _value(result, "speed_m_s"), _value(result, "inliers")
    moved = _value(result, "camera_moved")
    text(image, line, f"egomotion: {result.status.name.lower()} {result.message}"
         + (f", {int(inliers)} inliers" if inliers is not None else "")
         + (f", {speed:.2f} m/s" if speed is not None else "")
         + (", CAMERA MOVED" if moved else ""))


def mark(image: np.ndarray, points: np.ndarray, colour: tuple[int, int, int] = ACCENT_BGR) -> None:
    """A 3x3 dot at each (x, y) of ``points`` (px), all at once."""
    height, width = image.shape[:2]
    xy = np.round(points[np.isfinite(points).all(axis=1)]).astype(np.int64)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            x, y = xy[:, 0] + dx, xy[:, 1] + dy
            inside = (x >= 0) & (x < width) & (y >= 0) & (y < height)
            image[y[inside], x[inside]] = ink(image, colour)


def draw_scene_stats(image: np.ndarray, result: Result | None, line: int) -> None:
    if result is None:
        return
    levels = [v for v in (_value(result, k) for k in ("mean_r", "mean_g", "mean_b")) if v is not None]
    rate = _value(result, "frame_rate")
    words = f"scene: {result.status.name.lower()}"
    if len(levels) == 3:
        words += " RGB " + "/".join(f"{v:.0f}" for v in levels)
    if rate is not None:
        words += f", {rate:.1f} fps"
    text(image, line, words)


class WristPath:
    """The last positions of one tracker station, drawn in the x-y plane (cm, autoscaled)."""

    def __init__(self, station: int) -> None:
        self.station = station
        self.points: deque[tuple[float, float]] = deque(maxlen=PATH_LENGTH)
        self.sequence = -1

    def add(self, batch: TrackerBatch) -> None:
        records = [r for r in batch.records if r.station == self.station]
        if not records and self.station in batch.latest and batch.sequence != self.sequence:
            records = [batch.latest[self.station]]
        self.sequence = batch.sequence
        for record in records:
            self.points.append((float(record.position[0]), float(record.position[1])))

    def draw(self, label: str) -> np.ndarray:
        width, height = TRACK_SIZE
        image = np.full((height, width, 3), 24, np.uint8)
        if len(self.points) >= 2:
            path = np.array(self.points)
            low, high = path.min(axis=0), path.max(axis=0)
            scale = 0.8 * min(width, height) / max(float((high - low).max()), 10.0)
            middle = (low + high) / 2
            pixels = (path - middle) * scale * np.array([1.0, -1.0]) + (width / 2, height / 2)
            cv2.polylines(image, [pixels.round().astype(np.int32)], False, ACCENT_BGR, 2, cv2.LINE_AA)
            cv2.circle(image, tuple(int(v) for v in pixels[-1].round()), 5, OBJECT_BGR, -1)
        text(image, 0, f"wrist (station {self.station}), x-y plane")
        text(image, 1, f"last gesture: {label}")
        return image


# estimator type -> drawing function (image, latest result, line) for the camera it reads
DRAWINGS: Mapping[str, Callable[[np.ndarray, Result | None, int], None]] = {
    "eye": draw_eye,
    "illumination": draw_illumination,
    "egomotion": draw_egomotion,
    "scene_stats": draw_scene_stats,
}


def picture(sample: Any, readers: list[tuple[str, str]], latest: Mapping[str, Result],
            labels: Mapping[str, np.ndarray]) -> np.ndarray | None:
    """A camera or stereo sample with the overlays of its ``readers`` ((instance, type) pairs)."""
    # a grey camera stays grey (a third of the encoding) unless a reader's drawing needs colour
    colour = any(kind in COLOUR_DRAWINGS for _, kind in readers)
    if isinstance(sample, StereoFrame):
        pair = sample.left.shape == sample.right.shape
        image = np.hstack([sample.left, sample.right]) if pair else sample.left
    elif isinstance(sample, Frame):
        image = sample.image
    else:
        return None
    image = bgr(image) if colour or image.ndim == 3 else image.copy()
    for line, (name, kind) in enumerate(readers):
        result = latest.get(name)
        if kind == "shadow":
            draw_shadow(image, result, labels.get(name), line)
        elif kind in DRAWINGS:
            DRAWINGS[kind](image, result, line)
    return image


def scaled(image: np.ndarray, width: int | None) -> np.ndarray:
    """``image`` resized to ``width`` px wide (keeping its aspect), or as it is."""
    if not width or width == image.shape[1]:
        return image
    height = max(1, round(image.shape[0] * width / image.shape[1]))
    return cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)


def jpeg(image: np.ndarray, quality: int) -> bytes:
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return data.tobytes()

"""``foxglove.ImageAnnotations`` for results that belong on an image: the eye's pupil ellipse
(a closed polygon, with a point at its centre), the shadow estimator's object and shadow regions
(outlines of its label image when the step published one, and the objects' bounding boxes)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from appliance.estimator import Result

ELLIPSE_POINTS = 48
OBJECT_RGBA = (0.9, 0.15, 0.1, 1.0)  # red: objects (as the web page draws them)
SHADOW_RGBA = (0.1, 0.45, 0.9, 1.0)  # blue: their cast shadows
PUPIL_RGBA = (1.0, 0.8, 0.0, 1.0)
OUTLINE_EPSILON_PX = 1.5  # outlines simplified to within this many pixels (cv2.approxPolyDP)
MAX_OUTLINES = 64  # per kind of region, largest first


def ellipse_points(x: float, y: float, major: float, minor: float, angle_deg: float,
                   n: int = ELLIPSE_POINTS) -> list[tuple[float, float]]:
    """``n`` points on the ellipse of full axes ``major``, ``minor`` (px), the major axis at
    ``angle_deg`` from +x towards +y (image coordinates)."""
    a, b, t = major / 2.0, minor / 2.0, math.radians(angle_deg)
    c, s = math.cos(t), math.sin(t)
    out = []
    for k in range(n):
        u = 2.0 * math.pi * k / n
        px, py = a * math.cos(u), b * math.sin(u)
        out.append((x + c * px - s * py, y + s * px + c * py))
    return out


def _points(kind: int, points: Any, rgba: tuple[float, ...], stamp_ns: int,
            thickness: float = 2.0) -> Any:
    from foxglove_schemas_protobuf.Color_pb2 import Color
    from foxglove_schemas_protobuf.Point2_pb2 import Point2
    from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation

    annotation = PointsAnnotation(points=[Point2(x=float(x), y=float(y)) for x, y in points],
                                  outline_color=Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]),
                                  thickness=thickness)
    annotation.type = kind  # type: ignore[assignment]  # PointsAnnotation.Type's number
    annotation.timestamp.FromNanoseconds(stamp_ns)
    return annotation


def _value(result: Result, name: str) -> float | None:
    value = result.values.get(name)
    return float(value) if value is not None and math.isfinite(float(value)) else None


def eye_annotations(result: Result, stamp_ns: int) -> list[Any]:
    from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation

    x, y = _value(result, "pupil_x"), _value(result, "pupil_y")
    major, minor, angle = (_value(result, k) for k in ("axis_major", "axis_minor", "angle"))
    if not _value(result, "found") or None in (x, y, major, minor, angle):
        return []
    assert x is not None and y is not None and major and minor is not None and angle is not None
    return [_points(PointsAnnotation.LINE_LOOP, ellipse_points(x, y, major, minor, angle),
                    PUPIL_RGBA, stamp_ns),
            _points(PointsAnnotation.POINTS, [(x, y)], PUPIL_RGBA, stamp_ns, 4.0)]


def outlines(mask: np.ndarray) -> list[np.ndarray]:
    """Outer outlines of a boolean mask's regions, simplified, largest first."""
    import cv2

    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_SIMPLE)
    contours = sorted(contours, key=cv2.contourArea, reverse=True)[:MAX_OUTLINES]
    return [cv2.approxPolyDP(c, OUTLINE_EPSILON_PX, True).reshape(-1, 2) for c in contours]


def shadow_annotations(result: Result, stamp_ns: int) -> list[Any]:
    from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation

    from appliance.estimators.shadow import OBJECT, SHADOW

    out = []
    labels = result.extra.get("labels")
    if isinstance(labels, np.ndarray):
        for value, rgba in ((OBJECT, OBJECT_RGBA), (SHADOW, SHADOW_RGBA)):
            for outline in outlines(labels == value):
                if len(outline) >= 3:
                    out.append(_points(PointsAnnotation.LINE_LOOP, outline, rgba, stamp_ns))
    for rank in range(1, 4):
        for kind, rgba in (("obj", OBJECT_RGBA), ("objsh", SHADOW_RGBA)):
            box = [_value(result, f"{kind}{rank}_{k}") for k in ("x", "y", "w", "h")]
            if None in box or not box[2] or not box[3]:
                continue
            bx, by, bw, bh = (float(v) for v in box)  # type: ignore[arg-type]
            out.append(_points(PointsAnnotation.LINE_LOOP, [(bx, by), (bx + bw, by),
                                                             (bx + bw, by + bh), (bx, by + bh)],
                               rgba, stamp_ns, 1.0))
    return out


DRAWERS = {"eye": eye_annotations, "shadow": shadow_annotations}


def annotations_for(type_name: str, result: Result, stamp: float) -> Any:
    """An ImageAnnotations message for ``result`` of an estimator of ``type_name`` at capture
    time ``stamp`` (epoch s), or None when it has nothing to draw."""
    drawer = DRAWERS.get(type_name)
    if drawer is None:
        return None
    stamp_ns = round(stamp * 1e9)
    points = drawer(result, stamp_ns)
    if not points:
        return None
    from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations

    return ImageAnnotations(points=points)

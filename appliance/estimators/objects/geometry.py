"""Counting lines and the ground plane.

A counting line is (x1, y1, x2, y2) in fractions of the frame's width and height. A track crosses
it when its foot point (the bottom centre of its box) moves from one side to the other within the
segment. "ab" and "ba" are the two directions: a line drawn left to right counts moves down the
image as "ab", a line drawn downwards counts moves from right to left as "ab".

The ground position of a foot point needs the camera's pose: its height above a flat ground,
its pitch below the horizon and its focal length (px). Ground x is metres to the right of the
camera, y metres ahead along the ground.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

Point = tuple[float, float]


def crossing(line: Sequence[float], size: tuple[int, int], before: Point, after: Point) -> int:
    """+1 ("ab"), -1 ("ba") or 0: how the step before -> after (px) crosses ``line``; ``size``
    is the frame's (width, height)."""
    w, h = size
    ax, ay, bx, by = line[0] * w, line[1] * h, line[2] * w, line[3] * h
    side0 = _side(ax, ay, bx, by, *before)
    side1 = _side(ax, ay, bx, by, *after)
    if side0 == 0 or side1 == 0 or side0 == side1:
        return 0
    # the foot's step must cross the segment itself, not its extension
    if _side(*before, *after, ax, ay) * _side(*before, *after, bx, by) > 0:
        return 0
    return 1 if side1 > 0 else -1


def _side(ax: float, ay: float, bx: float, by: float, px: float, py: float) -> float:
    cross = (bx - ax) * (py - ay) - (by - ay) * (px - ax)
    return 0.0 if cross == 0 else math.copysign(1.0, cross)


@dataclass(frozen=True, slots=True)
class GroundPlane:
    """A pinhole at ``height_m`` over flat ground, pitched ``pitch_deg`` down, principal point
    (cx, cy) and focal ``focal_px``."""

    height_m: float
    pitch_deg: float
    focal_px: float
    cx: float
    cy: float

    def locate(self, u: float, v: float) -> Point | None:
        """Ground (x right, y ahead) in metres of pixel (u, v), None above the horizon."""
        dx, dy = (u - self.cx) / self.focal_px, (v - self.cy) / self.focal_px
        pitch = math.radians(self.pitch_deg)
        down = math.sin(pitch) + dy * math.cos(pitch)
        ahead = math.cos(pitch) - dy * math.sin(pitch)
        if down <= 1e-6:
            return None
        t = self.height_m / down
        return t * dx, t * ahead

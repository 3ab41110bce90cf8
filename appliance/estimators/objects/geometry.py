"""Counting lines and the ground plane.

A counting line is (x1, y1, x2, y2) in fractions of the frame's width and height. A track crosses
it when its foot point (the bottom centre of its box) moves from one side to the other within the
segment. "ab" and "ba" are the two directions: a line drawn left to right counts moves down the
image as "ab", a line drawn downwards counts moves from right to left as "ab".

``LineCounter`` counts crossings of tracks over frames with hysteresis: a track's side of a line
is settled only where its foot is more than ``SETTLE_SHARE`` of its box's height away from the
line, and a crossing is a settled side changing (the step between the two settled feet crossing
the segment). A foot that lands on the line, or a box whose bottom jitters by a few pixels about
it, then neither loses nor adds a crossing; an object that walks back over the line is counted
again.

The ground position of a foot point needs the camera's pose: its height above a flat ground,
its pitch below the horizon and its focal length (px). Ground x is metres to the right of the
camera, y metres ahead along the ground.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

Point = tuple[float, float]
Line = Sequence[float]
SETTLE_SHARE = 0.25  # of the box height: a foot this far past a line is across it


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


def signed_distance(line: Line, size: tuple[int, int], point: Point) -> float:
    """Distance (px) of ``point`` from ``line``'s straight line, positive on its "ab" arrival side."""
    w, h = size
    ax, ay, bx, by = line[0] * w, line[1] * h, line[2] * w, line[3] * h
    length = math.hypot(bx - ax, by - ay)
    return ((bx - ax) * (point[1] - ay) - (by - ay) * (point[0] - ax)) / max(length, 1e-9)


class LineCounter:
    """Crossings of ``lines`` each way ([ab, ba] per line) by tracks, fed one frame at a time."""

    def __init__(self, lines: Sequence[Line], size: tuple[int, int]) -> None:
        self.lines, self.size = list(lines), size
        self.counts = [[0, 0] for _ in self.lines]
        self._settled: dict[tuple[int, int], tuple[float, Point]] = {}  # (line, track) -> side, foot

    def update(self, feet: dict[int, tuple[Point, float]]) -> None:
        """``feet``: track id -> (foot point px, box height px) this frame."""
        for index, line in enumerate(self.lines):
            for track_id, (foot, height) in feet.items():
                distance = signed_distance(line, self.size, foot)
                if abs(distance) <= SETTLE_SHARE * height:
                    continue
                side = math.copysign(1.0, distance)
                before = self._settled.get((index, track_id))
                if before is not None and before[0] != side:
                    way = crossing(line, self.size, before[1], foot)
                    if way:
                        self.counts[index][0 if way > 0 else 1] += 1
                self._settled[(index, track_id)] = (side, foot)

    def forget(self, keep: set[int]) -> None:
        """Drop the sides of tracks not in ``keep`` (ended)."""
        self._settled = {key: v for key, v in self._settled.items() if key[1] in keep}

    @property
    def total(self) -> int:
        return sum(ab + ba for ab, ba in self.counts)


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

    def scaled(self, factor: float) -> GroundPlane:
        """The same camera seen in an image ``factor`` times the size (focal and centre scaled)."""
        return GroundPlane(self.height_m, self.pitch_deg, self.focal_px * factor, self.cx * factor,
                           self.cy * factor)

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

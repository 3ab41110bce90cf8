"""The worlds of the stereo routes: textured quads (ground tiles, walls, boxes, vehicles) and the
textures they use. ``motorway`` is built to be as hard as a real motorway for stereo odometry:
low-texture asphalt, lane dashes and guard-rail posts at regular spacing, a backdrop 200-1000 m
away (sub-pixel disparity) and vehicles moving with and against the traffic; ``road`` is the
earlier, easy road (kept so the cases that depend on it stay reproducible)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

TEXTURE_PX = 256
STILL = np.zeros(3)


@dataclass(frozen=True)
class Quad:
    """A planar rectangle ``origin + a * u + b * v`` (a, b in [0, 1]) with texture ``texture``,
    moving at ``velocity`` (m/s, world frame; its origin is where it is at t = 0)."""

    origin: np.ndarray
    u: np.ndarray
    v: np.ndarray
    texture: int
    velocity: np.ndarray = field(default_factory=lambda: STILL)

    def corners(self) -> np.ndarray:
        o, u, v = self.origin, self.u, self.v
        return np.array([o, o + u, o + u + v, o + v])


def pyramid(image: np.ndarray) -> list[np.ndarray]:
    levels = [image]
    while levels[-1].shape[0] > 8:
        levels.append(cv2.pyrDown(levels[-1]))
    return levels


def make_textures(rng: np.random.Generator, count: int) -> list[list[np.ndarray]]:
    """Random multi-scale textures with blobs and rectangles (corners), each as a pyramid."""
    textures = []
    for _ in range(count):
        image = np.zeros((TEXTURE_PX, TEXTURE_PX), np.float32)
        for cells, weight in ((4, 60.0), (16, 45.0), (64, 30.0)):
            coarse = rng.normal(0, 1, (cells, cells)).astype(np.float32)
            image += weight * cv2.resize(coarse, (TEXTURE_PX, TEXTURE_PX), interpolation=cv2.INTER_CUBIC)
        for _ in range(40):
            x, y = rng.integers(0, TEXTURE_PX, 2)
            w, h = rng.integers(4, 32, 2)
            cv2.rectangle(image, (int(x), int(y)), (int(x + w), int(y + h)), float(rng.uniform(-90, 90)), -1)
        textures.append(pyramid(np.clip(128 + image, 10, 245).astype(np.uint8)))
    return textures


def facing(quad: Quad, inside: np.ndarray, outward: bool = True) -> Quad:
    """``quad`` with its front (u x v) pointing away from (or, not ``outward``, towards) ``inside``."""
    middle = quad.origin + (quad.u + quad.v) / 2.0
    away = float(np.cross(quad.u, quad.v) @ (middle - inside)) > 0
    return quad if away == outward else Quad(quad.origin, quad.v, quad.u, quad.texture, quad.velocity)


def box(centre: np.ndarray, size: np.ndarray, texture: int, velocity: np.ndarray = STILL) -> list[Quad]:
    """The four sides and the top of an axis-aligned box (y down: the top is at min y)."""
    sx, sy, sz = size
    c = centre - size / 2.0
    ex, ey, ez = np.array([sx, 0, 0.0]), np.array([0, sy, 0.0]), np.array([0, 0, sz])
    sides = [Quad(c, ex, ey, texture, velocity), Quad(c + ez, ex, ey, texture, velocity),
             Quad(c, ez, ey, texture, velocity), Quad(c + ex, ez, ey, texture, velocity),
             Quad(c, ex, ez, texture, velocity)]
    return [facing(q, centre) for q in sides]


def road_quads(rng: np.random.Generator, length_m: float) -> list[Quad]:
    """The easy road: textured ground, boxes every 9 m on both sides, a backdrop 250-400 m away."""
    quads: list[Quad] = []
    ground_y = 1.5
    for z in np.arange(-10.0, length_m + 250.0, 6.0):
        for x0, width, texture in ((-6.0, 12.0, 0), (-30.0, 24.0, 1), (6.0, 24.0, 1)):
            quads.append(Quad(np.array([x0, ground_y, z]), np.array([width, 0, 0.0]),
                              np.array([0, 0, 6.0]), texture))
    for z in np.arange(5.0, length_m + 250.0, 9.0):
        for side in (-1, 1):
            x = side * rng.uniform(8.0, 28.0)
            size = np.array([rng.uniform(1.0, 6.0), rng.uniform(2.0, 9.0), rng.uniform(1.0, 6.0)])
            centre = np.array([x, ground_y - size[1] / 2.0, z + rng.uniform(-3, 3)])
            quads += box(centre, size, int(rng.integers(2, 6)))
    for angle in np.linspace(-0.6, 0.6, 13):  # far backdrop: hills and buildings
        distance = rng.uniform(250.0, 400.0)
        centre = np.array([math.sin(angle) * distance, 0.0, math.cos(angle) * distance + length_m / 2])
        width, height = 2.1 * distance * 0.05 + 40.0, rng.uniform(25.0, 60.0)
        normal_free = np.array([math.cos(angle), 0.0, -math.sin(angle)])
        origin = centre - normal_free * width / 2 + np.array([0, ground_y - height, 0])
        quads.append(Quad(origin, normal_free * width, np.array([0, height, 0.0]), int(rng.integers(2, 6))))
    return quads


def lab_quads(rng: np.random.Generator) -> list[Quad]:
    x0, x1, y0, y1, z0, z1 = -4.0, 4.0, -1.6, 1.4, -2.0, 6.0
    room: list[Quad] = []
    for z in np.arange(z0, z1, 2.0):  # floor and ceiling tiles
        for x in np.arange(x0, x1, 2.0):
            room.append(Quad(np.array([x, y1, z]), np.array([2.0, 0, 0]), np.array([0, 0, 2.0]), 0))
            room.append(Quad(np.array([x, y0, z]), np.array([2.0, 0, 0]), np.array([0, 0, 2.0]), 1))
    height = np.array([0, y1 - y0, 0])
    for x in np.arange(x0, x1, 2.0):  # front and back walls
        room.append(Quad(np.array([x, y0, z1]), np.array([2.0, 0, 0]), height, 2))
        room.append(Quad(np.array([x, y0, z0]), np.array([2.0, 0, 0]), height, 3))
    for z in np.arange(z0, z1, 2.0):  # side walls
        room.append(Quad(np.array([x0, y0, z]), np.array([0, 0, 2.0]), height, 4))
        room.append(Quad(np.array([x1, y0, z]), np.array([0, 0, 2.0]), height, 5))
    middle = np.array([(x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2])
    quads = [facing(q, middle, outward=False) for q in room]
    for _ in range(6):  # furniture
        size = np.array([rng.uniform(0.4, 1.2), rng.uniform(0.4, 1.0), rng.uniform(0.4, 1.2)])
        centre = np.array([rng.uniform(-3.0, 3.0), y1 - size[1] / 2, rng.uniform(2.5, 5.0)])
        quads += box(centre, size, int(rng.integers(2, 6)))
    return quads


def pole_quads(rng: np.random.Generator) -> list[Quad]:
    ground_y = 6.0
    quads = [Quad(np.array([x, ground_y, z]), np.array([8.0, 0, 0]), np.array([0, 0, 8.0]), 0)
             for z in np.arange(0.0, 80.0, 8.0) for x in np.arange(-40.0, 40.0, 8.0)]
    for _ in range(14):
        size = np.array([rng.uniform(3.0, 12.0), rng.uniform(3.0, 15.0), rng.uniform(3.0, 10.0)])
        centre = np.array([rng.uniform(-35, 35), ground_y - size[1] / 2, rng.uniform(15, 70)])
        quads += box(centre, size, int(rng.integers(1, 6)))
    return quads

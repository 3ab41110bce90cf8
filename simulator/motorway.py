"""A motorway as hard for stereo odometry as a real one (KITTI's motorway sequences): the camera
1.65 m over a three-lane carriageway, asphalt with little texture, lane dashes every 12 m and
guard-rail posts every 2 m (repeated texture), sparse roadside objects, a backdrop 200-1000 m
away (0.4-1.9 px of disparity at fx 718, 0.54 m), and vehicles in every lane: ahead at about our
speed (features that look still), overtaking, overtaken, and oncoming on the other carriageway.

Axes: x right, y down, z along the road; the ground is at y = ``GROUND_Y``."""

from __future__ import annotations

import math

import cv2
import numpy as np

from simulator.stereo_scenes import TEXTURE_PX, Quad, box, facing, pyramid

GROUND_Y = 1.65  # camera height over the road (m)
LANE_M = 3.75
TILE_M = 12.0  # road tile length = lane dash period (m)
DASH_M = 3.0
POST_SPACING_M = 2.0
MEDIAN_X = -7.0  # guard rail between the carriageways
RIGHT_RAIL_X = 7.5
ONCOMING_LANES = (-9.4, -13.1, -16.9)

# texture slots, relative to the first motorway texture
ASPHALT, DASHED, EDGE_LEFT, EDGE_RIGHT, GRASS, RAIL, POST = range(7)
ASPHALT_VARIANTS = 3  # dashed-lane variants: slot DASHED, then the slots after POST


def _asphalt(rng: np.random.Generator) -> np.ndarray:
    """Grey asphalt: fine grain of a few DN and faint patches, few corners above FAST's 12 DN."""
    image = 95.0 + rng.normal(0, 2.5, (TEXTURE_PX, TEXTURE_PX))
    coarse = cv2.resize(rng.normal(0, 1, (8, 8)).astype(np.float32), (TEXTURE_PX, TEXTURE_PX),
                        interpolation=cv2.INTER_CUBIC)
    image += 5.0 * coarse
    for _ in range(3):  # a repaired patch or an oil stain
        x, y = rng.integers(0, TEXTURE_PX, 2)
        w, h = rng.integers(10, 60, 2)
        cv2.rectangle(image, (int(x), int(y)), (int(x + w), int(y + h)), float(rng.uniform(80, 110)), -1)
    return image


def _paint(image: np.ndarray, left: str, right: str) -> np.ndarray:
    """Lane markings on the tile's left and right edges: 'dash', 'line' or ''."""
    width = round(0.075 / LANE_M * TEXTURE_PX)  # half of a 0.15 m line (the neighbour has the rest)
    dash = round(DASH_M / TILE_M * TEXTURE_PX)
    for kind, columns in ((left, slice(0, width)), (right, slice(TEXTURE_PX - width, TEXTURE_PX))):
        if kind == "dash":
            image[:dash, columns] = 215.0
        elif kind == "line":
            image[:, columns] = 215.0
    return image


def motorway_textures(rng: np.random.Generator) -> list[list[np.ndarray]]:
    """The motorway's textures in slot order (see ASPHALT ... POST), dashed-lane variants after."""
    grass = 105.0 + 10.0 * cv2.resize(rng.normal(0, 1, (32, 32)).astype(np.float32),
                                      (TEXTURE_PX, TEXTURE_PX), interpolation=cv2.INTER_CUBIC)
    grass += rng.normal(0, 3.0, grass.shape)
    rows = np.arange(TEXTURE_PX)[:, None]
    rail = np.broadcast_to(150.0 + 40.0 * np.sin(rows / TEXTURE_PX * 2 * math.pi * 3), (TEXTURE_PX,) * 2)
    post = 70.0 + rng.normal(0, 3.0, (TEXTURE_PX, TEXTURE_PX))
    images = [_asphalt(rng), _paint(_asphalt(rng), "dash", "dash"), _paint(_asphalt(rng), "line", "dash"),
              _paint(_asphalt(rng), "dash", "line"), grass, rail.copy(), post]
    images += [_paint(_asphalt(rng), "dash", "dash") for _ in range(ASPHALT_VARIANTS - 1)]
    return [pyramid(np.clip(image, 10, 245).astype(np.uint8)) for image in images]


def _dashed(rng: np.random.Generator, base: int) -> int:
    variant = int(rng.integers(0, ASPHALT_VARIANTS))
    return base + DASHED if variant == 0 else base + POST + variant


def _ground(rng: np.random.Generator, z_range: np.ndarray, base: int) -> list[Quad]:
    """Lanes with dashes and edge lines, shoulders, the other carriageway and grass."""
    quads = []
    lane_edges = (-1.5 * LANE_M, -0.5 * LANE_M, 0.5 * LANE_M)
    along = np.array([0, 0, TILE_M])
    for z in z_range:
        for i, x in enumerate(lane_edges):  # our three lanes, left to right
            texture = base + (EDGE_LEFT if i == 0 else EDGE_RIGHT if i == 2 else DASHED)
            if i == 1:
                texture = _dashed(rng, base)
            quads.append(Quad(np.array([x, GROUND_Y, z]), np.array([LANE_M, 0, 0.0]), along, texture))
        for x0, x1, slot in ((MEDIAN_X, lane_edges[0], ASPHALT), (1.5 * LANE_M, RIGHT_RAIL_X, ASPHALT),
                             (-19.0, MEDIAN_X - 0.5, ASPHALT), (-60.0, -19.0, GRASS),
                             (RIGHT_RAIL_X, 60.0, GRASS)):
            quads.append(Quad(np.array([x0, GROUND_Y, z]), np.array([x1 - x0, 0, 0.0]), along, base + slot))
    return quads


def _guard_rails(z_range: np.ndarray, base: int) -> list[Quad]:
    """A steel beam 0.45-0.75 m up and a post every 2 m, along the median and the right edge."""
    quads = []
    road = np.array([0.0, GROUND_Y - 0.5, 0.0])
    for x in (MEDIAN_X, RIGHT_RAIL_X):
        for z in z_range:
            beam = Quad(np.array([x, GROUND_Y - 0.75, z]), np.array([0, 0, TILE_M]),
                        np.array([0, 0.3, 0.0]), base + RAIL)
            quads.append(facing(beam, road + np.array([0, 0, z + TILE_M / 2]), outward=False))
        for z in np.arange(z_range[0], z_range[-1] + TILE_M, POST_SPACING_M):
            post = Quad(np.array([x, GROUND_Y - 0.75, z]), np.array([0, 0, 0.12]),
                        np.array([0, 0.75, 0.0]), base + POST)
            quads.append(facing(post, road + np.array([0, 0, z]), outward=False))
    return quads


def _roadside(rng: np.random.Generator, length_m: float) -> list[Quad]:
    """Sparse buildings, sheds and signs 12-45 m off the road, one every ~30 m."""
    quads: list[Quad] = []
    for z in np.arange(10.0, length_m + 200.0, 30.0):
        side = 1 if rng.random() < 0.6 else -1
        x = side * rng.uniform(12.0, 45.0) + (MEDIAN_X - 12.0 if side < 0 else 0.0)
        size = np.array([rng.uniform(2.0, 10.0), rng.uniform(2.0, 10.0), rng.uniform(2.0, 10.0)])
        centre = np.array([x, GROUND_Y - size[1] / 2.0, z + rng.uniform(-8, 8)])
        quads += box(centre, size, int(rng.integers(1, 6)))
    return quads


def _backdrop(rng: np.random.Generator, length_m: float) -> list[Quad]:
    """Hills and buildings 200-1000 m away."""
    quads = []
    for angle in np.linspace(-0.8, 0.8, 17):
        distance = rng.uniform(200.0, 1000.0)
        centre = np.array([math.sin(angle) * distance, 0.0, math.cos(angle) * distance + length_m / 2])
        width, height = 0.15 * distance + 40.0, rng.uniform(0.04, 0.09) * distance
        along = np.array([math.cos(angle), 0.0, -math.sin(angle)])
        origin = centre - along * width / 2 + np.array([0, GROUND_Y - height, 0])
        hill = Quad(origin, along * width, np.array([0, height, 0.0]), int(rng.integers(1, 6)))
        quads.append(facing(hill, np.array([0.0, 0.0, length_m / 2]), outward=False))
    return quads


def _vehicles(rng: np.random.Generator, length_m: float, speed_m_s: float) -> list[Quad]:
    """Cars and lorries: one ahead in our lane at our mean speed, slower ones on the right,
    faster ones on the left (starting behind us), oncoming ones on the other carriageway."""
    quads: list[Quad] = []

    def vehicle(x: float, z: float, speed: float, lorry: bool) -> None:
        size = np.array([2.5, 3.5, 12.0]) if lorry else np.array([1.8, 1.5, 4.5])
        centre = np.array([x, GROUND_Y - size[1] / 2.0, z])
        quads.extend(box(centre, size, int(rng.integers(1, 6)), np.array([0.0, 0.0, speed])))

    vehicle(0.0, rng.uniform(25.0, 35.0), speed_m_s, lorry=False)
    for z in np.arange(rng.uniform(20.0, 40.0), length_m * 0.8 + 60.0, 45.0):
        vehicle(LANE_M, z, rng.uniform(22.0, 26.0), lorry=bool(rng.random() < 0.5))
    for z in np.arange(-60.0, 40.0, 35.0):
        vehicle(-LANE_M, z + rng.uniform(-5.0, 5.0), speed_m_s + rng.uniform(4.0, 8.0), lorry=False)
    for z in np.arange(40.0, 2 * length_m + 200.0, 40.0):
        lane = ONCOMING_LANES[int(rng.integers(0, len(ONCOMING_LANES)))]
        vehicle(lane, z + rng.uniform(-10.0, 10.0), -rng.uniform(25.0, 35.0), lorry=bool(rng.random() < 0.3))
    return quads


def motorway_quads(rng: np.random.Generator, length_m: float, speed_m_s: float, base: int) -> list[Quad]:
    """The whole motorway; ``base`` is the index of the first motorway texture."""
    z_range = np.arange(-2 * TILE_M, length_m + 300.0, TILE_M)
    return (_ground(rng, z_range, base) + _guard_rails(z_range, base) + _roadside(rng, length_m)
            + _backdrop(rng, length_m) + _vehicles(rng, length_m, speed_m_s))

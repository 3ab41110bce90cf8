"""Outdoor sites for the illumination simulator: geometry (trimesh boxes), albedos and camera pose.

``plaza`` is the built-in site (served by ``sim://outdoor``, shipped as ``builtin:outdoor_site``);
``courtyard`` and ``street`` are held-out sites with other geometry, albedos, orientation and
(through their scenario files) other latitudes and seasons, for benchmarking on scenes the
estimator was not tuned on."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import trimesh

from appliance.errors import SimulatorError

Layout = list[tuple[str, trimesh.Trimesh, bool, tuple[float, float, float]]]


@dataclass(frozen=True)
class Site:
    """A site's surfaces (name, mesh, diffuse, albedo rgb) and where its camera stands."""

    layout: Callable[[], Layout]
    camera_position: tuple[float, float, float]
    camera_target: tuple[float, float, float]
    ball_path: tuple[float, float, float, float] = (-1.0, 4.0, 4.0, 2.5)  # ellipse: centre x, y, radii (m)


def box(extents: tuple[float, float, float], centre: tuple[float, float, float],
        yaw_deg: float = 0.0) -> trimesh.Trimesh:
    """An axis-aligned box of ``extents`` (m) turned by ``yaw_deg`` about z and moved to ``centre``."""
    mesh = trimesh.creation.box(extents=extents)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(math.radians(yaw_deg), (0, 0, 1)))
    mesh.apply_translation(centre)
    return mesh


def _plaza() -> Layout:
    """A bright plaza, three buildings of different albedos and orientations, a low wall, and a
    canopy and a column that only cast shadows."""
    canopy = trimesh.util.concatenate([box((3.0, 3.0, 0.2), (3.0, 1.0, 3.0))] + [
        box((0.2, 0.2, 3.0), (3.0 + dx, 1.0 + dy, 1.5)) for dx in (-1.3, 1.3) for dy in (-1.3, 1.3)])
    return [
        ("ground", box((90.0, 90.0, 0.2), (0.0, 5.0, -0.1)), True, (0.48, 0.45, 0.40)),
        ("brick", box((8.0, 6.0, 7.0), (-8.0, 10.0, 3.5), 25.0), True, (0.42, 0.20, 0.14)),
        ("render", box((6.0, 7.0, 5.0), (8.5, 9.0, 2.5), -35.0), True, (0.70, 0.68, 0.62)),
        ("wall", box((7.0, 0.4, 2.5), (0.5, 14.0, 1.25), 5.0), True, (0.35, 0.40, 0.45)),
        ("canopy", canopy, False, (0.25, 0.25, 0.25)),
        ("column", box((0.8, 0.8, 6.0), (-3.0, 4.0, 3.0)), False, (0.5, 0.5, 0.5)),
    ]


def _courtyard() -> Layout:
    """Dark asphalt closed on three sides by tall walls (ochre, white, concrete), a kiosk in the
    middle and a free-standing screen wall: deep shadows and strong interreflection."""
    return [
        ("asphalt", box((80.0, 80.0, 0.2), (0.0, 10.0, -0.1)), True, (0.14, 0.14, 0.15)),
        ("ochre", box((2.0, 22.0, 9.0), (-11.0, 12.0, 4.5)), True, (0.62, 0.48, 0.28)),
        ("white", box((20.0, 2.0, 12.0), (0.0, 24.0, 6.0)), True, (0.82, 0.81, 0.78)),
        ("concrete", box((2.0, 22.0, 6.0), (11.0, 12.0, 3.0)), True, (0.46, 0.45, 0.43)),
        ("kiosk", box((3.0, 3.0, 3.0), (1.5, 10.0, 1.5), 20.0), True, (0.30, 0.45, 0.30)),
        ("screen", box((5.0, 0.3, 3.5), (-3.0, 15.0, 1.75), -10.0), False, (0.5, 0.5, 0.5)),
    ]


def _street() -> Layout:
    """A grass verge and a street between two rows of houses (red brick, blue-grey), seen along the
    street; a hedge and a lamp post cast shadows."""
    red, blue = (0.55, 0.24, 0.18), (0.32, 0.36, 0.46)
    houses = [("red_a", -14.0, -7.0, 6.0, red, 30.0), ("red_b", 0.0, -7.5, 7.5, red, 0.0),
              ("blue_a", -8.0, 9.0, 8.0, blue, -15.0), ("blue_b", 8.0, 9.5, 5.5, blue, 0.0)]
    layout: Layout = [
        ("grass", box((100.0, 100.0, 0.2), (0.0, 0.0, -0.1)), True, (0.16, 0.24, 0.09)),
        ("road", box((60.0, 6.0, 0.02), (0.0, 1.0, 0.01)), True, (0.22, 0.21, 0.20)),
    ]
    for name, x, y, height, albedo, yaw in houses:
        layout.append((name, box((8.0, 7.0, height), (x, y, height / 2.0), yaw), True, albedo))
    layout += [("hedge", box((12.0, 1.0, 1.5), (4.0, -3.0, 0.75)), False, (0.1, 0.2, 0.08)),
               ("lamp", box((0.3, 0.3, 7.0), (-4.0, 4.5, 3.5)), False, (0.3, 0.3, 0.3))]
    return layout


SITES: dict[str, Site] = {
    "plaza": Site(_plaza, (0.0, -16.0, 7.0), (0.0, 6.0, 0.5)),
    "courtyard": Site(_courtyard, (2.0, -9.0, 9.0), (0.0, 14.0, 1.0)),
    "street": Site(_street, (-22.0, 1.0, 5.0), (2.0, 1.5, 1.5), (-2.0, 1.0, 6.0, 1.5)),
}


def site(name: str) -> Site:
    try:
        return SITES[name]
    except KeyError:
        raise SimulatorError(f"site: {name!r} is not one of {', '.join(SITES)}") from None

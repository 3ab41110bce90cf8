"""Outdoor sites for the illumination simulator: geometry (trimesh boxes), albedos and camera pose.

``plaza`` is the built-in site (served by ``sim://outdoor``, shipped as ``builtin:outdoor_site``);
``courtyard`` and ``street`` and the validation sites (``slate``, ``alley``, ``market``,
``field``, ``quay``, ``terrace``, ``lawn``, ``square``: albedos from dark slate to white
plaster, strongly coloured surfaces, little to strong interreflection) have other geometry,
albedos, orientation and (through their scenario files) other latitudes and seasons, for
benchmarking on scenes the estimator was not tuned on."""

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


def _slate() -> Layout:
    """Dark slate paving before a white plaster hall and a terracotta wall, a bench that casts
    shadows: a dark ground lit mostly by bright walls."""
    return [
        ("slate", box((80.0, 80.0, 0.2), (0.0, 8.0, -0.1)), True, (0.07, 0.075, 0.085)),
        ("plaster", box((14.0, 5.0, 8.0), (2.0, 18.0, 4.0), 8.0), True, (0.86, 0.85, 0.80)),
        ("terracotta", box((0.6, 12.0, 3.0), (-8.0, 9.0, 1.5)), True, (0.55, 0.30, 0.20)),
        ("stone", box((4.0, 4.0, 2.0), (5.0, 8.0, 1.0), 30.0), True, (0.45, 0.43, 0.40)),
        ("bench", box((3.0, 0.6, 0.9), (-2.0, 6.0, 0.45)), False, (0.3, 0.25, 0.2)),
    ]


def _alley() -> Layout:
    """A narrow white-plaster alley on pale paving, seen along it: bright walls facing each other,
    strong interreflection."""
    return [
        ("paving", box((60.0, 60.0, 0.2), (0.0, 10.0, -0.1)), True, (0.58, 0.55, 0.48)),
        ("west", box((3.0, 30.0, 7.0), (-5.0, 14.0, 3.5)), True, (0.90, 0.89, 0.86)),
        ("east", box((3.0, 30.0, 5.0), (5.0, 14.0, 2.5)), True, (0.80, 0.74, 0.62)),
        ("planter", box((1.5, 1.5, 1.0), (-1.5, 8.0, 0.5), 15.0), True, (0.25, 0.35, 0.20)),
        ("arch", box((10.0, 0.6, 1.0), (0.0, 16.0, 6.0)), False, (0.5, 0.5, 0.5)),
    ]


def _market() -> Layout:
    """Strongly coloured surfaces on grey paving: a yellow wall, a green stall, a blue kiosk and a
    red awning that casts a shadow."""
    return [
        ("paving", box((80.0, 80.0, 0.2), (0.0, 8.0, -0.1)), True, (0.36, 0.35, 0.33)),
        ("yellow", box((16.0, 2.0, 6.0), (0.0, 18.0, 3.0), -5.0), True, (0.78, 0.62, 0.12)),
        ("green", box((3.0, 4.0, 2.5), (-5.0, 9.0, 1.25), 10.0), True, (0.12, 0.42, 0.18)),
        ("blue", box((2.5, 2.5, 3.0), (4.5, 11.0, 1.5), -20.0), True, (0.10, 0.20, 0.55)),
        ("awning", box((4.0, 2.5, 0.15), (0.0, 6.0, 2.6)), False, (0.6, 0.1, 0.1)),
    ]


def _field() -> Layout:
    """An open grass field with one small shed and a low wall: little interreflection."""
    return [
        ("grass", box((120.0, 120.0, 0.2), (0.0, 10.0, -0.1)), True, (0.11, 0.19, 0.06)),
        ("shed", box((4.0, 3.0, 2.6), (1.0, 12.0, 1.3), 20.0), True, (0.52, 0.22, 0.16)),
        ("wall", box((8.0, 0.4, 1.2), (-5.0, 7.0, 0.6), -10.0), True, (0.60, 0.58, 0.54)),
        ("post", box((0.3, 0.3, 3.0), (4.0, 5.0, 1.5)), False, (0.3, 0.3, 0.3)),
    ]


def _quay() -> Layout:
    """A concrete quay before a brick warehouse and a blue-grey steel shed, bollards in front."""
    bollards = trimesh.util.concatenate([box((0.4, 0.4, 0.8), (x, 3.0, 0.4)) for x in (-4.0, 0.0, 4.0)])
    return [
        ("concrete", box((90.0, 90.0, 0.2), (0.0, 10.0, -0.1)), True, (0.40, 0.39, 0.37)),
        ("warehouse", box((12.0, 8.0, 9.0), (-6.0, 16.0, 4.5), -12.0), True, (0.38, 0.17, 0.12)),
        ("shed", box((9.0, 7.0, 5.0), (8.0, 13.0, 2.5), 18.0), True, (0.30, 0.36, 0.42)),
        ("crate", box((2.0, 2.0, 2.0), (1.0, 8.0, 1.0), 40.0), True, (0.62, 0.50, 0.30)),
        ("bollards", bollards, False, (0.2, 0.2, 0.2)),
    ]


def _terrace() -> Layout:
    """A terracotta-tiled terrace closed by a cream wall and a dark green hedge wall, a white
    parapet and a pergola beam that casts a shadow."""
    return [
        ("tiles", box((70.0, 70.0, 0.2), (0.0, 8.0, -0.1)), True, (0.50, 0.28, 0.18)),
        ("cream", box((15.0, 1.5, 5.0), (0.0, 15.0, 2.5), 3.0), True, (0.80, 0.72, 0.55)),
        ("hedge", box((1.5, 12.0, 2.2), (-7.0, 9.0, 1.1)), True, (0.06, 0.14, 0.05)),
        ("parapet", box((1.0, 10.0, 1.1), (7.0, 8.0, 0.55)), True, (0.88, 0.88, 0.86)),
        ("pergola", box((8.0, 0.4, 0.3), (0.0, 8.0, 3.0)), False, (0.4, 0.3, 0.2)),
    ]


def _lawn() -> Layout:
    """A lawn before a white pavilion and a low brick wall, a tree trunk casting a shadow: the
    grass, most of the view, is seen in shadow only where the trunk and the pavilion shade it."""
    return [
        ("lawn", box((110.0, 110.0, 0.2), (0.0, 10.0, -0.1)), True, (0.14, 0.22, 0.08)),
        ("pavilion", box((6.0, 4.0, 3.5), (-3.0, 13.0, 1.75), -15.0), True, (0.85, 0.84, 0.80)),
        ("brick", box((7.0, 0.5, 1.4), (4.5, 9.0, 0.7), 25.0), True, (0.45, 0.20, 0.15)),
        ("trunk", box((0.5, 0.5, 4.0), (1.5, 6.0, 2.0)), False, (0.2, 0.15, 0.1)),
    ]


def _square() -> Layout:
    """Sandstone paving before a grey-rendered block and a dark blue wall, a pale stone fountain
    block in the middle: a high sun close to the equator."""
    return [
        ("sandstone", box((80.0, 80.0, 0.2), (0.0, 8.0, -0.1)), True, (0.55, 0.45, 0.32)),
        ("render", box((12.0, 6.0, 7.0), (-4.0, 17.0, 3.5), 10.0), True, (0.50, 0.50, 0.52)),
        ("blue_wall", box((0.8, 10.0, 3.5), (8.0, 10.0, 1.75), -5.0), True, (0.12, 0.16, 0.30)),
        ("fountain", box((2.5, 2.5, 1.2), (0.0, 8.0, 0.6), 30.0), True, (0.70, 0.70, 0.68)),
        ("lamp", box((0.25, 0.25, 4.5), (-3.0, 5.0, 2.25)), False, (0.3, 0.3, 0.3)),
    ]


SITES: dict[str, Site] = {
    "plaza": Site(_plaza, (0.0, -16.0, 7.0), (0.0, 6.0, 0.5)),
    "courtyard": Site(_courtyard, (2.0, -9.0, 9.0), (0.0, 14.0, 1.0)),
    "street": Site(_street, (-22.0, 1.0, 5.0), (2.0, 1.5, 1.5), (-2.0, 1.0, 6.0, 1.5)),
    "slate": Site(_slate, (1.0, -8.0, 6.0), (0.0, 12.0, 1.0), (0.0, 6.0, 3.0, 2.0)),
    "alley": Site(_alley, (0.0, -4.0, 4.0), (0.0, 14.0, 1.5), (0.0, 6.0, 1.5, 3.0)),
    "market": Site(_market, (0.0, -8.0, 6.0), (0.0, 12.0, 1.0), (0.0, 6.0, 3.0, 2.0)),
    "field": Site(_field, (-2.0, -6.0, 4.0), (0.0, 10.0, 0.5), (-1.0, 6.0, 3.0, 2.0)),
    "quay": Site(_quay, (0.0, -10.0, 7.0), (0.0, 12.0, 1.0), (0.0, 6.0, 3.0, 2.0)),
    "terrace": Site(_terrace, (0.0, -7.0, 5.0), (0.0, 10.0, 1.0), (0.0, 5.0, 3.0, 2.0)),
    "lawn": Site(_lawn, (1.0, -7.0, 4.5), (0.0, 10.0, 0.5), (0.0, 5.0, 3.0, 2.0)),
    "square": Site(_square, (-1.0, -9.0, 6.5), (1.0, 11.0, 1.0), (0.0, 5.0, 3.0, 2.0)),
}


def site(name: str) -> Site:
    try:
        return SITES[name]
    except KeyError:
        raise SimulatorError(f"site: {name!r} is not one of {', '.join(SITES)}") from None

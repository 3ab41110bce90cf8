"""The simulator's own fast renderer against cases with a known answer."""

import math
import subprocess
import sys

import numpy as np
import trimesh

from simulator.site_rays import Bounces, SiteRays, lattice_hemisphere


def _ground(size_m: float = 2000.0) -> trimesh.Trimesh:
    ground = trimesh.creation.box(extents=(size_m, size_m, 0.2))
    ground.apply_translation((0.0, 0.0, -0.1))
    return ground


def test_open_ground_sees_the_whole_sky_and_the_sun_by_its_cosine():
    rays = SiteRays([_ground()])
    points = np.array([[0.0, 0.0, 0.0], [5.0, -3.0, 0.0]])
    up = np.tile([0.0, 0.0, 1.0], (2, 1))
    np.testing.assert_allclose(rays.open_sky(points, up, 48), 1.0)
    sun = np.array([math.cos(math.radians(30.0)), 0.0, math.sin(math.radians(30.0))])
    np.testing.assert_allclose(rays.sunlit(points, up, sun), math.sin(math.radians(30.0)), atol=1e-12)
    bounce = Bounces(rays, points, up)  # a plane does not light itself
    for term in bounce.terms(np.array([[0.5, 0.5, 0.5]]), sun):
        np.testing.assert_allclose(term, 0.0)


def test_a_wall_hides_half_the_sky_at_its_foot_and_its_shadow_hides_the_sun():
    wall = trimesh.creation.box(extents=(2000.0, 1.0, 2000.0))
    wall.apply_translation((0.0, 500.5, 1000.0))  # face at y = 500
    rays = SiteRays([_ground(), wall])
    foot = np.array([[0.0, 499.99, 0.0]])
    up = np.array([[0.0, 0.0, 1.0]])
    assert abs(rays.open_sky(foot, up, 512)[0] - 0.5) < 0.02
    behind_wall = np.array([0.0, 1.0, 1.0]) / math.sqrt(2.0)  # the sun beyond the wall
    assert rays.sunlit(foot, up, behind_wall)[0] == 0.0
    k = np.array([[0.4, 0.4, 0.4], [0.6, 0.6, 0.6]])
    b_a, b_d = Bounces(rays, foot, up, gather=256).terms(k, behind_wall)
    # half the hemisphere is wall (albedo 0.6) seeing about half the sky from low down: 0.5 * 0.6 * ~0.5
    assert 0.1 < b_a[0, 0] < 0.2 and b_d[0, 0] == 0.0


def test_vertical_surfaces_see_exactly_half_their_hemisphere_above_the_horizon():
    normals = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.6, 0.8, 0.0]])
    directions = lattice_hemisphere(normals, 48)
    assert np.all((directions[..., 2] > 0).mean(axis=1) == 0.5)
    assert np.all(np.einsum("nrk,nk->nr", directions, normals) > 0)  # all in the hemisphere


def test_the_simulator_renders_without_the_estimators_model():
    code = ("import sys, simulator.outdoor, simulator.site_mitsuba; "
            "print([m for m in sys.modules if m.startswith('appliance.estimators')])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"

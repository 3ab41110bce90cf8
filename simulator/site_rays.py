"""The outdoor simulator's own fast renderer: ray queries, sky visibility and three bounces of
interreflection, written apart from the illumination estimator (which must not share them, or the
simulator could not show an error of theirs). Independent ground truth for the benchmark
comes from Mitsuba 3 (``simulator/site_mitsuba.py``); this renderer serves ``sim://outdoor`` live.

Ray casting is trimesh's (Embree through embreex when installed). A frame is
``radiance = k (V A + S max(0, N . L) D + bounce)`` per pixel and channel, with V the
cosine-weighted open-sky fraction (below the horizon is ground), S the shadow test and the bounce
gathered from patches (surface x 0.6 m cell) that leave ``k_q (V_q A + S_q cos_q D)`` and pass on
what they receive from each other, three bounces in all.
A and D are sky radiance and sun irradiance / pi in camera units."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import trimesh
from scipy import sparse
from scipy.spatial import cKDTree

SURFACE_OFFSET_M = 2e-3  # secondary rays start this far off the surface, against self-hits


@dataclass(frozen=True)
class SiteCamera:
    """Pinhole camera with OpenCV distortion, placed by position, target and up (scene frame)."""

    width: int
    height: int
    matrix: np.ndarray  # 3x3 intrinsics, pixel centres at integer coordinates
    distortion: np.ndarray  # OpenCV k1 k2 p1 p2 k3
    position: np.ndarray
    target: np.ndarray
    up: np.ndarray

    def axes(self) -> np.ndarray:
        """3x3 with columns: image right, image down, forward (scene frame)."""
        forward = (self.target - self.position) / np.linalg.norm(self.target - self.position)
        right = np.cross(forward, self.up)
        right /= np.linalg.norm(right)
        return np.column_stack([right, np.cross(forward, right), forward])

    def normalised(self) -> np.ndarray:
        """Undistorted normalised image coordinates (H, W, 2) of every pixel centre."""
        us, vs = np.meshgrid(np.arange(self.width, dtype=float), np.arange(self.height, dtype=float))
        points = np.stack([us, vs], axis=-1).reshape(-1, 1, 2)
        flat = cv2.undistortPoints(points, self.matrix, self.distortion)
        return flat.reshape(self.height, self.width, 2)

    def pixel_directions(self) -> np.ndarray:
        """Unit scene-frame view directions (H*W, 3) of every pixel, row-major."""
        xy = self.normalised().reshape(-1, 2)
        local = np.column_stack([xy, np.ones(len(xy))])
        local /= np.linalg.norm(local, axis=1, keepdims=True)
        return local @ self.axes().T


class SiteRays:
    """Ray queries on all surfaces of a site; ``owner[f]`` is the surface index of face f."""

    def __init__(self, meshes: list[trimesh.Trimesh]) -> None:
        self.mesh = trimesh.util.concatenate(meshes)
        self.owner = np.concatenate([np.full(len(m.faces), i) for i, m in enumerate(meshes)])
        self.face_normals = np.asarray(self.mesh.face_normals)

    def first_hit(self, origins: np.ndarray, directions: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(points (n,3), normals turned towards the ray origin (n,3), surface index or -1)."""
        n = len(origins)
        points, normals, surface = np.zeros((n, 3)), np.zeros((n, 3)), np.full(n, -1)
        if n == 0:
            return points, normals, surface
        where, ray, face = self.mesh.ray.intersects_location(origins, directions, multiple_hits=False)
        normal = self.face_normals[face]
        flip = np.sign(-np.einsum("ij,ij->i", normal, directions[ray]))
        points[ray], normals[ray], surface[ray] = where, normal * flip[:, None], self.owner[face]
        return points, normals, surface

    def open(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """True where a ray leaves the site without hitting anything."""
        if len(origins) == 0:
            return np.zeros(0, bool)
        return ~np.asarray(self.mesh.ray.intersects_any(origins, directions), bool)

    def sunlit(self, points: np.ndarray, normals: np.ndarray, sun: np.ndarray) -> np.ndarray:
        """S max(0, N . L): the cosine where the point faces the sun and sees it, else 0."""
        cosine = np.maximum(0.0, normals @ sun)
        if sun[2] <= 0.0:
            return np.zeros(len(points))
        facing = np.flatnonzero(cosine > 0.0)
        origins = points[facing] + normals[facing] * SURFACE_OFFSET_M
        seen = self.open(origins, np.tile(sun, (len(facing), 1)))
        out = np.zeros(len(points))
        out[facing] = cosine[facing] * seen
        return out

    def open_sky(self, points: np.ndarray, normals: np.ndarray, rays: int) -> np.ndarray:
        """V: the cosine-weighted fraction of each point's hemisphere that is open sky (above the
        horizon and unblocked); 1 for a horizontal surface in the open."""
        directions = lattice_hemisphere(normals, rays)
        origins = np.repeat(points + normals * SURFACE_OFFSET_M, rays, axis=0)
        flat = directions.reshape(-1, 3)
        sky = self.open(origins, flat) & (flat[:, 2] > 0.0)
        return sky.reshape(len(points), rays).mean(axis=1)


def lattice_hemisphere(normals: np.ndarray, rays: int, turn: bool = True) -> np.ndarray:
    """``rays`` (even) cosine-distributed directions about each normal: half from a spherical
    Fibonacci lattice, half their mirror images through the normal (so a vertical wall sees exactly
    half its hemisphere above the horizon), turned into each point's tangent frame and, with
    ``turn``, by a different angle about each normal (seeded by the point's index), so that the
    lattice's own pattern averages out over a surface instead of biasing it; shape (n, rays, 3)."""
    half = rays // 2
    i = np.arange(half) + 0.5
    sin_theta = np.sqrt(i / half)  # cosine weighting: sin^2(theta) uniform on (0, 1)
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    a, b, c = sin_theta * np.cos(phi), sin_theta * np.sin(phi), np.sqrt(1.0 - sin_theta**2)
    local = np.concatenate([np.column_stack([a, b, c]), np.column_stack([-a, -b, c])])
    seed = np.where(np.abs(normals[:, :1]) < 0.6, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    u = np.cross(seed, normals)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(normals, u)
    if turn:
        angle = np.random.default_rng(len(normals)).uniform(0.0, np.pi, (len(normals), 1))
        u, v = np.cos(angle) * u + np.sin(angle) * v, np.cos(angle) * v - np.sin(angle) * u
    return (local[None, :, :1] * u[:, None] + local[None, :, 1:2] * v[:, None]
            + local[None, :, 2:] * normals[:, None])


class Bounces:
    """Interreflected light at receiver points: ``terms(albedos, sun)`` -> (b_a, b_d), each (n, 3),
    with the bounce radiance per unit albedo of the receiver ``b_a A + b_d D``. The receivers
    gather patches (surface x cell); a patch leaves ``k (V A + S cos D)`` plus what it receives
    from the patches its own rays reach (nearest patch of the surface hit), ``bounces`` in all."""

    def __init__(self, rays: SiteRays, points: np.ndarray, normals: np.ndarray, *, gather: int = 32,
                 cell_m: float = 0.6, patch_rays: int = 24, bounces: int = 3) -> None:
        self.rays = rays
        n = len(points)
        directions = lattice_hemisphere(normals, gather).reshape(-1, 3)
        origins = np.repeat(points + normals * SURFACE_OFFSET_M, gather, axis=0)
        hit_point, hit_normal, hit_surface = rays.first_hit(origins, directions)
        found = hit_surface >= 0
        receiver = np.repeat(np.arange(n), gather)[found]
        key = np.column_stack([hit_surface[found], np.floor(hit_point[found] / cell_m).astype(np.int64),
                               np.rint(hit_normal[found]).astype(np.int64)])
        _, patch, size = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        patch = patch.ravel()
        self.surface = np.zeros(len(size), int)
        self.surface[patch] = hit_surface[found]
        self.point = np.zeros((len(size), 3))
        np.add.at(self.point, patch, hit_point[found])
        self.point /= size[:, None]
        normal = np.zeros((len(size), 3))
        np.add.at(normal, patch, hit_normal[found])
        self.normal = normal / np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
        self.gather = sparse.csr_matrix((np.full(len(receiver), 1.0 / gather), (receiver, patch)),
                                        shape=(n, len(size)))
        self.sky = rays.open_sky(self.point, self.normal, patch_rays)
        self.bounces = bounces
        self.between = self._between(patch_rays // 2 * 2)

    def _between(self, count: int) -> sparse.csr_matrix:
        """(patches x patches): the fraction of each patch's cosine-weighted rays that end nearest
        each other patch of the surface they hit."""
        directions = lattice_hemisphere(self.normal, count).reshape(-1, 3)
        origins = np.repeat(self.point + self.normal * SURFACE_OFFSET_M, count, axis=0)
        hit_point, _, hit_surface = self.rays.first_hit(origins, directions)
        source = np.repeat(np.arange(len(self.point)), count)
        rows, cols = [np.zeros(0, int)], [np.zeros(0, int)]
        for surface in np.unique(self.surface):
            members = np.flatnonzero(self.surface == surface)
            found = np.flatnonzero(hit_surface == surface)
            rows.append(source[found])
            cols.append(members[cKDTree(self.point[members]).query(hit_point[found])[1]])
        rows_all, cols_all = np.concatenate(rows), np.concatenate(cols)
        return sparse.csr_matrix((np.full(len(rows_all), 1.0 / count), (rows_all, cols_all)),
                                 shape=(len(self.point),) * 2)

    def terms(self, albedos: np.ndarray, sun: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        k = np.asarray(albedos, float)[self.surface]
        lit = np.zeros(len(self.surface)) if sun is None else self.rays.sunlit(self.point, self.normal, sun)
        out = []
        for first in (self.sky, lit):
            term = k * first[:, None]
            leaving = term.copy()
            for _ in range(self.bounces - 1):
                term = k * (self.between @ term)
                leaving += term
            out.append(np.asarray(self.gather @ leaving))
        return out[0], out[1]

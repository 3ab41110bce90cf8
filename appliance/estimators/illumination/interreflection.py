"""First bounce of interreflection from the scene geometry and the albedos.

Each point's hemisphere is sampled with cosine-weighted rays; the surfaces the rays hit are
gathered into patches (surface, voxel, facing). A patch q with albedo k_q leaves radiosity
``k_q (C_q A + S_q D max(0, N_q . L))``; the point then receives ``sum_q W_jq * radiosity_q``
on top of ``C_j A + S_j D cos``, with ``W_jq`` the fraction of the point's cosine-weighted rays
that end on q. Both terms stay linear in A and D, so the solvers keep their form."""

from __future__ import annotations

import numpy as np
from scipy import sparse

from appliance.estimators.illumination.geometry import RAY_OFFSET_M, SceneGeometry, hemisphere_rays


class BounceOperator:
    """Per-point bounce terms for ``n`` points: ``terms(albedos, sun)`` -> (beta_a, beta_d), (n, 3) each,
    such that the irradiance is ``(C + beta_a) A + (S cos + beta_d) D`` per channel."""

    def __init__(self, geometry: SceneGeometry, points: np.ndarray, normals: np.ndarray, *,
                 rays: int = 128, voxel_m: float = 0.5, patch_rays: int = 32, seed: int = 0) -> None:
        self.geometry = geometry
        n = len(points)
        directions = hemisphere_rays(normals, rays, seed).reshape(-1, 3)
        origins = np.repeat(points + normals * RAY_OFFSET_M, rays, axis=0)
        hit_points, hit_normals, hit_surface, hit = geometry.cast(origins, directions)
        owner = np.repeat(np.arange(n), rays)[hit]
        hit_points, hit_normals, hit_surface = hit_points[hit], hit_normals[hit], hit_surface[hit]
        keys = np.column_stack([hit_surface, np.floor(hit_points / voxel_m).astype(np.int64),
                                np.round(hit_normals * 2).astype(np.int64)])
        _, patch, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        patch = patch.ravel()
        n_patch = len(counts)
        self.patch_point = np.zeros((n_patch, 3))
        np.add.at(self.patch_point, patch, hit_points)
        self.patch_point /= counts[:, None]
        normal_sum = np.zeros((n_patch, 3))
        np.add.at(normal_sum, patch, hit_normals)
        self.patch_normal = normal_sum / np.maximum(np.linalg.norm(normal_sum, axis=1, keepdims=True), 1e-9)
        self.patch_surface = np.zeros(n_patch, int)
        self.patch_surface[patch] = hit_surface
        self.weights = sparse.csr_matrix((np.full(len(owner), 1.0 / rays), (owner, patch)),
                                         shape=(n, n_patch))
        self.patch_sky = (geometry.sky_visibility(self.patch_point, self.patch_normal, patch_rays, seed + 7)
                          if n_patch else np.zeros(0))
        n_surfaces = len(geometry.scene.surfaces)
        self._onehot = np.zeros((n_patch, n_surfaces))
        self._onehot[np.arange(n_patch), self.patch_surface] = 1.0
        # per point and surface: the sky-lit bounce per unit albedo of that surface, (n, n_surfaces)
        self._sky_gather = np.asarray(self.weights @ (self._onehot * self.patch_sky[:, None]))
        self._cache: tuple[tuple[float, ...] | None, np.ndarray] = (None, np.zeros(n_patch))
        self._sun_gather: tuple[tuple[float, ...] | None, np.ndarray] = (None, np.zeros((n, n_surfaces)))

    @property
    def patches(self) -> int:
        return len(self.patch_surface)

    def patch_sunlight(self, sun: np.ndarray | None) -> np.ndarray:
        """S_q max(0, N_q . L) per patch (cached for the last sun direction)."""
        if sun is None or sun[2] <= 0 or self.patches == 0:
            return np.zeros(self.patches)
        key = tuple(np.round(sun, 6))
        cached_key, cached = self._cache  # one tuple: safe to share with a calibration thread
        if key == cached_key:
            return cached
        lit = self.geometry.sun_visible(self.patch_point, self.patch_normal, sun)
        value = lit * np.maximum(0.0, self.patch_normal @ sun)
        self._cache = (key, value)
        return value

    def terms(self, albedos: np.ndarray, sun: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(beta_a, beta_d) for surface albedos (n_surfaces, 3) and the unit sun vector (or None).
        The gathers are kept per surface, so new albedos (calibration rounds) cost two small
        products and a new sun one sparse product."""
        k = fill_albedos(albedos)
        return self._sky_gather @ k, self.sun_gather(sun) @ k

    def sun_gather(self, sun: np.ndarray | None) -> np.ndarray:
        """Per point and surface, the sunlit bounce per unit albedo of that surface (cached)."""
        key = None if sun is None or sun[2] <= 0 else tuple(np.round(sun, 6))
        cached_key, cached = self._sun_gather
        if key == cached_key and key is not None:
            return cached
        value = np.asarray(self.weights @ (self._onehot * self.patch_sunlight(sun)[:, None]))
        self._sun_gather = (key, value)
        return value


def fill_albedos(albedos: np.ndarray) -> np.ndarray:
    """Surfaces with no albedo (occluders) reflect with the mean albedo of the known ones."""
    albedos = np.array(albedos, float)
    known = ~np.isnan(albedos).any(axis=1)
    fill = albedos[known].mean(axis=0) if known.any() else np.full(3, 0.2)
    albedos[~known] = fill
    return albedos

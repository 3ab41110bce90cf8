"""Sample points: a few hundred pixels spread over the diffuse surfaces, their scene points,
normals, sky visibility C_j and bounce operator; per frame their linear values and weights."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from appliance.estimators.illumination.geometry import SceneGeometry, pixel_rays
from appliance.estimators.illumination.interreflection import BounceOperator
from appliance.estimators.illumination.scene import Response

SATURATED_CODE = 250  # 8-bit code at or above which a pixel counts as clipped
BLACK_CODE = 4  # all channels at or below: too dark to measure
MIN_WEIGHT_CODE = 40  # weights stop growing below this code (dark outliers must not dominate)
NEIGHBOUR_PX = 1.5  # candidates whose neighbours at this distance see another surface are dropped


@dataclass
class SampleSet:
    pixels: np.ndarray  # (n, 2) int pixel coordinates (u, v)
    points: np.ndarray  # (n, 3) scene points, metres
    normals: np.ndarray  # (n, 3) unit normals facing the camera
    surface: np.ndarray  # (n,) surface index
    sky: np.ndarray  # (n,) C_j
    bounce: BounceOperator | None
    rank: np.ndarray  # (n,) order of choice: the first k by rank are spread evenly over the faces

    def __len__(self) -> int:
        return len(self.pixels)

    def first(self, count: int) -> np.ndarray:
        """Mask of the ``count`` samples chosen first (evenly spread over the faces)."""
        return self.rank < count

    def balanced(self, lit: np.ndarray, count: int, shadow_share: float = 1 / 3) -> np.ndarray:
        """Mask of ``count`` samples with up to ``shadow_share`` of them in shadow (as many as the
        pool has), each class taken in rank order so it stays spread over the faces."""
        order = np.argsort(self.rank)
        shadowed = order[~lit[order]]
        sunlit = order[lit[order]]
        n_shadow = min(len(shadowed), round(count * shadow_share))
        n_lit = min(len(sunlit), count - n_shadow)
        n_shadow = min(len(shadowed), count - n_lit)
        mask = np.zeros(len(self), bool)
        mask[shadowed[:n_shadow]] = True
        mask[sunlit[:n_lit]] = True
        return mask


def _candidates(geometry: SceneGeometry, count: int, grazing_deg: float) -> tuple[np.ndarray, ...]:
    camera = geometry.scene.camera
    stride = max(2, int(np.sqrt(camera.width * camera.height / (30.0 * count))))
    us, vs = np.meshgrid(np.arange(3, camera.width - 3, stride), np.arange(3, camera.height - 3, stride))
    pixels = np.column_stack([us.ravel(), vs.ravel()])
    origins, directions = pixel_rays(camera, pixels)
    points, normals, surface, hit = geometry.cast(origins, directions)
    keep = hit & (surface >= 0)
    keep[keep] &= geometry.diffuse[surface[keep]]
    keep &= -np.einsum("ij,ij->i", directions, normals) > np.cos(np.radians(grazing_deg))
    for du, dv in ((NEIGHBOUR_PX, 0), (-NEIGHBOUR_PX, 0), (0, NEIGHBOUR_PX), (0, -NEIGHBOUR_PX)):
        o, d = pixel_rays(camera, pixels[keep] + [du, dv])
        _, n2, s2, h2 = geometry.cast(o, d)
        same = h2 & (s2 == surface[keep]) & (np.einsum("ij,ij->i", n2, normals[keep]) > 0.999)
        keep[np.flatnonzero(keep)[~same]] = False
    return pixels[keep], points[keep], normals[keep], surface[keep]


def choose_samples(geometry: SceneGeometry, count: int = 900, *, seed: int = 0, grazing_deg: float = 75.0,
                   sky_rays: int = 256, interreflection: bool = True) -> SampleSet:
    """Pick ``count`` pixels spread evenly over the diffuse surfaces (equal shares per surface and
    face orientation, so that faces turned from the sun give shadowed samples; random within a
    face), dropping grazing views and surface edges."""
    pixels, points, normals, surface = _candidates(geometry, count, grazing_deg)
    if len(pixels) == 0:
        return SampleSet(pixels.astype(int), points, normals, surface, np.zeros(0), None, np.zeros(0, int))
    rng = np.random.default_rng(seed)
    facing = np.round(normals * 2).astype(int) @ np.array([25, 5, 1])  # which face of a box
    group = surface * 1000 + facing
    pools = [list(rng.permutation(np.flatnonzero(group == g))) for g in np.unique(group)]
    chosen: list[int] = []
    while len(chosen) < count and any(pools):
        for pool in pools:
            if pool and len(chosen) < count:
                chosen.append(pool.pop())
    order = np.array(chosen)
    idx = np.sort(order)
    rank = np.empty(len(pixels), int)
    rank[order] = np.arange(len(order))
    rank = rank[idx]
    pixels, points, normals, surface = pixels[idx], points[idx], normals[idx], surface[idx]
    sky = geometry.sky_visibility(points, normals, sky_rays, seed)
    bounce = BounceOperator(geometry, points, normals, voxel_m=0.25, seed=seed) if interreflection else None
    return SampleSet(pixels.astype(int), points, normals, surface, sky, bounce, rank)


@dataclass
class Observations:
    values: np.ndarray  # (n, 3) linear RGB, 3x3 mean around each sample pixel
    weights: np.ndarray  # (n, 3) 1 / (d linear / d code): residuals times these are in codes
    used: np.ndarray  # (n,) bool: not saturated, not black


def observe(image_bgr: np.ndarray, samples: SampleSet, response: Response) -> Observations:
    """Read the samples from an 8-bit BGR frame."""
    if image_bgr.ndim != 3 or image_bgr.shape[2] < 3 or image_bgr.dtype != np.uint8:
        raise ValueError(f"expected an 8-bit colour image, got {image_bgr.dtype} {image_bgr.shape}")
    h, w = image_bgr.shape[:2]
    offsets = np.array([(du, dv) for dv in (-1, 0, 1) for du in (-1, 0, 1)])
    u = np.clip(samples.pixels[:, None, 0] + offsets[None, :, 0], 0, w - 1)
    v = np.clip(samples.pixels[:, None, 1] + offsets[None, :, 1], 0, h - 1)
    codes = image_bgr[v, u, 2::-1].astype(np.int64)  # (n, 9, 3) RGB
    linear = np.stack([response.table[codes[..., c], c] for c in range(3)], axis=-1).mean(axis=1)
    mean_code = np.clip(np.rint(codes.mean(axis=1)).astype(int), 0, 255)
    slope = np.stack([response.slope[mean_code[:, c], c] for c in range(3)], axis=-1)
    used = (codes.max(axis=(1, 2)) < SATURATED_CODE) & (codes.max(axis=(1, 2)) > BLACK_CODE)
    slope = np.maximum(slope, response.slope[MIN_WEIGHT_CODE].mean())  # dark pixels do not dominate
    return Observations(linear, 1.0 / slope, used)

"""Synthetic stereo correspondences with known motion for the solver tests."""

from __future__ import annotations

import numpy as np

from appliance.estimators.egomotion import twist
from appliance.estimators.egomotion.rig import StereoRig

FOCAL, CX, CY, BASELINE = 700.0, 600.0, 180.0, 0.54


def rig() -> StereoRig:
    k = np.array([[FOCAL, 0, CX], [0, FOCAL, CY], [0, 0, 1.0]])
    p0 = np.hstack([k, np.zeros((3, 1))])
    p1 = np.hstack([k, [[-FOCAL * BASELINE], [0], [0]]])
    return StereoRig(p0, p1)


def motion() -> np.ndarray:
    """A forward drive with a turn: 1 m forward, 0.1 m sideways, 2 degrees of yaw and some pitch."""
    return twist.exp(np.array([0.1, -0.02, -1.0, 0.005, 0.035, 0.003]))


def scene(rng: np.random.Generator, n: int, near: float, far: float) -> np.ndarray:
    """Points (n, 3) in view, depths uniform in 1/depth between ``near`` and ``far`` (m)."""
    inverse = rng.uniform(1.0 / far, 1.0 / near, n)
    depth = 1.0 / inverse
    u, v = rng.uniform(50, 1150, n), rng.uniform(30, 330, n)
    return np.column_stack([(u - CX) * depth / FOCAL, (v - CY) * depth / FOCAL, depth])


def observe(stereo: StereoRig, points: np.ndarray, transform: np.ndarray, rng: np.random.Generator,
            noise_px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Noisy triangulated points at t and noisy pixels at t+1 (left, right)."""
    pix = [stereo.project(c, points) + rng.normal(0, noise_px, (len(points), 2)) for c in (0, 1)]
    pix[1][:, 1] = pix[0][:, 1]  # rectified: matched on the row
    triangulated = stereo.triangulate(pix[0], pix[1])
    moved = twist.transform_points(transform, points)
    left = stereo.project(0, moved) + rng.normal(0, noise_px, (len(points), 2))
    right = stereo.project(1, moved) + rng.normal(0, noise_px, (len(points), 2))
    return triangulated, left, right

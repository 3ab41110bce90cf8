"""Paper 10's 3-D point / 3-D line pose solver.

Each observation at t+1 (a pixel of the left or right camera) becomes the Plücker line
(r, m = o_c x r) through that camera's optical centre ``o_c``; a point p (triangulated at t) moved
by the rigid motion M lies on it when ``F(M p) = M p x r - m = 0`` (eq. 5-6; the norm is the
point-to-line distance, m). The motion is a twist, linearised as ``I + xi~`` around the current
estimate and iterated (Gauss-Newton on all constraints of both cameras). With ``scaling`` each
constraint is multiplied by ``1 / ||o_c - M p||`` (eq. 7-8): a constant image uncertainty then
weighs the same at every depth. The solver runs on a batch of problems at once (RANSAC).

Note on the paper's text: eq. 5 and the third row of the twist matrix carry typesetting slips; the
cross-product form above is the one its prose describes. Eq. 7 divides by ``w_p`` while eq. 8 and
figure 1c make the factor ``d_I / d_p``; we multiply by ``1 / ||o_c - RBM(p)||`` as figure 1c says.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from appliance.estimators.egomotion import twist
from appliance.estimators.egomotion.rig import StereoRig

DAMPING = 1e-9  # relative Levenberg term: keeps degenerate minimal sets solvable


@dataclass(frozen=True)
class Lines:
    """Plücker lines of the observations of one camera: unit directions ``r`` and moments ``m``
    (..., N, 3), and the camera centre ``centre`` (3,)."""

    r: np.ndarray
    m: np.ndarray
    centre: np.ndarray

    def take(self, index: np.ndarray) -> Lines:
        return Lines(self.r[index], self.m[index], self.centre)


def observation_lines(rig: StereoRig, camera: int, pixels: np.ndarray) -> Lines:
    """The lines from ``camera``'s centre through ``pixels`` (N, 2)."""
    r = rig.rays(camera, pixels)
    centre = rig.centres[camera]
    return Lines(r, np.cross(centre, r), centre)


@dataclass(frozen=True)
class Solution:
    """A solved motion (4x4, maps points of frame t into frame t+1), its covariance (6x6, twist
    order v then w, m and rad), the RMS constraint residual and the iterations used."""

    transform: np.ndarray
    covariance: np.ndarray
    rms_residual: float
    iterations: int


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of vectors (..., 3), without np.cross's axis handling (it dominates small batches)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _system(points: np.ndarray, lines: tuple[Lines, ...], scaling: bool,
            weights: tuple[np.ndarray, ...] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Stacked Jacobian (..., 3 K N, 6) and residuals (..., 3 K N) at the moved ``points``,
    each camera's constraints multiplied by its ``weights`` (N,) when given."""
    jacobians, residuals = [], []
    for k, line in enumerate(lines):
        error = _cross(points, line.r) - line.m  # (..., N, 3)
        r_hat = twist.hat(line.r)
        # d(p x r)/dp = -[r]x ; p -> p + dv + dw x p gives dp/d(v, w) = [I, -[p]x], and
        # [r]x [p]x = p r^T - (r . p) I
        r_dot_p = np.einsum("...i,...i->...", line.r, points)
        r_hat_p_hat = points[..., :, None] * line.r[..., None, :] - r_dot_p[..., None, None] * np.eye(3)
        jac = np.concatenate([-r_hat, r_hat_p_hat], axis=-1)  # (..., N, 3, 6)
        if scaling:
            offset = points - line.centre
            weight = 1.0 / np.maximum(np.sqrt(np.einsum("...i,...i->...", offset, offset)), 1e-6)
            error = error * weight[..., None]
            jac = jac * weight[..., None, None]
        if weights is not None:
            error = error * weights[k][..., None]
            jac = jac * weights[k][..., None, None]
        jacobians.append(jac.reshape(*jac.shape[:-3], -1, 6))
        residuals.append(error.reshape(*error.shape[:-2], -1))
    return np.concatenate(jacobians, axis=-2), np.concatenate(residuals, axis=-1)


def _step(jac: np.ndarray, res: np.ndarray) -> np.ndarray:
    normal = np.swapaxes(jac, -1, -2) @ jac
    rhs = -np.einsum("...ki,...k->...i", jac, res)
    scale = np.trace(normal, axis1=-2, axis2=-1)[..., None, None] / 6.0 + 1e-12
    normal = normal + DAMPING * scale * np.eye(6)
    return np.linalg.solve(normal, rhs[..., None])[..., 0]


def solve_batch(points: np.ndarray, lines: tuple[Lines, ...], initial: np.ndarray,
                scaling: bool, iterations: int) -> np.ndarray:
    """Fixed-iteration solves of a batch: ``points`` (H, N, 3), lines (H, N, 3) per camera,
    ``initial`` (4, 4) or (H, 4, 4). Returns the transforms (H, 4, 4)."""
    transforms = np.broadcast_to(twist.rigid(initial), (points.shape[0], 4, 4)).copy()
    for _ in range(iterations):
        moved = np.einsum("hij,hnj->hni", transforms[:, :3, :3], points) + transforms[:, None, :3, 3]
        jac, res = _system(moved, lines, scaling)
        transforms = twist.exp(_step(jac, res)) @ transforms
    return transforms


def depth_weights(points: np.ndarray, lines: tuple[Lines, ...], transform: np.ndarray,
                  baseline_m: float, ratio: float) -> tuple[np.ndarray, ...]:
    """Per camera (N,): the weight of each point's constraint once its depth uncertainty is
    counted beside the image's. A point triangulated at depth z from disparity d = f b / z is
    uncertain along its ray by |p| z sigma_d / (f b); moved by ``transform``, that spreads the
    constraint by the ray's share across the new line of sight, over the distance (an angle,
    like the scaled constraint's image noise sigma_px / f). The weight is
    1 / sqrt(1 + (depth angle / image angle)^2), with ``ratio`` = sigma_d / sigma_px."""
    rotation, moved = transform[:3, :3], twist.transform_points(transform, points)
    reach = np.linalg.norm(points, axis=1)
    along = (points / np.maximum(reach, 1e-9)[:, None]) @ rotation.T  # the old ray, turned
    spread = reach * points[:, 2] * ratio / baseline_m  # (N,) sigma_range * f / sigma_px
    out = []
    for line in lines:
        across = np.linalg.norm(_cross(along, line.r), axis=1)
        distance = np.maximum(np.linalg.norm(moved - line.centre, axis=1), 1e-6)
        out.append(1.0 / np.sqrt(1.0 + (spread * across / distance) ** 2))
    return tuple(out)


def solve(points: np.ndarray, lines: tuple[Lines, ...], initial: np.ndarray | None = None,
          scaling: bool = True, max_iterations: int = 30, tolerance: float = 1e-8,
          weights: tuple[np.ndarray, ...] | None = None) -> Solution:
    """Iterate the linearised constraints of ``points`` (N, 3) and ``lines`` to convergence
    (each camera's constraints multiplied by ``weights``, when given)."""
    transform = np.eye(4) if initial is None else twist.rigid(initial)
    used = 0
    for used in range(1, max_iterations + 1):  # noqa: B007
        moved = twist.transform_points(transform, points)
        jac, res = _system(moved, lines, scaling, weights)
        delta = _step(jac, res)
        transform = twist.exp(delta) @ transform
        if float(np.linalg.norm(delta)) < tolerance:
            break  # converged: the last linearisation serves the covariance (the step was nil)
    else:
        moved = twist.transform_points(transform, points)
        jac, res = _system(moved, lines, scaling, weights)
    dof = max(2 * len(lines) * len(points) - 6, 1)  # each line constraint has rank 2
    sigma2 = float(res @ res) / dof
    try:
        covariance = sigma2 * np.linalg.inv(jac.T @ jac)
    except np.linalg.LinAlgError:
        covariance = np.full((6, 6), np.inf)
    return Solution(transform, covariance, float(np.sqrt(float(res @ res) / max(len(res), 1))), used)

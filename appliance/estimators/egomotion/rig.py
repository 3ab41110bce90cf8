"""A rectified stereo rig given by its two 3x4 projection matrices (KITTI ``P0``/``P1``): camera
centres, viewing rays, projection and triangulation. Coordinates are the left camera's (m)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from appliance.errors import ConfigError
from drivers.samples import StereoCalibration


@dataclass(frozen=True)
class StereoRig:
    """Projection matrices ``p_left``, ``p_right`` (3x4, pixels) of a rectified pair."""

    p_left: np.ndarray
    p_right: np.ndarray
    centres: np.ndarray = field(init=False, repr=False)  # (2, 3) optical centres o_c
    _inverse: np.ndarray = field(init=False, repr=False)  # (2, 3, 3) inverses of P[:, :3]

    def __post_init__(self) -> None:
        projections = np.stack([np.asarray(self.p_left, float), np.asarray(self.p_right, float)])
        if projections.shape != (2, 3, 4):
            raise ConfigError("stereo rig: projection matrices must be 3x4")
        try:
            inverse = np.linalg.inv(projections[:, :, :3])
        except np.linalg.LinAlgError as exc:
            raise ConfigError("stereo rig: singular projection matrix") from exc
        centres = -np.einsum("cij,cj->ci", inverse, projections[:, :, 3])
        if np.linalg.norm(centres[1] - centres[0]) <= 0:
            raise ConfigError("stereo rig: the two cameras share one centre (zero baseline)")
        object.__setattr__(self, "p_left", projections[0])
        object.__setattr__(self, "p_right", projections[1])
        object.__setattr__(self, "centres", centres)
        object.__setattr__(self, "_inverse", inverse)

    @classmethod
    def from_calibration(cls, calibration: StereoCalibration) -> StereoRig:
        """From a ``drivers.samples.StereoCalibration``."""
        p0, p1 = calibration.projection_matrices()
        return cls(p0, p1)

    @property
    def focal_px(self) -> float:
        return float(self.p_left[0, 0])

    @property
    def baseline_m(self) -> float:
        return float(np.linalg.norm(self.centres[1] - self.centres[0]))

    def projection(self, camera: int) -> np.ndarray:
        return self.p_left if camera == 0 else self.p_right

    def rays(self, camera: int, pixels: np.ndarray) -> np.ndarray:
        """Unit directions (N, 3) of the viewing rays through ``pixels`` (N, 2) of ``camera``."""
        homogeneous = np.column_stack([pixels, np.ones(len(pixels))])
        directions = homogeneous @ self._inverse[camera].T
        return directions / np.linalg.norm(directions, axis=1, keepdims=True)

    def project(self, camera: int, points: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) of points (..., 3) in the left camera frame; NaN behind the camera."""
        p = self.projection(camera)
        h = points @ p[:, :3].T + p[:, 3]
        z = h[..., 2:3]
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(z > 1e-9, h[..., :2] / z, np.nan)

    def triangulate(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """3-D points (N, 3) from matched pixels (N, 2) in the left and right image."""
        if len(left) == 0:
            return np.zeros((0, 3))
        # the linear method of cv2.triangulatePoints in inhomogeneous form, batched: each pixel
        # gives two equations A X = b in the point X; the 3x3 normal equations of all points are
        # solved at once (exact where the rows agree, as in a rectified pair)
        rows, rhs = [], []
        for p, pixels in ((self.p_left, left), (self.p_right, right)):
            for axis in (0, 1):
                row = pixels[:, axis:axis + 1] * p[2] - p[axis]  # (N, 4)
                rows.append(row[:, :3])
                rhs.append(-row[:, 3])
        a = np.stack(rows, axis=1)  # (N, 4, 3)
        b = np.stack(rhs, axis=1)  # (N, 4)
        normal = np.einsum("nki,nkj->nij", a, a)
        with np.errstate(divide="ignore", invalid="ignore"):
            det = np.linalg.det(normal)
            ok = np.abs(det) > 1e-12 * np.einsum("nii->n", normal) ** 3
            normal[~ok] = np.eye(3)
            points = np.linalg.solve(normal, np.einsum("nki,nk->ni", a, b)[..., None])[..., 0]
        points[~ok] = np.nan
        return points

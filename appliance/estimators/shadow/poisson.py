"""Re-integration of a (modified) gradient field: solve lap(q) = div(g) with Neumann boundary
conditions by the cosine transform (paper 02, eq. 16; Finlayson et al.).

Forward differences for the gradient and backward differences for the divergence make the
5-point Laplacian with mirrored borders, which the type-II DCT diagonalises exactly, so an
image's own gradient re-integrates to the image up to an additive constant.
"""

from __future__ import annotations

import numpy as np
from scipy import fft


def forward_gradient(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward differences along x and y (zero on the last column / row: Neumann)."""
    gx = np.zeros_like(image, dtype=np.float64)
    gy = np.zeros_like(image, dtype=np.float64)
    gx[:, :-1] = np.diff(image, axis=1)
    gy[:-1, :] = np.diff(image, axis=0)
    return gx, gy


def divergence(gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """Backward-difference divergence, the adjoint partner of ``forward_gradient``."""
    div = gx.astype(np.float64).copy()
    div[:, 1:] -= gx[:, :-1]
    dy = gy.astype(np.float64).copy()
    dy[1:, :] -= gy[:-1, :]
    return div + dy


def solve_poisson(rhs: np.ndarray) -> np.ndarray:
    """The zero-mean q (H x W, float64) with lap(q) = rhs under Neumann borders."""
    h, w = rhs.shape
    coeffs = fft.dctn(rhs, type=2, norm="ortho")
    ky = 2.0 * np.cos(np.pi * np.arange(h) / h) - 2.0
    kx = 2.0 * np.cos(np.pi * np.arange(w) / w) - 2.0
    denom = ky[:, None] + kx[None, :]
    denom[0, 0] = 1.0
    coeffs /= denom
    coeffs[0, 0] = 0.0
    return fft.idctn(coeffs, type=2, norm="ortho")


def reintegrate(gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """The image (zero mean) whose forward gradient is closest to (gx, gy) in least squares."""
    return solve_poisson(divergence(gx, gy))

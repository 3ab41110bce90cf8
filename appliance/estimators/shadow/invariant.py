"""The illumination-invariant image (paper 02, eqs. 8-14) and its calibration.

Log band ratios (ln R/G, ln B/G) of a Planckian-lit Lambertian surface move along one line as the
colour temperature changes; projecting onto the unit vector at ``angle_deg`` from the ln R/G axis,
orthogonal to that line, removes the illuminant. ``calibrate_angle`` finds the angle from frames
of one scene under changing daylight by minimising the entropy of the projection (Finlayson,
Drew & Lu 2004): the right projection collapses each surface to one value.
"""

from __future__ import annotations

import numpy as np

PAPER_ANGLE_DEG = 39.4  # the paper's camera; use ``calibrate_angle`` for yours


def log_chromaticity(image: np.ndarray) -> np.ndarray:
    """H x W x 2 array (ln R/G, ln B/G) of a BGR image (offset 1 DN against log 0)."""
    bgr = image.astype(np.float32) + 1.0
    log_g = np.log(bgr[..., 1])
    return np.stack([np.log(bgr[..., 2]) - log_g, np.log(bgr[..., 0]) - log_g], axis=-1)


def invariant_image(image: np.ndarray, angle_deg: float = PAPER_ANGLE_DEG) -> np.ndarray:
    """gs = a1 ln(R/G) + a2 ln(B/G) with a = (cos angle, sin angle) (eq. 13)."""
    chi = log_chromaticity(image)
    a = np.deg2rad(angle_deg)
    return np.cos(a) * chi[..., 0] + np.sin(a) * chi[..., 1]


def projection_entropy(chi: np.ndarray, angle_deg: float) -> float:
    """Shannon entropy (bits) of the projected chromaticities, bin width by Scott's rule on the
    central 90 % of values."""
    a = np.deg2rad(angle_deg)
    values = np.cos(a) * chi[:, 0] + np.sin(a) * chi[:, 1]
    lo, hi = np.percentile(values, [5, 95])
    values = values[(values >= lo) & (values <= hi)]
    if len(values) < 2 or hi <= lo:
        return 0.0
    width = 3.5 * values.std() / len(values) ** (1 / 3)
    bins = max(2, int(np.ceil((hi - lo) / max(width, 1e-9))))
    counts, _ = np.histogram(values, bins=bins, range=(lo, hi))
    p = counts[counts > 0] / len(values)
    return float(-(p * np.log2(p)).sum())


def calibrate_angle(frames: list[np.ndarray], step_deg: float = 0.5, max_pixels: int = 200_000,
                    min_level: float = 12.0, seed: int = 0) -> tuple[float, np.ndarray]:
    """The projection angle (deg, 0-180) of least entropy over pixels of ``frames`` (BGR), and
    the entropy curve (angle, bits) rows. Dark and saturated pixels are left out."""
    rng = np.random.default_rng(seed)
    pools = []
    for frame in frames:
        pixels = frame.reshape(-1, 3)
        ok = (pixels.min(axis=1) >= min_level) & (pixels.max(axis=1) < 250)
        pools.append(pixels[ok])
    pixels = np.concatenate(pools) if pools else np.zeros((0, 3), np.uint8)
    if len(pixels) > max_pixels:
        pixels = pixels[rng.choice(len(pixels), max_pixels, replace=False)]
    chi = log_chromaticity(pixels[None, :, :])[0].astype(np.float64)
    angles = np.arange(0.0, 180.0, step_deg)
    curve = np.array([[a, projection_entropy(chi, a)] for a in angles])
    return float(angles[int(curve[:, 1].argmin())]), curve


def calibrate_angle_spread(frames: list[np.ndarray], block: int = 8,
                           min_level: float = 12.0) -> tuple[float, np.ndarray]:
    """The projection angle (deg, 0-180) orthogonal to the direction along which the scene's
    log-chromaticities move from frame to frame (pooled covariance of each block's deviation
    from its own mean over time: a static scene under changing daylight moves along the
    illuminant line). Blocks of ``block`` px are averaged first against noise. Returns the
    angle and the 2 x 2 pooled covariance."""
    if len(frames) < 2:
        raise ValueError("calibration needs at least two frames")
    h, w = frames[0].shape[:2]
    hb, wb = h // block, w // block
    stack = []
    for frame in frames:
        cropped = frame[: hb * block, : wb * block].astype(np.float32)
        means = cropped.reshape(hb, block, wb, block, 3).mean(axis=(1, 3))
        stack.append(means)
    blocks = np.stack(stack)  # T x hb x wb x 3
    ok = (blocks.min(axis=(0, 3)) >= min_level) & (blocks.max(axis=(0, 3)) < 250)
    chi = log_chromaticity(blocks)[:, ok]  # T x N x 2
    dev = (chi - chi.mean(axis=0, keepdims=True)).reshape(-1, 2).astype(np.float64)
    cov = dev.T @ dev / max(1, len(dev))
    values, vectors = np.linalg.eigh(cov)
    light = vectors[:, int(values.argmax())]
    angle = (np.degrees(np.arctan2(light[1], light[0])) + 90.0) % 180.0
    return float(angle), cov

"""Key-frame primitives of a gesture class (paper 04, sections 5-6).

Per-t statistics of the resampled training repetitions: mean m(t) and covariance C(t). The
density measure is V(t) = |C(t)|^(1/2) (the volume of the Mahalanobis ellipsoid, eq. 2 reduced).
The criterion, eqs. 3-5: lambda(t) = sum_i w_i a_i(t) with a_i(t) = D_i(t) delta_i(t)^2, where
delta_i is the gap between m and the cubic spline c through the end points and the primitives
chosen so far. The paper calls the weight "the density V" while V is a volume; since it wants
primitives where the training data lie closest and says the product resembles a Mahalanobis
distance, ``density="inverse"`` (the default) weighs by 1/V_i (V_i = sigma_i, normalised to mean 1);
``"volume"`` takes V_i literally; ``"none"`` is the paper's "without density" curve.

Greedy selection adds argmax lambda until ``count`` primitives; ``optimise`` then moves each
primitive one sample either way while that lowers the total reconstruction error, repeating
until none moves (section 6.1). The reconstruction error is sum_t sum_i delta_i(t)^2 / n (deg^2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

DENSITY_MODES = ("inverse", "volume", "none")


@dataclass(frozen=True, slots=True)
class ClassStats:
    mean: np.ndarray  # (n, 4) degrees
    cov: np.ndarray  # (n, 4, 4) degrees^2

    @property
    def grid(self) -> np.ndarray:
        return np.linspace(0.0, 1.0, len(self.mean))


def class_stats(trajectories: np.ndarray) -> ClassStats:
    """(m, n, 4) resampled repetitions -> per-t mean and covariance (needs m >= 2)."""
    data = np.asarray(trajectories, float)
    if data.ndim != 3 or data.shape[0] < 2:
        raise ValueError(f"need at least two repetitions of shape (n, 4); got {data.shape}")
    mean = data.mean(axis=0)
    centred = data - mean
    cov = np.einsum("mti,mtj->tij", centred, centred) / (data.shape[0] - 1)
    return ClassStats(mean, cov)


def volume(cov: np.ndarray) -> np.ndarray:
    """V(t) = |C(t)|^(1/2) for (n, 4, 4) covariances."""
    return np.sqrt(np.clip(np.linalg.det(cov), 0.0, None))


def angle_weights(cov: np.ndarray, density: str, floor_deg: float = 0.5) -> np.ndarray:
    """(n, 4) per-angle density weights D_i(t), each column normalised to mean 1."""
    if density not in DENSITY_MODES:
        raise ValueError(f"density {density!r} is not one of {DENSITY_MODES}")
    sigma = np.sqrt(np.maximum(np.diagonal(cov, axis1=1, axis2=2), floor_deg**2))
    if density == "none":
        return np.ones_like(sigma)
    weight = 1.0 / sigma if density == "inverse" else sigma
    return weight / weight.mean(axis=0)


def reconstruct(mean: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """The cubic spline through the mean at the sorted knot indices (end points included)."""
    grid = np.linspace(0.0, 1.0, len(mean))
    return CubicSpline(grid[knots], mean[knots], axis=0)(grid)


def _knots(primitives: list[int], n: int) -> np.ndarray:
    return np.array(sorted({0, n - 1, *primitives}))


def reconstruction_error(mean: np.ndarray, primitives: list[int]) -> float:
    """sum_t sum_i delta_i(t)^2 / n, degrees^2."""
    gap = mean - reconstruct(mean, _knots(primitives, len(mean)))
    return float(np.sum(gap**2) / len(mean))


def criterion(stats: ClassStats, primitives: list[int], weights: np.ndarray, density: str) -> np.ndarray:
    """lambda(t) for the current primitives."""
    gap = stats.mean - reconstruct(stats.mean, _knots(primitives, len(stats.mean)))
    return (angle_weights(stats.cov, density) * gap**2) @ weights


@dataclass(frozen=True, slots=True)
class Selection:
    primitives: tuple[int, ...]  # sample indices into the t grid, sorted
    errors: tuple[float, ...]  # reconstruction error after 1, 2, ... primitives


def select_primitives(stats: ClassStats, count: int, *, density: str = "inverse", optimise: bool = True,
                      weights: tuple[float, ...] = (0.25, 0.25, 0.25, 0.25)) -> Selection:
    """Greedy primitive selection, optionally with the local position optimisation."""
    n = len(stats.mean)
    w = np.asarray(weights, float)
    if len(w) != stats.mean.shape[1] or abs(w.sum() - 1.0) > 1e-6:
        raise ValueError(f"weights {weights} must be {stats.mean.shape[1]} numbers summing to 1")
    count = min(count, n - 2)
    chosen: list[int] = []
    errors = []
    for _ in range(count):
        lam = criterion(stats, chosen, w, density)
        lam[[0, n - 1, *chosen]] = -np.inf
        chosen.append(int(np.argmax(lam)))
        if optimise:
            chosen = optimise_positions(stats.mean, chosen)
        errors.append(reconstruction_error(stats.mean, chosen))
    return Selection(tuple(sorted(chosen)), tuple(errors))


def optimise_positions(mean: np.ndarray, primitives: list[int]) -> list[int]:
    """Section 6.1: move primitives one step along t while that lowers the error sum."""
    n = len(mean)
    current = list(primitives)
    best = reconstruction_error(mean, current)
    moved = True
    while moved:
        moved = False
        for j in range(len(current)):
            for step in (-1, 1):
                candidate = current[j] + step
                if not 0 < candidate < n - 1 or candidate in current:
                    continue
                trial = [*current[:j], candidate, *current[j + 1:]]
                error = reconstruction_error(mean, trial)
                if error < best - 1e-12:
                    current, best, moved = trial, error, True
    return current

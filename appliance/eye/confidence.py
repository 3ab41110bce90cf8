"""Confidence that a fitted ellipse is the pupil: features of the fit mapped through a logistic
model whose coefficients were fitted on simulated sequences (``fieldsense eye calibrate``)."""

from __future__ import annotations

import math

import numpy as np

from appliance.eye.ellipse import Ellipse

# logistic coefficients over FEATURES (intercept first), fitted on simulated sequences by
#   fieldsense eye calibrate-confidence --frames 100 --seeds 2
# (scenarios eye and eye-hard, methods dt and ac: 800 fits, 762 right)
COEFFICIENTS: tuple[float, ...] = (-13.659, 2.088, 1.586, 7.739, 6.195)
FEATURES = ("log_snr", "edge_support", "roundness", "darkness")


def features(ellipse: Ellipse, prep, mp: float, mb: float, template) -> dict[str, float]:
    """Contrast over noise, the share of the contour with a dark-to-bright step, axis ratio, and
    how near the inside is to the darkest grey of the image (the pupil, not the iris)."""
    step = mb - mp
    snr = max(step, 0.0) / max(prep.noise, 0.5)
    support = edge_support(prep.smooth, ellipse, max(step / 3.0, 2.0 * prep.noise))
    e = ellipse.canonical()
    darkness = (prep.median - mp) / max(prep.median - prep.dark, 1.0)
    return {"log_snr": math.log1p(snr), "edge_support": support, "roundness": e.b / max(e.a, 1e-6),
            "darkness": float(np.clip(darkness, -1.0, 1.5)), "step": step, "mean_p": mp, "mean_b": mb}


def edge_support(image: np.ndarray, ellipse: Ellipse, level: float, n: int = 48) -> float:
    """Fraction of ``n`` contour points where the image just outside is brighter than just
    inside by at least ``level`` grey levels."""
    from scipy.ndimage import map_coordinates

    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    c, s = math.cos(ellipse.theta), math.sin(ellipse.theta)
    offset = max(1.0, 0.12 * ellipse.radius)
    inner = _ring(ellipse, t, c, s, -offset)
    outer = _ring(ellipse, t, c, s, offset)
    vi = map_coordinates(image.astype(np.float32), inner[::-1], order=1, mode="nearest")
    vo = map_coordinates(image.astype(np.float32), outer[::-1], order=1, mode="nearest")
    return float(np.mean(vo - vi > level))


def _ring(e: Ellipse, t: np.ndarray, c: float, s: float, offset: float) -> np.ndarray:
    a, b = max(e.a + offset, 0.5), max(e.b + offset, 0.5)
    x, y = a * np.cos(t), b * np.sin(t)
    return np.stack([e.cx + c * x - s * y, e.cy + s * x + c * y])


def fit_logistic(x: np.ndarray, y: np.ndarray, l2: float = 1e-4) -> tuple[float, ...]:
    """Logistic regression (intercept first) by minimising the mean log loss with a small ridge."""
    from scipy.optimize import minimize

    design = np.hstack([np.ones((len(x), 1)), x])

    def loss(w: np.ndarray) -> tuple[float, np.ndarray]:
        z = design @ w
        p = 1.0 / (1.0 + np.exp(-z))
        value = np.mean(np.logaddexp(0, z) - y * z) + l2 * np.sum(w[1:] ** 2)
        grad = design.T @ (p - y) / len(y) + 2 * l2 * np.r_[0.0, w[1:]]
        return float(value), grad

    w = minimize(loss, np.zeros(design.shape[1]), jac=True, method="BFGS").x
    return tuple(round(float(v), 3) for v in w)


def confidence(feats: dict[str, float], coefficients: tuple[float, ...] = COEFFICIENTS) -> float:
    z = coefficients[0] + sum(w * feats[name] for w, name in zip(coefficients[1:], FEATURES, strict=True))
    return float(1.0 / (1.0 + math.exp(-z)))

"""Confidence that a fitted ellipse is the pupil: features of the fit mapped through a logistic
model whose coefficients were fitted on simulated sequences (``fieldsense eye calibrate``)."""

from __future__ import annotations

import math

import numpy as np

from appliance.estimators.eye.ellipse import Ellipse

# logistic coefficients over FEATURES (intercept first), fitted on varied simulated eyes by
#   fieldsense eye calibrate-confidence   (defaults: 40 varied scenes x 6 frames + eye, eye-hard x 30)
# (independent frames, methods dt and ac: 600 fits, 418 right)
COEFFICIENTS: tuple[float, ...] = (-11.373, -1.675, 6.693, 6.18, 2.723, -0.497, -2.896)
FEATURES = ("contrast", "edge_support", "roundness", "darkness", "inside_spread", "ring_off")


def features(ellipse: Ellipse, prep, mp: float, mb: float, template) -> dict[str, float]:
    """Fit-quality measures that do not depend on the image's scale, gain or noise level:
    ``contrast`` the step mean(B) - mean(P) over the crop's grey span (95th - 0.5th percentile);
    ``edge_support`` the share of the contour with a clear dark-to-bright step outward;
    ``roundness`` the axis ratio; ``darkness`` how near the inside is to the darkest grey (the
    pupil, not the iris); ``inside_spread`` the interquartile range inside the ellipse over the
    step (a fit locked on the iris holds the pupil too); ``ring_off`` the share of the ring
    just outside the contour that falls off the image or on padding."""
    step = mb - mp
    span = max(prep.bright - prep.dark, 1.0)
    support = edge_support(prep.smooth, ellipse, max(step / 3.0, 2.0 * prep.noise))
    e = ellipse.canonical()
    darkness = (prep.median - mp) / max(prep.median - prep.dark, 1.0)
    inside = _inside_values(prep.smooth, ellipse)
    q25, q75 = np.percentile(inside, (25, 75))
    return {"contrast": float(np.clip(step / span, -1.0, 1.5)), "edge_support": support,
            "roundness": e.b / max(e.a, 1e-6), "darkness": float(np.clip(darkness, -1.0, 1.5)),
            "inside_spread": float(np.clip((q75 - q25) / max(step, 1.0), 0.0, 2.0)),
            "ring_off": _ring_off(prep.valid, ellipse), "step": step, "mean_p": mp, "mean_b": mb}


def _inside_values(image: np.ndarray, ellipse: Ellipse) -> np.ndarray:
    """Grey levels at points spread over the inner 85 % of the ellipse (bilinear)."""
    from scipy.ndimage import map_coordinates

    r, t = np.meshgrid(np.linspace(0.1, 0.85, 6), np.linspace(0, 2 * np.pi, 24, endpoint=False))
    c, s = math.cos(ellipse.theta), math.sin(ellipse.theta)
    x, y = ellipse.a * r * np.cos(t), ellipse.b * r * np.sin(t)
    pts = np.stack([(ellipse.cy + s * x + c * y).ravel(), (ellipse.cx + c * x - s * y).ravel()])
    return map_coordinates(image.astype(np.float32), pts, order=1, mode="nearest")


def _ring_off(valid: np.ndarray, ellipse: Ellipse, n: int = 48) -> float:
    """Share of points at 1.3 times the contour outside the image or on padding."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    c, s = math.cos(ellipse.theta), math.sin(ellipse.theta)
    x, y = 1.3 * ellipse.a * np.cos(t), 1.3 * ellipse.b * np.sin(t)
    px = np.round(ellipse.cx + c * x - s * y).astype(int)
    py = np.round(ellipse.cy + s * x + c * y).astype(int)
    h, w = valid.shape
    on = (px >= 0) & (px < w) & (py >= 0) & (py < h)
    ok = np.zeros(n, bool)
    ok[on] = valid[py[on], px[on]]
    return float(1.0 - ok.mean())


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

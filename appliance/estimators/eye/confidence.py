"""Confidence that a fitted ellipse is the pupil: features of the fit mapped through a logistic
model whose coefficients were fitted on simulated sequences (``fieldsense bench eye --fit-confidence``)."""

from __future__ import annotations

import math

import numpy as np

from appliance.estimators.eye import feature_kernels as kernels
from appliance.estimators.eye.ellipse import Ellipse

# logistic coefficients over FEATURES (intercept first), fitted on varied simulated eyes by
#   fieldsense bench eye --fit-confidence   (defaults: 40 varied scenes x 6 frames + eye, eye-hard x 30;
#   independent frames, methods dt and ac: 600 fits, 455 right)
COEFFICIENTS: tuple[float, ...] = (-8.217, -2.555, 5.113, 6.823, 1.444, -2.681, -4.959)
FEATURES = ("contrast", "edge_support", "roundness", "darkness", "inside_spread", "ring_off")


def features(ellipse: Ellipse, prep, mp: float, mb: float, template=None) -> dict[str, float]:
    """Fit-quality measures that do not depend on the image's scale, gain or noise level:
    ``contrast`` the step mean(B) - mean(P) over the crop's grey span (95th - 0.5th percentile);
    ``edge_support`` the share of the contour with a clear dark-to-bright step outward;
    ``roundness`` the axis ratio; ``darkness`` how near the inside is to the darkest grey (the
    pupil, not the iris); ``inside_spread`` the interquartile range inside the ellipse over the
    step (a fit locked on the iris holds the pupil too); ``ring_off`` the share of the ring
    just outside the contour that falls off the image or on padding. (``template`` is unused,
    kept for callers.)"""
    step = mb - mp
    span = max(prep.bright - prep.dark, 1.0)
    image = prep.smooth
    e = ellipse.canonical()
    shape = (ellipse.cx, ellipse.cy, ellipse.a, ellipse.b, ellipse.theta)
    support = kernels.edge_support(image, *shape, max(step / 3.0, 2.0 * prep.noise), 48)
    darkness = (prep.median - mp) / max(prep.median - prep.dark, 1.0)
    q25, q75 = kernels.inside_quartiles(image, *shape)
    return {"contrast": _clip(step / span, -1.0, 1.5), "edge_support": support,
            "roundness": e.b / max(e.a, 1e-6), "darkness": _clip(darkness, -1.0, 1.5),
            "inside_spread": _clip((q75 - q25) / max(step, 1.0), 0.0, 2.0),
            "ring_off": kernels.ring_off(prep.valid, *shape, 48), "step": step, "mean_p": mp, "mean_b": mb}


def _clip(value: float, low: float, high: float) -> float:
    return float(min(max(value, low), high))


def edge_support(image: np.ndarray, ellipse: Ellipse, level: float, n: int = 48) -> float:
    """Fraction of ``n`` contour points where the image just outside is brighter than just
    inside by at least ``level`` grey levels."""
    return kernels.edge_support(image, ellipse.cx, ellipse.cy, ellipse.a, ellipse.b, ellipse.theta,
                                level, n)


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

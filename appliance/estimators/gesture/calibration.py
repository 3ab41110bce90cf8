"""Confidence calibration shared by the gesture recognisers: the softmax temperature fitted on
left-out gestures."""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize_scalar

Held = list[tuple[str, dict[str, float]]]  # (true label, distances to the classes) per left-out gesture


def fit_temperature(held: Held) -> float:
    """The softmax temperature T that maximises the likelihood of the true labels of left-out
    instances under p(c) ~ exp(-D_c / (2 T))."""
    usable = [(list(d).index(label), np.array(list(d.values()))) for label, d in held if label in d]
    if not usable:
        return 1.0

    def nll(log_t: float) -> float:
        total = 0.0
        for k, d in usable:
            z = -(d - d.min()) / (2.0 * np.exp(log_t))
            total -= z[k] - np.log(np.sum(np.exp(z)))
        return total

    return float(np.exp(minimize_scalar(nll, bounds=(np.log(1e-4), np.log(1e4)), method="bounded").x))

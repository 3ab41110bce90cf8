"""Unknown sun: refining a sun direction by variable projection (paper 01, section 5).

The intensities enter the model linearly, so only the two angles are searched: at each step the
ambient and direct RGB are the weighted least-squares fit for the current direction (soft-L1
weights, reweighted every step), and a Levenberg-Marquardt step over (bearing, elevation) uses
the residuals' derivative with the linear fit projected out (Kaufman's approximation). The shadow
test is in the model (re-cast at every trial direction) and held for the derivative. It replaced a
``least_squares`` over all eight parameters: the same minima, about ten times fewer shadow tests."""

from __future__ import annotations

import numpy as np

ROBUST_SCALE_CODES = 1.5  # soft-L1 scale, codes (as the known-sun fit's first stage)
MAX_STEPS = 25
TOLERANCE_RAD = 2e-5  # a step smaller than this (about 0.001 deg) ends the search
RING_RAD = np.radians(1.5)  # ring search after the refinement: radius ...
RING_POINTS = 8  # ... directions on it
RING_ROUNDS = 3  # ... and moves at most


def angles_vector(az: float, el: float) -> np.ndarray:
    """Scene-frame unit vector from a bearing clockwise from scene +y and an elevation (radians)."""
    return np.array([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)])


class DirectionFit:
    """The samples of one frame with everything but the sun's shading fixed: ``at(az, el)`` gives
    the cost and what the step needs."""

    def __init__(self, geometry, points: np.ndarray, normals: np.ndarray, k_w: np.ndarray,
                 amb_w: np.ndarray, bounce_w: np.ndarray, y_w: np.ndarray) -> None:
        self.geometry, self.points, self.normals = geometry, points, normals
        self.k_w, self.amb_w, self.bounce_w, self.y_w = k_w, amb_w, bounce_w, y_w
        self.robust = np.ones_like(y_w)  # IRLS weights (n, 3)
        self._visible: tuple[tuple[float, float] | None, np.ndarray] = (None, np.zeros(0, bool))
        self.shadow_tests = 0

    def visible(self, az: float, el: float, sun: np.ndarray) -> np.ndarray:
        """The shadow test at these angles (the last one kept: a reweighted fit reuses it)."""
        if self._visible[0] != (az, el):
            self._visible = ((az, el), self.geometry.sun_visible(self.points, self.normals, sun))
            self.shadow_tests += 1
        return self._visible[1]

    def at(self, az: float, el: float) -> dict:
        sun = angles_vector(az, el)
        visible = self.visible(az, el, sun)
        cos = self.normals @ sun
        shade = visible * np.maximum(0.0, cos)
        dir_w = self.k_w * shade[:, None] + self.bounce_w
        cols = np.stack([self.amb_w.T, dir_w.T], axis=2)  # (3, n, 2)
        beta = _weighted_fit(cols, self.y_w.T, self.robust.T)  # (3, 2)
        residual = (cols @ beta[:, :, None])[..., 0] - self.y_w.T  # (3, n)
        cost = float((2 * (np.sqrt(1 + (residual / ROBUST_SCALE_CODES) ** 2) - 1)).sum() / 2)
        return {"az": az, "el": el, "sun": sun, "facing": visible & (cos > 0), "cols": cols, "beta": beta,
                "residual": residual, "cost": cost}

    def reweight(self, state: dict) -> None:
        self.robust = (1.0 / np.sqrt(1.0 + (state["residual"] / ROBUST_SCALE_CODES) ** 2)).T

    def step(self, state: dict, damping: float) -> np.ndarray:
        """Levenberg-Marquardt step in (az, el) from ``state``, the linear fit projected out."""
        az, el = state["az"], state["el"]
        d_az = np.array([np.cos(az) * np.cos(el), -np.sin(az) * np.cos(el), 0.0])
        d_el = np.array([-np.sin(az) * np.sin(el), -np.cos(az) * np.sin(el), np.cos(el)])
        weight = self.robust.T  # (3, n)
        cols = state["cols"]
        jac = np.zeros((3, cols.shape[1], 2))
        for i, derivative in enumerate((d_az, d_el)):
            column = state["facing"] * (self.normals @ derivative)  # d shade / d angle, shadows held
            jac[:, :, i] = (self.k_w * column[:, None]).T * state["beta"][:, 1:2]
        # project out the span of the linear columns (weighted), channel by channel
        wc = cols * weight[..., None]
        normal = np.swapaxes(cols, 1, 2) @ wc + 1e-12 * np.eye(2)
        coef = np.linalg.solve(normal, np.swapaxes(wc, 1, 2) @ jac)  # (3, 2, 2)
        jac = jac - cols @ coef
        jw = jac * weight[..., None]
        lhs = np.einsum("cni,cnj->ij", jw, jac)
        rhs = -np.einsum("cni,cn->i", jw, state["residual"])
        lhs_damped = lhs + damping * np.diag(np.maximum(np.diag(lhs), 1e-12))
        return np.linalg.solve(lhs_damped, rhs)


def _weighted_fit(cols: np.ndarray, y: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Per channel the weighted least-squares (ambient, direct) for 2 columns, both kept >= 0."""
    wc = cols * weight[..., None]
    normal = np.swapaxes(cols, 1, 2) @ wc
    right = (np.swapaxes(wc, 1, 2) @ y[..., None])[..., 0]
    det = normal[:, 0, 0] * normal[:, 1, 1] - normal[:, 0, 1] ** 2
    safe = np.where(det > 1e-12 * normal[:, 0, 0] * normal[:, 1, 1], det, np.inf)
    both = np.stack([normal[:, 1, 1] * right[:, 0] - normal[:, 0, 1] * right[:, 1],
                     normal[:, 0, 0] * right[:, 1] - normal[:, 0, 1] * right[:, 0]], 1) / safe[:, None]
    alone = np.maximum(right / np.maximum(np.diagonal(normal, axis1=1, axis2=2), 1e-30), 0.0)
    ambient_only = np.stack([alone[:, 0], np.zeros(len(alone))], 1)
    return np.where((np.isfinite(safe) & np.all(both >= 0, axis=1))[:, None], both, ambient_only)


def refine_direction(fit: DirectionFit, az: float, el: float, steps: int = MAX_STEPS
                     ) -> tuple[np.ndarray, float]:
    """Levenberg-Marquardt over the two angles from (az, el) (radians); returns (unit sun, cost)."""
    el = float(np.clip(el, 1e-3, np.pi / 2 - 1e-3))
    state = fit.at(az, el)
    fit.reweight(state)
    state = fit.at(az, el)
    damping = 1e-3
    for _ in range(steps):
        delta = fit.step(state, damping)
        trial_el = float(np.clip(state["el"] + delta[1], 1e-3, np.pi / 2 - 1e-3))
        trial = fit.at(state["az"] + delta[0], trial_el)
        if trial["cost"] < state["cost"]:
            state, damping = trial, max(damping / 3, 1e-6)
            fit.reweight(state)
            state = fit.at(state["az"], state["el"])
            if np.abs(delta).max() < TOLERANCE_RAD:
                break
        else:
            damping *= 10
            if damping > 1e6 or np.abs(delta).max() < TOLERANCE_RAD:
                break
    return state["sun"], state["cost"]


def ring_search(fit: DirectionFit, sun: np.ndarray, cost: float, radius_rad: float = RING_RAD,
                rounds: int = RING_ROUNDS) -> tuple[np.ndarray, float]:
    """From a refined direction, try ``RING_POINTS`` directions on a ring ``radius_rad`` around it;
    when one scores lower, refine from there (the refinement's derivative holds the shadows, so
    it can settle where a shadow edge a degree away would fit better). Up to ``rounds`` moves."""
    for _ in range(rounds):
        az = float(np.arctan2(sun[0], sun[1]))
        el = float(np.arcsin(np.clip(sun[2], 0, 1)))
        angles = np.arange(RING_POINTS) * 2 * np.pi / RING_POINTS
        ring = [(az + radius_rad * np.cos(a) / max(np.cos(el), 1e-3), el + radius_rad * np.sin(a))
                for a in angles]
        scored = [(fit.at(a, float(np.clip(e, 1e-3, np.pi / 2 - 1e-3)))["cost"], a, e) for a, e in ring]
        best_cost, best_az, best_el = min(scored)
        if best_cost >= cost:
            break
        sun, cost = refine_direction(fit, best_az, best_el)
    return sun, cost

"""Two filters over one state, a box moving at constant velocity: (cx, cy, w, h, vx, vy) in px
and px/s. ``KalmanBox`` is linear (measurements: a blob's box, or a contour fit's centre);
``CondensationBox`` is Isard and Blake's particle filter, its particles weighted by paper 06's
contour likelihood (and by the blob's box when one is matched).

Process noise: a white acceleration of ``ACCEL`` box sizes per s^2 (people turn and stop, cars
brake: about their own length per second squared at most) and sizes that drift ``SIZE_DRIFT``
of themselves per sqrt(s)."""

from __future__ import annotations

import math

import numpy as np

from appliance.estimators.objects.contour import Contour, Likelihood, line_posteriors, sample_lines

ACCEL = 1.0  # box sizes / s^2
SIZE_DRIFT = 0.2  # share of the size / sqrt(s)
F_FIELDS = 6


def _transition(dt: float) -> np.ndarray:
    f = np.eye(F_FIELDS)
    f[0, 4] = f[1, 5] = dt
    return f


def _process(size: float, dt: float) -> np.ndarray:
    a = ACCEL * size
    q = np.zeros((F_FIELDS, F_FIELDS))
    for p, v in ((0, 4), (1, 5)):
        q[p, p] = a * a * dt ** 4 / 4
        q[p, v] = q[v, p] = a * a * dt ** 3 / 2
        q[v, v] = a * a * dt ** 2
    q[2, 2] = q[3, 3] = (SIZE_DRIFT * size) ** 2 * dt
    return q


class _BoxState:
    """The state ``x`` both filters keep: box (cx, cy, w, h; px) then velocity (px/s)."""

    x: np.ndarray

    @property
    def box(self) -> np.ndarray:
        return self.x[:4].copy()

    @property
    def velocity(self) -> np.ndarray:
        return self.x[4:6].copy()


class KalmanBox(_BoxState):
    """A Kalman filter on the box state."""

    def __init__(self, box: np.ndarray) -> None:
        self.x = np.array([*box, 0.0, 0.0], float)
        size = max(box[2], box[3])
        self.p = np.diag([4.0, 4.0, 4.0, 4.0, (2 * size) ** 2, (2 * size) ** 2])

    def predict(self, dt: float) -> np.ndarray:
        f = _transition(dt)
        self.x = f @ self.x
        self.x[2:4] = np.maximum(self.x[2:4], 2.0)
        self.p = f @ self.p @ f.T + _process(max(self.x[2], self.x[3]), dt)
        return self.box

    def update_box(self, box: np.ndarray, sigma_px: np.ndarray) -> None:
        """Measurement of the whole box (cx, cy, w, h) with standard errors ``sigma_px``."""
        self._update(np.eye(F_FIELDS)[:4], np.asarray(box, float), np.asarray(sigma_px, float))

    def update_centre(self, centre: np.ndarray, sigma_px: float) -> None:
        """Measurement of the centre only (a contour fit inside a merged blob)."""
        self._update(np.eye(F_FIELDS)[:2], np.asarray(centre, float), np.full(2, sigma_px))

    def _update(self, h: np.ndarray, z: np.ndarray, sigma: np.ndarray) -> None:
        s = h @ self.p @ h.T + np.diag(sigma ** 2)
        gain = self.p @ h.T @ np.linalg.inv(s)
        self.x = self.x + gain @ (z - h @ self.x)
        self.p = (np.eye(F_FIELDS) - gain @ h) @ self.p


class CondensationBox(_BoxState):
    """Condensation: ``particles`` box states, predicted with the Kalman's motion model and
    noise, weighted by the contour's likelihood ratio (tempered so that the effective number of
    particles stays about half of them: the lines are not independent) and the blob's box."""

    def __init__(self, box: np.ndarray, particles: int, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        size = max(box[2], box[3])
        base = np.array([*box, 0.0, 0.0], float)
        spread = np.array([1.0, 1.0, 1.0, 1.0, size, size])
        self.states = base + self.rng.normal(0, 1, (particles, F_FIELDS)) * spread
        self.states[:, 2:4] = np.maximum(self.states[:, 2:4], 2.0)
        self.x = base

    def predict(self, dt: float) -> np.ndarray:
        f = _transition(dt)
        size = max(self.x[2], self.x[3])
        chol = np.linalg.cholesky(_process(size, dt) + 1e-6 * np.eye(F_FIELDS))
        self.states = self.states @ f.T + self.rng.normal(0, 1, self.states.shape) @ chol.T
        self.states[:, 2:4] = np.maximum(self.states[:, 2:4], 2.0)
        self.x = self.states.mean(axis=0)
        return self.box

    def update(self, grey: np.ndarray, contour: Contour | None, sigma: float, model: Likelihood,
               box: np.ndarray | None, sigma_px: np.ndarray | None) -> None:
        """Weight, estimate (weighted mean) and resample (systematic)."""
        log_w = np.zeros(len(self.states))
        if contour is not None:
            log_w += _temper(self._scores(grey, contour, sigma, model))
        if box is not None and sigma_px is not None:
            log_w += -0.5 * np.sum(((self.states[:, :4] - box) / sigma_px) ** 2, axis=1)
        w = np.exp(log_w - log_w.max())
        w /= w.sum()
        self.x = w @ self.states
        positions = (self.rng.random() + np.arange(len(w))) / len(w)
        self.states = self.states[np.minimum(np.searchsorted(np.cumsum(w), positions), len(w) - 1)]

    def _scores(self, grey: np.ndarray, contour: Contour, sigma: float, model: Likelihood) -> np.ndarray:
        n = len(contour.points)
        boxes = self.states[:, :4]
        pts = contour.points[None] * boxes[:, None, 2:4] + boxes[:, None, 0:2]
        nrm = contour.normals[None] / np.maximum(boxes[:, None, 2:4], 1.0)
        nrm /= np.maximum(np.linalg.norm(nrm, axis=2, keepdims=True), 1e-9)
        reach = max(2, math.ceil(2 * sigma))
        lines = sample_lines(grey, pts.reshape(-1, 2), nrm.reshape(-1, 2), reach)
        at_contour, _ = line_posteriors(lines, sigma, model)
        return at_contour.reshape(len(boxes), n).sum(axis=1)


def _temper(scores: np.ndarray) -> np.ndarray:
    """``beta * scores`` with beta in (0, 1] chosen by bisection so the effective sample size
    is about half the particles."""
    spread = scores - scores.max()
    target = 0.5 * len(scores)
    lo, hi = 0.0, 1.0
    for _ in range(12):
        beta = 0.5 * (lo + hi)
        w = np.exp(beta * spread)
        if w.sum() ** 2 / np.sum(w * w) < target:
            hi = beta
        else:
            lo = beta
    return lo * spread

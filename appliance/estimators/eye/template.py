"""Deformable template (paper 05, section 3): ellipse P and the equal-area ring B out to sqrt(2)
times the axes; cost ``mean(P) - mean(B) + K (1 - p(x))`` with a Gaussian shape prior p.

Region means are averages of the image's bicubic spline (scipy ``RectBivariateSpline``) at fixed
equal-area sample points of the unit disc and unit ring mapped through the ellipse, so the cost is
smooth in the five parameters and its gradient is exact; it is minimised by L-BFGS-B.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import RectBivariateSpline
from scipy.optimize import minimize

from appliance.estimators.eye.ellipse import Ellipse

MIN_AXIS_PX = 1.0
GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


@functools.lru_cache(maxsize=32)
def disc_samples(n: int, inner: float = 0.0, outer: float = 1.0) -> np.ndarray:
    """``n`` equal-area (Vogel spiral) points of the ring inner <= r <= outer; shape (n, 2)."""
    i = np.arange(n) + 0.5
    r = np.sqrt(inner**2 + (outer**2 - inner**2) * i / n)
    phi = i * GOLDEN_ANGLE
    return np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1)


@dataclass(frozen=True, slots=True)
class ShapePrior:
    """Gaussian over the semi-axes (a, b) in px, symmetric in a <-> b; ``gain`` is K relative to
    the template's starting contrast."""

    mean: np.ndarray  # (2,)
    cov: np.ndarray  # (2, 2)
    gain: float = 0.5

    @classmethod
    def around(cls, a: float, b: float, size_sd: float = 0.4, shape_sd: float = 0.15,
               gain: float = 0.5, round_mean: bool = True) -> ShapePrior:
        """A prior centred on a start shape, used when no training sequence is given: a round
        pupil of the start's size (or the start's own axes), size free within ``size_sd`` and
        elongation within ``shape_sd`` (both relative to the size). It stops runaway growth,
        collapse and stretching."""
        r = math.sqrt(max(a * b, 1.0))
        vs, vd = (size_sd * r) ** 2, (shape_sd * r) ** 2  # of (a + b) / 2 and (a - b) / 2
        mean = np.array([r, r]) if round_mean else np.array([a, b])
        return cls(mean, np.array([[vs + vd, vs - vd], [vs - vd, vs + vd]]), gain)

    @classmethod
    def learn(cls, axes: np.ndarray, gain: float = 0.5, min_sd: float = 0.5) -> ShapePrior:
        """Fit to semi-axes (n, 2) from a training sequence; both orders count (a <-> b)."""
        axes = np.asarray(axes, float).reshape(-1, 2)
        both = np.vstack([axes, axes[:, ::-1]])
        cov = np.cov(both.T) + np.eye(2) * min_sd**2
        return cls(both.mean(axis=0), cov, gain)

    def penalty(self, a: float, b: float) -> tuple[float, np.ndarray]:
        """``1 - p`` (unnormalised Gaussian) and its gradient over (a, b)."""
        d = np.array([a, b]) - self.mean
        inv = np.linalg.inv(self.cov)
        q = float(d @ inv @ d)
        p = math.exp(-0.5 * q)
        return 1.0 - p, p * (inv @ d)

    def scaled(self, s: float) -> ShapePrior:
        """The same prior for an image resized by ``s``."""
        return ShapePrior(self.mean * s, self.cov * s * s, self.gain)

    def to_dict(self) -> dict:
        return {"mean": self.mean.tolist(), "cov": self.cov.tolist(), "gain": self.gain}

    @classmethod
    def from_dict(cls, raw: dict) -> ShapePrior:
        return cls(np.asarray(raw["mean"], float), np.asarray(raw["cov"], float), float(raw["gain"]))


class Template:
    """The template cost over one image (its bicubic spline), ``n`` sample points per region."""

    def __init__(self, image: np.ndarray, n: int = 600) -> None:
        h, w = image.shape
        self.shape = (h, w)
        self.spline = RectBivariateSpline(np.arange(h), np.arange(w), image.astype(float), kx=3, ky=3)
        self.set_samples(n)

    def set_samples(self, n: int) -> None:
        """Use ``n`` points per region (fixed during one minimisation so the cost stays smooth)."""
        self.inner = disc_samples(int(n), 0.0, 1.0)
        self.outer = disc_samples(int(n), 1.0, math.sqrt(2.0))

    def _points(self, x: np.ndarray, unit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image coordinates (px, py), clipped to the image, of the unit points mapped through x."""
        cx, cy, a, b, th = x
        c, s = math.cos(th), math.sin(th)
        u, v = unit[:, 0], unit[:, 1]
        h, w = self.shape
        px = np.clip(cx + c * a * u - s * b * v, 0, w - 1)
        py = np.clip(cy + s * a * u + c * b * v, 0, h - 1)
        return px, py

    def region_mean(self, x: np.ndarray, unit: np.ndarray) -> tuple[float, np.ndarray]:
        """Mean of the interpolated image over the region and its gradient over the 5 parameters
        (the chain rule through d(px, py)/d(cx, cy, a, b, theta), written out per parameter)."""
        px, py = self._points(x, unit)
        values = self.spline.ev(py, px)
        gy = self.spline.ev(py, px, dx=1)
        gx = self.spline.ev(py, px, dx=0, dy=1)
        _, _, a, b, th = x
        c, s = math.cos(th), math.sin(th)
        u, v = unit[:, 0], unit[:, 1]
        along = c * gx + s * gy  # image gradient along and across the ellipse's axis
        across = c * gy - s * gx
        grad = np.array([gx.mean(), gy.mean(), (u * along).mean(), (v * across).mean(),
                         (a * u * across - b * v * along).mean()])
        return float(values.mean()), grad

    def region_value(self, x: np.ndarray, unit: np.ndarray) -> float:
        """Mean of the interpolated image over the region (no gradient: one spline evaluation)."""
        px, py = self._points(x, unit)
        return float(self.spline.ev(py, px).mean())

    def contrast(self, x: np.ndarray) -> tuple[float, float]:
        """(mean(P), mean(B)) in grey levels."""
        return self.region_value(x, self.inner), self.region_value(x, self.outer)

    def cost(self, x: np.ndarray, prior: ShapePrior | None = None,
             gain_dn: float = 0.0) -> tuple[float, np.ndarray]:
        """Equation (4): mean(P) - mean(B) + K (1 - p(x)); ``gain_dn`` is K in grey levels."""
        mp, gp = self.region_mean(x, self.inner)
        mb, gb = self.region_mean(x, self.outer)
        value, grad = mp - mb, gp - gb
        if prior is not None and gain_dn > 0:
            pen, pgrad = prior.penalty(x[2], x[3])
            value += gain_dn * pen
            grad = grad.copy()
            grad[2:4] += gain_dn * pgrad
        return value, grad


@dataclass(frozen=True, slots=True)
class Fit:
    ellipse: Ellipse
    cost: float  # mean(P) - mean(B) at the optimum (grey levels; negative = dark pupil)
    iterations: int


def fit_template(template: Template, start: Ellipse, prior: ShapePrior | None = None,
                 n: int | None = None, max_iter: int = 60) -> Fit:
    """Deform the template from ``start`` by BFGS (quasi-Newton, exact gradient)."""
    template.set_samples(n or int(np.clip(start.area, 150, 600)))
    x0 = start.vector()
    x0[2:4] = np.maximum(x0[2:4], 1.5)
    gain_dn = 0.0
    if prior is not None:
        mp, mb = template.contrast(x0)
        gain_dn = prior.gain * max(abs(mp - mb), 5.0)
    result = minimize(_bounded_cost, x0, args=(template, prior, gain_dn), jac=True, method="BFGS",
                      options={"maxiter": max_iter, "gtol": 1e-3})
    x = result.x
    mp, mb = template.contrast(x)
    return Fit(Ellipse.from_vector(x), mp - mb, int(result.nit))


def _bounded_cost(x: np.ndarray, template: Template, prior: ShapePrior | None,
                  gain_dn: float) -> tuple[float, np.ndarray]:
    """The template cost plus a steep wall keeping both semi-axes above MIN_AXIS_PX."""
    value, grad = template.cost(x, prior, gain_dn)
    short = MIN_AXIS_PX - x[2:4]
    if (short > 0).any():
        grad = grad.copy()
        value += 10.0 * float(np.sum(np.maximum(short, 0) ** 2))
        grad[2:4] -= 20.0 * np.maximum(short, 0)
    return value, grad


def fit_image(image: np.ndarray, start: Ellipse, prior: ShapePrior | None = None) -> Fit:
    """``fit_template`` on a fresh template of ``image`` (grey, any numeric type)."""
    return fit_template(Template(image), start, prior)

"""The pupil ellipse ``(cx, cy, a, b, theta)``: centre (px), semi-axes (px), orientation (rad).

Internally the template works with semi-axes; files and outputs use full axis lengths and
degrees, origin top-left, x right, y down (OpenCV's convention).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class Ellipse:
    cx: float
    cy: float
    a: float  # semi-axis along theta (px)
    b: float  # semi-axis across theta (px)
    theta: float  # rad, from +x towards +y

    def vector(self) -> np.ndarray:
        return np.array([self.cx, self.cy, self.a, self.b, self.theta], dtype=float)

    @classmethod
    def from_vector(cls, v: np.ndarray) -> Ellipse:
        return cls(float(v[0]), float(v[1]), abs(float(v[2])), abs(float(v[3])), float(v[4]))

    @classmethod
    def from_cv(cls, box: tuple[tuple[float, float], tuple[float, float], float]) -> Ellipse:
        """From ``cv2.fitEllipse``'s ((cx, cy), (full width, full height), angle deg)."""
        (cx, cy), (w, h), angle = box
        return cls(float(cx), float(cy), float(w) / 2, float(h) / 2, math.radians(float(angle)))

    def canonical(self) -> Ellipse:
        """Major axis first, angle in [0, 180) degrees."""
        a, b, theta = self.a, self.b, self.theta
        if b > a:
            a, b, theta = b, a, theta + math.pi / 2
        return Ellipse(self.cx, self.cy, a, b, theta % math.pi)

    @property
    def axes_full(self) -> tuple[float, float]:
        e = self.canonical()
        return 2 * e.a, 2 * e.b

    @property
    def angle_deg(self) -> float:
        return math.degrees(self.canonical().theta)

    @property
    def area(self) -> float:
        return math.pi * self.a * self.b

    @property
    def radius(self) -> float:
        """Geometric-mean semi-axis (px)."""
        return math.sqrt(max(self.a * self.b, 0.0))

    def shifted(self, dx: float, dy: float) -> Ellipse:
        return Ellipse(self.cx + dx, self.cy + dy, self.a, self.b, self.theta)

    def scaled(self, s: float) -> Ellipse:
        """The same ellipse in an image resized by ``s`` (pixel centres kept consistent)."""
        return Ellipse((self.cx + 0.5) * s - 0.5, (self.cy + 0.5) * s - 0.5, self.a * s, self.b * s,
                       self.theta)

    def points(self, n: int = 64) -> np.ndarray:
        """``n`` contour points, shape (n, 2) as x, y."""
        t = np.linspace(0, 2 * np.pi, n, endpoint=False)
        c, s = math.cos(self.theta), math.sin(self.theta)
        x = self.a * np.cos(t)
        y = self.b * np.sin(t)
        return np.stack([self.cx + c * x - s * y, self.cy + s * x + c * y], axis=1)


def centre_error(e: Ellipse, cx: float, cy: float) -> float:
    return math.hypot(e.cx - cx, e.cy - cy)

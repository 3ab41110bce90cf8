"""A kiosk camera (``sim://kiosk``): visitors, one at a time, step in front of it, stay a while
and leave. Each visitor is a synthetic face drawn from a few shapes (head oval, hair, brows,
eyes, nose, mouth, sometimes glasses) whose sizes, spacings and grey levels are that identity's
own (drawn from its number, the same in every run and at every seed); no photograph is used.
A visit varies as a real one does: the face drifts and sways in scale, the light gain changes,
the expression (mouth, brows) moves, the camera adds noise.

The visitors cycle through identities 0 .. ``identities`` - 1; the truth per frame gives the
identity (-1 between visits) and the face's box. ``face_frame(identity, rng)`` draws one
identity alone on a frame (for enrolment crops in tests).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from drivers.samples import Intrinsics
from simulator.scenario import Scenario


@dataclass(frozen=True, slots=True)
class Identity:
    """One synthetic person's shape and grey levels (sizes as fractions of the face height)."""

    width: float
    skin: float
    hair: float
    hairline: float
    eye_gap: float
    eye_size: float
    eye_y: float
    brow_gap: float
    brow_thick: float
    nose_len: float
    mouth_w: float
    mouth_y: float
    glasses: bool

    @classmethod
    def of(cls, number: int) -> Identity:
        r = np.random.default_rng(7919 + 104729 * number)
        return cls(width=r.uniform(0.68, 0.86), skin=r.uniform(150, 215), hair=r.uniform(15, 90),
                   hairline=r.uniform(0.10, 0.24), eye_gap=r.uniform(0.15, 0.21),
                   eye_size=r.uniform(0.045, 0.07), eye_y=r.uniform(-0.13, -0.06),
                   brow_gap=r.uniform(0.06, 0.10), brow_thick=r.uniform(0.015, 0.04),
                   nose_len=r.uniform(0.10, 0.18), mouth_w=r.uniform(0.09, 0.16),
                   mouth_y=r.uniform(0.24, 0.32), glasses=bool(r.random() < 0.3))


def draw_face(image: np.ndarray, who: Identity, cx: float, cy: float, height: float,
              smile: float = 0.0, brow_lift: float = 0.0) -> tuple[int, int, int, int]:
    """Draw ``who`` centred at (cx, cy) with face height ``height`` px onto a float image;
    returns the face box (x, y, w, h), forehead to chin."""
    h = height
    half_w, half_h = who.width * h / 2, h / 2

    def p(x: float, y: float) -> tuple[int, int]:
        return round(cx + x * h), round(cy + y * h)

    def size(v: float) -> int:
        return max(1, round(v * h))

    cv2.ellipse(image, p(0, -0.05), (int(half_w * 1.08), int(half_h * 1.02)), 0, 180, 360, who.hair, -1)
    cv2.ellipse(image, p(0, 0), (int(half_w), int(half_h)), 0, 0, 360, who.skin, -1)
    cv2.ellipse(image, p(0, -0.5 + who.hairline / 2), (int(half_w * 0.95), size(who.hairline)), 0, 180, 360,
                who.hair, -1)
    for side in (-1, 1):
        ex, ey = side * who.eye_gap, who.eye_y
        cv2.ellipse(image, p(ex, ey), (size(who.eye_size * 1.4), size(who.eye_size * 0.8)), 0, 0, 360,
                    who.skin + 45, -1)
        cv2.circle(image, p(ex, ey), size(who.eye_size * 0.6), who.skin * 0.25, -1)
        brow_y = ey - who.brow_gap - brow_lift
        cv2.line(image, p(ex - side * 0.06, brow_y + 0.01), p(ex + side * 0.07, brow_y), who.hair,
                 size(who.brow_thick))
        if who.glasses:
            cv2.circle(image, p(ex, ey), size(who.eye_size * 2.0), 30.0, max(1, size(0.012)))
    cv2.line(image, p(0, who.eye_y + 0.04), p(0.015, who.eye_y + 0.04 + who.nose_len), who.skin * 0.75,
             size(0.025))
    cv2.ellipse(image, p(0, who.mouth_y), (size(who.mouth_w / 2), size(0.015 + 0.03 * smile)), 0, 0, 360,
                who.skin * 0.45, -1)
    x0, y0 = p(-who.width / 2, -0.5)
    return x0, y0, round(who.width * h), round(h)


def face_frame(identity: int, rng: np.random.Generator, width: int = 320, height: int = 240,
               face_px: float = 160.0) -> np.ndarray:
    """One identity alone on a grey frame with a visit's variation (pose, gain, noise)."""
    image = np.full((height, width), rng.uniform(60, 110), np.float32)
    draw_face(image, Identity.of(identity), width / 2 + rng.uniform(-8, 8), height / 2 + rng.uniform(-6, 6),
              face_px * rng.uniform(0.92, 1.08), smile=rng.uniform(0, 1), brow_lift=rng.uniform(0, 0.02))
    return _camera(image, rng.uniform(0.8, 1.2), rng, 2.0)


def _camera(image: np.ndarray, gain: float, rng: np.random.Generator, noise_dn: float) -> np.ndarray:
    image = cv2.GaussianBlur(image, (0, 0), 1.0) * gain
    image += rng.normal(0.0, noise_dn, image.shape).astype(np.float32)
    return np.clip(image, 0, 255).astype(np.uint8)


class KioskScene:
    """Renderer for the ``kiosk`` scene; grey uint8 frames of the device's width x height."""

    def __init__(self, scenario: Scenario, seed: int, **overrides: Any) -> None:
        device = {**scenario.device, **overrides}
        params = dict(scenario.scene_params)
        self.fps = float(device.get("fps", 15.0))
        self.width, self.height = int(device.get("width", 640)), int(device.get("height", 480))
        self.intrinsics = Intrinsics(float(device.get("fx", 600.0)), float(device.get("fy", 600.0)),
                                     self.width / 2, self.height / 2, self.width, self.height)
        self.identities = int(params.get("identities", 4))
        self.visit_s = float(params.get("visit_s", 6.0))
        self.gap_s = float(params.get("gap_s", 2.0))
        self.face_px = float(params.get("face_px", 220.0))
        self.noise_dn = float(params.get("noise_dn", 2.0))
        self.seed = seed
        self.background = float(params.get("background_dn", 85.0))

    def _visit(self, t: float) -> tuple[int, float]:
        """(visit number, time into it) at scene time ``t``."""
        period = self.visit_s + self.gap_s
        return int(t // period), t % period

    def _pose(self, visit: int, into: float) -> tuple[float, float, float, float]:
        """Face centre x, y (px), height (px) and smile at ``into`` s of a visit."""
        r = np.random.default_rng((self.seed, visit))
        x0, y0 = r.uniform(-0.15, 0.15) * self.width, r.uniform(-0.08, 0.08) * self.height
        sway = np.sin(2 * np.pi * into / self.visit_s)
        cx = self.width / 2 + x0 + 20.0 * sway
        cy = self.height / 2 + y0 + 8.0 * np.sin(4 * np.pi * into / self.visit_s)
        return cx, cy, self.face_px * r.uniform(0.85, 1.15) * (1 + 0.05 * sway), 0.5 + 0.5 * sway

    def truth(self, t: float) -> dict[str, Any]:
        visit, into = self._visit(t)
        if into >= self.visit_s:
            return {"identity": -1, "box": None}
        cx, cy, height, _ = self._pose(visit, into)
        who = Identity.of(visit % self.identities)
        w = who.width * height
        return {"identity": visit % self.identities,
                "box": (int(cx - w / 2), int(cy - height / 2), int(w), int(height))}

    def render(self, t: float, index: int) -> np.ndarray:
        image = np.full((self.height, self.width), self.background, np.float32)
        visit, into = self._visit(t)
        rng = np.random.default_rng((self.seed, index))
        if into < self.visit_s:
            cx, cy, height, smile = self._pose(visit, into)
            draw_face(image, Identity.of(visit % self.identities), cx, cy, height, smile=smile)
        gain = 1.0 + 0.1 * np.sin(2 * np.pi * t / 17.0)
        return _camera(image, gain, rng, self.noise_dn)

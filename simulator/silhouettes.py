"""Simulated object silhouettes as background subtraction gives them: person, vehicle, cyclist
and other (dogs, bags and boxes, poles, bushes), drawn at random pose, view, articulation and
size, then spoilt the way real masks are: low resolution, ragged edges, a leftover strip of cast
shadow at the base, holes where the object matches the background, a part cut off by an
occluder or the frame edge. Written as binary PNGs ``OUT/<class>/<n>.png`` (0 / 255), the
layout ``fieldsense shapes classify --train`` and ``shapes train`` read.

    fieldsense simulate silhouettes --per-class 30 --seed 0 --out sim-silhouettes
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

CLASSES = ("person", "vehicle", "cyclist", "other")
CANVAS = 400  # px: drawing canvas, the object about 200-300 px before it is scaled down


def _at(x: float, y: float) -> np.ndarray:
    """An offset (px) as an array."""
    return np.array([x, y], dtype=float)


def _line(img: np.ndarray, a: np.ndarray, b: np.ndarray, width: float) -> None:
    cv2.line(img, tuple(int(v) for v in a), tuple(int(v) for v in b), 255, max(int(width), 1), cv2.LINE_AA)


def _limb(
    img: np.ndarray,
    start: np.ndarray,
    angles: tuple[float, float],
    lengths: tuple[float, float],
    width: float,
) -> np.ndarray:
    """Two segments from ``start`` at angles from straight down (rad); returns the end point."""
    knee = start + lengths[0] * np.array([np.sin(angles[0]), np.cos(angles[0])])
    end = knee + lengths[1] * np.array([np.sin(angles[1]), np.cos(angles[1])])
    _line(img, start, knee, width)
    _line(img, knee, end, width * 0.85)
    return end


def person(rng: np.random.Generator) -> np.ndarray:
    img = np.zeros((CANVAS, CANVAS), np.uint8)
    height = rng.uniform(230, 290)
    top = np.array([CANVAS / 2, (CANVAS - height) / 2])
    head = height * 0.065
    width = height * rng.uniform(0.11, 0.15)
    side = rng.random() < 0.6
    phase = rng.uniform(0, 2 * np.pi)
    swing = rng.uniform(0.15, 0.45) if side else rng.uniform(0.0, 0.08)
    neck = top + _at(0, 2 * head)
    hip = neck + _at(rng.uniform(-3, 3), height * 0.34)
    cv2.circle(img, tuple(int(v) for v in top + _at(0, head)), int(head), 255, -1, cv2.LINE_AA)
    torso_w = width * (0.7 if side else 1.0)
    cv2.fillConvexPoly(
        img,
        np.array(
            [
                neck - _at(torso_w / 2, 0),
                neck + _at(torso_w / 2, 0),
                hip + _at(torso_w / 2.2, 0),
                hip - _at(torso_w / 2.2, 0),
            ],
            np.int32,
        ),
        255,
    )
    leg = height * 0.24
    for sign in (1, -1):
        a = sign * swing * np.sin(phase)
        spread = 0.0 if side else sign * rng.uniform(0.03, 0.12)
        _limb(
            img,
            hip + _at(sign * (0 if side else torso_w / 4), 0),
            (a + spread, a + spread - max(0.0, -a) * 0.8),
            (leg, leg),
            width * 0.45,
        )
        arm_a = -a * 0.8 if side else sign * rng.uniform(0.08, 0.25)
        _limb(
            img,
            neck + _at(sign * (0 if side else torso_w / 2), head * 0.4),
            (arm_a, arm_a + 0.2 * sign),
            (height * 0.17, height * 0.16),
            width * 0.3,
        )
    if rng.random() < 0.25:  # a bag or backpack
        centre = hip + _at(rng.choice([-1, 1]) * torso_w * 0.7, -height * rng.uniform(0.0, 0.2))
        cv2.ellipse(
            img, tuple(int(v) for v in centre), (int(width * 0.5), int(width * 0.7)), 0, 0, 360, 255, -1
        )
    return img


def vehicle(rng: np.random.Generator) -> np.ndarray:
    img = np.zeros((CANVAS, CANVAS), np.uint8)
    kind = rng.choice(["car", "van", "truck"], p=[0.6, 0.25, 0.15])
    view = rng.choice(["side", "end", "oblique"], p=[0.5, 0.25, 0.25])
    length = {"car": 300, "van": 300, "truck": 340}[kind] * rng.uniform(0.9, 1.05)
    body_h = {"car": 0.22, "van": 0.38, "truck": 0.45}[kind] * length
    if view == "end":
        length = rng.uniform(0.55, 0.7) * length
    elif view == "oblique":
        length *= rng.uniform(0.75, 0.9)
    base = CANVAS / 2 + body_h / 2
    left, right = CANVAS / 2 - length / 2, CANVAS / 2 + length / 2
    wheel = length * (0.07 if view != "end" else 0.09)
    sill = base - wheel * 0.6
    cv2.rectangle(img, (int(left), int(sill - body_h * 0.55)), (int(right), int(sill)), 255, -1)
    if kind == "car":
        roof_l = left + length * rng.uniform(0.2, 0.3) if view != "end" else left + length * 0.12
        roof_r = right - length * rng.uniform(0.2, 0.35) if view != "end" else right - length * 0.12
        roof = sill - body_h * rng.uniform(1.0, 1.15)
        cv2.fillConvexPoly(
            img,
            np.array(
                [
                    [left + length * 0.08, sill - body_h * 0.5],
                    [roof_l, roof],
                    [roof_r, roof],
                    [right - length * 0.04, sill - body_h * 0.5],
                ],
                np.int32,
            ),
            255,
        )
    elif kind == "van":
        cv2.rectangle(img, (int(left + length * 0.03), int(sill - body_h)), (int(right), int(sill)), 255, -1)
    else:
        cab = left + length * 0.25
        cv2.rectangle(img, (int(left), int(sill - body_h * 0.8)), (int(cab), int(sill)), 255, -1)
        cv2.rectangle(img, (int(cab + 6), int(sill - body_h * 1.1)), (int(right), int(sill)), 255, -1)
    if view == "end":
        for x in (left + wheel, right - wheel):
            cv2.rectangle(img, (int(x - wheel * 0.6), int(sill)), (int(x + wheel * 0.6), int(base)), 255, -1)
    else:
        for x in (left + length * 0.17, right - length * 0.17):
            cv2.circle(img, (int(x), int(sill)), int(wheel), 255, -1, cv2.LINE_AA)
    return img


def cyclist(rng: np.random.Generator) -> np.ndarray:
    img = np.zeros((CANVAS, CANVAS), np.uint8)
    wheel = rng.uniform(45, 58)
    base = np.array([CANVAS / 2, CANVAS * 0.72])
    gap = wheel * rng.uniform(2.1, 2.4)
    rear, front = base - _at(gap / 2, 0), base + _at(gap / 2, 0)
    ring = rng.uniform(5, 12)  # spokes and tyre as segmented: a thick ring, sometimes filled
    for centre in (rear, front):
        thickness = -1 if rng.random() < 0.3 else int(ring)
        cv2.circle(img, tuple(int(v) for v in centre), int(wheel), 255, thickness, cv2.LINE_AA)
    crank = base + _at(-gap * 0.08, wheel * 0.1)
    seat = rear + _at(gap * 0.3, -wheel * 1.5)
    bars = front + _at(-gap * 0.08, -wheel * 1.55)
    for a, b in ((rear, crank), (crank, seat), (seat, rear), (crank, bars), (bars, front), (seat, bars)):
        _line(img, a, b, 7)
    lean = rng.uniform(0.5, 1.0)  # torso angle from upright (rad)
    torso = rng.uniform(95, 115)
    shoulder = seat + torso * np.array([np.sin(lean), -np.cos(lean)])
    _line(img, seat, shoulder, 34)
    cv2.circle(img, tuple(int(v) for v in shoulder + _at(14, -26)), 17, 255, -1, cv2.LINE_AA)
    _line(img, shoulder, bars, 14)
    phase = rng.uniform(0, 2 * np.pi)
    for sign in (1, -1):
        pedal = crank + 22 * np.array([np.cos(phase + sign * np.pi / 2), np.sin(phase + sign * np.pi / 2)])
        knee = (seat + pedal) / 2 + _at(30, -25)
        _line(img, seat, knee, 22)
        _line(img, knee, pedal, 17)
    return img


def _blob(
    rng: np.random.Generator, img: np.ndarray, centre: np.ndarray, radius: float, wobble: float
) -> None:
    angles = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    r = radius * (1 + wobble * np.convolve(rng.normal(0, 1, 40), np.ones(5) / 5, mode="same"))
    points = centre + np.stack([r * np.cos(angles), r * np.sin(angles)], axis=1)
    cv2.fillPoly(img, [points.astype(np.int32)], 255)


def other(rng: np.random.Generator) -> np.ndarray:
    img = np.zeros((CANVAS, CANVAS), np.uint8)
    kind = rng.choice(["dog", "box", "pole", "bush"])
    c = np.array([CANVAS / 2, CANVAS / 2])
    if kind == "dog":
        body = rng.uniform(90, 130)
        cv2.ellipse(img, tuple(int(v) for v in c), (int(body), int(body * 0.35)), 0, 0, 360, 255, -1)
        for x in (-0.75, -0.55, 0.55, 0.75):
            _line(img, c + _at(x * body, 0), c + _at(x * body + rng.uniform(-15, 15), body * 0.9), 14)
        cv2.circle(img, tuple(int(v) for v in c + _at(body * 1.05, -body * 0.45)), int(body * 0.25), 255, -1)
        _line(img, c + _at(-body, -body * 0.1), c + _at(-body * 1.4, -body * rng.uniform(0.0, 0.6)), 8)
    elif kind == "box":
        w, h = rng.uniform(80, 220), rng.uniform(60, 180)
        cv2.rectangle(
            img, (int(c[0] - w / 2), int(c[1] - h / 2)), (int(c[0] + w / 2), int(c[1] + h / 2)), 255, -1
        )
        if rng.random() < 0.5:  # a handle, a lid
            cv2.rectangle(
                img,
                (int(c[0] - w / 6), int(c[1] - h / 2 - 20)),
                (int(c[0] + w / 6), int(c[1] - h / 2)),
                255,
                -1,
            )
    elif kind == "pole":
        h = rng.uniform(250, 320)
        _line(img, c - _at(0, h / 2), c + _at(0, h / 2), rng.uniform(10, 18))
        if rng.random() < 0.6:  # a sign
            cv2.rectangle(
                img, (int(c[0] - 40), int(c[1] - h / 2)), (int(c[0] + 40), int(c[1] - h / 2 + 60)), 255, -1
            )
    else:
        for _ in range(rng.integers(1, 4)):
            _blob(rng, img, c + rng.normal(0, 30, 2), rng.uniform(50, 100), 0.5)
    return img


DRAW: dict[str, Callable[[np.random.Generator], np.ndarray]] = {
    "person": person,
    "vehicle": vehicle,
    "cyclist": cyclist,
    "other": other,
}


def spoil(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The drawn mask as a background-subtraction blob: turned, mirrored, shadow strip, holes,
    a part cut off, scaled to 24-110 px tall, ragged edges."""
    img = mask.copy()
    ys, xs = np.nonzero(img)
    if rng.random() < 0.35:  # leftover cast shadow along the ground line
        y = ys.max()
        length = (xs.max() - xs.min()) * rng.uniform(0.3, 0.9)
        x0 = xs.mean() + rng.choice([-1, 1]) * length * 0.5
        cv2.ellipse(img, (int(x0), int(y)), (int(length / 2), int(rng.uniform(4, 14))), 0, 0, 360, 255, -1)
    if rng.random() < 0.3:  # holes where the object is the background's colour
        for _ in range(rng.integers(1, 4)):
            k = rng.integers(len(xs))
            cv2.circle(img, (int(xs[k]), int(ys[k])), int(rng.uniform(6, 18)), 0, -1)
    if rng.random() < 0.15:  # an occluder or the frame's edge takes a side
        cut = rng.uniform(0.1, 0.25)
        if rng.random() < 0.5:
            img[:, : int(xs.min() + cut * (xs.max() - xs.min()))] = 0
        else:
            img[int(ys.max() - cut * (ys.max() - ys.min())) :, :] = 0
    turn = cv2.getRotationMatrix2D((CANVAS / 2, CANVAS / 2), rng.uniform(-8, 8), 1.0)
    img = cv2.warpAffine(img, turn, (CANVAS, CANVAS))
    if rng.random() < 0.5:
        img = img[:, ::-1]
    ys, xs = np.nonzero(img > 127)
    crop = img[ys.min() : ys.max() + 1, xs.min() : xs.max() + 1]
    scale = rng.uniform(24, 110) / max(crop.shape)
    size = (max(int(crop.shape[1] * scale), 3), max(int(crop.shape[0] * scale), 3))
    small = cv2.resize(crop, size, interpolation=cv2.INTER_AREA)
    small = cv2.copyMakeBorder(small, 4, 4, 4, 4, cv2.BORDER_CONSTANT, value=0)
    noise = cv2.GaussianBlur(rng.normal(0, 1, small.shape).astype(np.float32), (0, 0), 1.2) * 60
    return ((small.astype(np.float32) + noise) > 127).astype(np.uint8) * 255


def silhouette(label: str, rng: np.random.Generator) -> np.ndarray:
    while True:
        out = spoil(DRAW[label](rng), rng)
        if cv2.connectedComponentsWithStats(out)[2][1:, cv2.CC_STAT_AREA].max(initial=0) >= 30:
            return out


def write_silhouettes(out: Path, per_class: int, seed: int) -> int:
    """``per_class`` silhouettes of every class under ``out``; the number of files written."""
    rng = np.random.default_rng(seed)
    written = 0
    for label in CLASSES:
        (out / label).mkdir(parents=True, exist_ok=True)
        for index in range(per_class):
            cv2.imwrite(str(out / label / f"{index:04d}.png"), silhouette(label, rng))
            written += 1
    return written


def add_simulate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, required=True, help="folder to write OUT/<class>/<n>.png")
    parser.add_argument("--per-class", type=int, default=30, help="silhouettes of each class (default 30)")
    parser.add_argument("--seed", type=int, default=0)


def simulate_main(args: argparse.Namespace) -> int:
    write_silhouettes(args.out, args.per_class, args.seed)
    return 0

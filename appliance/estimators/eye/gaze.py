"""Gaze calibration: a second-order polynomial from pupil centre (image px) to screen or scene
coordinates, fitted by least squares to a few fixation targets; saved and loaded as JSON.

    fieldsense eye calibrate-gaze --track TRACK.csv --targets TARGETS.csv --out GAZE.json

``TARGETS.csv`` has columns ``file,x,y``: the target the subject looked at in that frame.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from appliance.errors import ConfigError


def _design(px: np.ndarray, py: np.ndarray, centre: np.ndarray, scale: float) -> np.ndarray:
    u, v = (px - centre[0]) / scale, (py - centre[1]) / scale
    return np.stack([np.ones_like(u), u, v, u * v, u * u, v * v], axis=1)


@dataclass(frozen=True, slots=True)
class GazeMap:
    """``screen = A @ [1, u, v, uv, u^2, v^2]`` with u, v the normalised pupil centre."""

    coefficients: np.ndarray  # (6, 2)
    centre: np.ndarray  # (2,) pupil px
    scale: float  # pupil px
    rms: float  # fit residual in target units

    @classmethod
    def fit(cls, pupil: np.ndarray, target: np.ndarray) -> GazeMap:
        pupil, target = np.asarray(pupil, float), np.asarray(target, float)
        if len(pupil) < 6:
            raise ConfigError(f"gaze calibration needs at least 6 fixations, got {len(pupil)}")
        centre = pupil.mean(axis=0)
        scale = float(max(pupil.std(axis=0).max(), 1e-6))
        design = _design(pupil[:, 0], pupil[:, 1], centre, scale)
        coefficients, *_ = np.linalg.lstsq(design, target, rcond=None)
        rms = float(np.sqrt(np.mean(np.sum((design @ coefficients - target) ** 2, axis=1))))
        return cls(coefficients, centre, scale, rms)

    def apply(self, px: float, py: float) -> tuple[float, float]:
        x = _design(np.array([px]), np.array([py]), self.centre, self.scale) @ self.coefficients
        return float(x[0, 0]), float(x[0, 1])

    def save(self, path: Path) -> None:
        path.write_text(json.dumps({"model": "poly2", "coefficients": self.coefficients.tolist(),
                                    "centre": self.centre.tolist(), "scale": self.scale,
                                    "rms": self.rms}, indent=1) + "\n", "utf-8")

    @classmethod
    def load(cls, path: Path) -> GazeMap:
        try:
            raw = json.loads(Path(path).read_text("utf-8"))
            if raw.get("model") != "poly2":
                raise ValueError(f"model {raw.get('model')!r} is not poly2")
            return cls(np.asarray(raw["coefficients"], float).reshape(6, 2),
                       np.asarray(raw["centre"], float), float(raw["scale"]), float(raw["rms"]))
        except OSError as exc:
            raise ConfigError(f"gaze calibration {path}: {exc.strerror}") from exc
        except (ValueError, KeyError, TypeError) as exc:
            raise ConfigError(f"gaze calibration {path}: not a gaze calibration file ({exc})") from exc


def add_arguments(sub: argparse._SubParsersAction) -> None:
    cal = sub.add_parser("calibrate-gaze", help="fit pupil centre -> target polynomial, write JSON")
    cal.add_argument("--track", required=True, type=Path, help="CSV from 'eye track'")
    cal.add_argument("--targets", required=True, type=Path, help="CSV file,x,y of fixation targets")
    cal.add_argument("--out", required=True, type=Path)
    cal.set_defaults(eye_main=calibrate_main)


def _read_csv(path: Path, needed: tuple[str, ...]) -> list[dict[str, str]]:
    try:
        with path.open(newline="") as handle:
            reader = csv.DictReader(handle)
            missing = [c for c in needed if c not in (reader.fieldnames or ())]
            if missing:
                raise ConfigError(f"{path}: missing column(s) {', '.join(missing)}")
            return list(reader)
    except OSError as exc:
        raise ConfigError(f"{path}: {exc.strerror}") from exc


def calibrate_main(args: argparse.Namespace) -> int:
    track = {r["file"]: r for r in _read_csv(args.track, ("file", "found", "cx", "cy"))}
    pupils, targets = [], []
    for line, r in enumerate(_read_csv(args.targets, ("file", "x", "y")), start=2):
        seen = track.get(r["file"])
        if seen is None or seen["found"] != "1":
            continue
        try:
            targets.append((float(r["x"]), float(r["y"])))
        except ValueError:
            raise ConfigError(f"{args.targets} line {line}: x, y must be numbers") from None
        pupils.append((float(seen["cx"]), float(seen["cy"])))
    gaze = GazeMap.fit(np.array(pupils).reshape(-1, 2), np.array(targets).reshape(-1, 2))
    gaze.save(args.out)
    print(f"gaze map from {len(pupils)} fixations, rms {gaze.rms:.3g}; wrote {args.out}", file=sys.stderr)
    return 0

"""The arm-tracker recording format both the gesture estimator and the simulator use: one CSV row
per station per time, ``time_s,station,x_cm,y_cm,z_cm`` and optionally the sensor's Euler angles
``azimuth_deg,elevation_deg,roll_deg``; stations 1-4 are the torso, shoulder, elbow and wrist.
Also the names of the paper's eight gestures (the simulated performer makes them; the built-in
model knows them)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

PARTS = ("torso", "shoulder", "elbow", "wrist")  # the tracker stations' body parts, in order
PAPER_GESTURES = ("stop", "point_forward", "point_right", "move_closer", "move_away", "move_right",
                  "move_left", "raise_hand")
REQUIRED = ("time_s", "station", "x_cm", "y_cm", "z_cm")
EULER = ("azimuth_deg", "elevation_deg", "roll_deg")


def write_trial(path: Path, times: np.ndarray, positions: np.ndarray, quaternions: np.ndarray | None) -> None:
    """Write ``positions`` (n, 4, 3) cm of stations 1-4 (PARTS order) at ``times`` (n,) s, with the
    sensors' Euler angles (deg, ZYX) when ``quaternions`` (n, 4, 4) w,x,y,z are given."""
    from scipy.spatial.transform import Rotation  # not at import: the declarations stay light

    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(REQUIRED + (EULER if quaternions is not None else ()))
        for k, t in enumerate(times):
            for part in range(4):
                row = [f"{t:.4f}", part + 1, *(f"{v:.2f}" for v in positions[k, part])]
                if quaternions is not None:
                    w, x, y, z = quaternions[k, part]
                    euler = Rotation.from_quat([x, y, z, w]).as_euler("ZYX", degrees=True)
                    row += [f"{v:.2f}" for v in euler]
                writer.writerow(row)

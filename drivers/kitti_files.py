"""KITTI odometry files: ``calib.txt`` (``P0:``/``P1:`` lines, or two bare lines of 12
numbers) and pose files (one row-major 3x4 camera-to-first-frame pose per line). A neutral format
module: the egomotion estimator reads these files and the stereo simulator writes them."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from appliance.errors import ConfigError


def _numbers(text: str, where: str) -> np.ndarray:
    try:
        values = np.array([float(v) for v in text.split()])
    except ValueError as exc:
        raise ConfigError(f"{where}: not a list of numbers ({exc})") from None
    if values.size != 12 or not np.all(np.isfinite(values)):
        raise ConfigError(f"{where}: expected 12 finite numbers, found {values.size}")
    return values.reshape(3, 4)


def read_calib(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """P0 (left) and P1 (right) 3x4 projection matrices from a KITTI calib file."""
    path = Path(path)
    try:
        lines = path.read_text("utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"calibration {path}: cannot read ({exc})") from exc
    labelled: dict[str, np.ndarray] = {}
    bare: list[np.ndarray] = []
    for number, line in enumerate(lines, 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        where = f"{path}:{number}"
        if ":" in line:
            label, _, rest = line.partition(":")
            label = label.strip()
            if label in ("P0", "P1"):
                labelled[label] = _numbers(rest, where)
            continue  # P2, P3, Tr, ...: not needed
        bare.append(_numbers(line, where))
    if labelled:
        missing = {"P0", "P1"} - set(labelled)
        if missing:
            raise ConfigError(f"calibration {path}: no {' or '.join(sorted(missing))} line")
        return labelled["P0"], labelled["P1"]
    if len(bare) < 2:
        raise ConfigError(f"calibration {path}: expected P0/P1 lines or two lines of 12 numbers, "
                          f"found {len(bare)}")
    return bare[0], bare[1]


def write_calib(path: str | Path, p0: np.ndarray, p1: np.ndarray) -> None:
    """Write a labelled KITTI calib file."""
    text = "".join(f"{name}: {' '.join(f'{v:.12e}' for v in p.reshape(-1))}\n"
                   for name, p in (("P0", p0), ("P1", p1)))
    Path(path).write_text(text, "utf-8")


def read_poses(path: str | Path) -> np.ndarray:
    """Poses (N, 4, 4) from a KITTI pose file."""
    path = Path(path)
    try:
        lines = path.read_text("utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"poses {path}: cannot read ({exc})") from exc
    poses = []
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        pose = np.eye(4)
        pose[:3] = _numbers(line, f"{path}:{number}")
        poses.append(pose)
    if not poses:
        raise ConfigError(f"poses {path}: no poses")
    return np.array(poses)


def format_pose(pose: np.ndarray) -> str:
    return " ".join(f"{v:.9e}" for v in np.asarray(pose)[:3].reshape(-1))


def write_poses(path: str | Path, poses: np.ndarray) -> None:
    """Write poses (N, 4, 4) or (N, 3, 4) as a KITTI pose file."""
    Path(path).write_text("".join(format_pose(p) + "\n" for p in poses), "utf-8")

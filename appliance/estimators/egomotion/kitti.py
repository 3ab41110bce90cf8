"""KITTI odometry files and metrics: ``calib.txt`` (``P0:``/``P1:`` lines, or two bare lines of
12 numbers), pose files (one row-major 3x4 camera-to-first-frame pose per line), and the errors:
end-point drift (% of path length), end rotation error (deg), the absolute and relative pose
errors as ``evo`` defines them (APE without alignment, RPE between consecutive frames; a test
checks both against evo on the same files) and the devkit's segment errors."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from appliance.errors import ConfigError
from appliance.estimators.egomotion import twist

SEGMENT_LENGTHS_M = (100, 200, 300, 400, 500, 600, 700, 800)  # KITTI devkit
SEGMENT_STEP = 10  # devkit: a segment starts every 10th frame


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


@dataclass(frozen=True)
class Evaluation:
    frames: int
    path_length_m: float
    end_error_m: float
    end_drift_pct: float
    end_rotation_deg: float
    segment_translation_pct: float | None  # KITTI t_err averaged over 100-800 m segments
    segment_rotation_deg_per_m: float | None
    segments: int
    ape_rmse_m: float = float("nan")  # RMS of ||t_pred - t_gt|| over frames (evo APE, no alignment)
    rpe_translation_rmse_m: float = float("nan")  # frame-to-frame (evo RPE, delta 1 frame)
    rpe_rotation_rmse_deg: float = float("nan")

    def report(self) -> list[str]:
        lines = [f"frames {self.frames}, path {self.path_length_m:.2f} m",
                 f"end-point error {self.end_error_m:.3f} m = drift {self.end_drift_pct:.3f} % of path",
                 f"end rotation error {self.end_rotation_deg:.3f} deg",
                 f"APE translation RMSE {self.ape_rmse_m:.4f} m (no alignment)",
                 f"RPE per frame: translation RMSE {self.rpe_translation_rmse_m:.4f} m, rotation RMSE "
                 f"{self.rpe_rotation_rmse_deg:.4f} deg"]
        if self.segment_translation_pct is None:
            lines.append(f"KITTI segment errors: path shorter than {SEGMENT_LENGTHS_M[0]} m, none")
        else:
            lines.append(f"KITTI segment errors over {self.segments} segments: translation "
                         f"{self.segment_translation_pct:.3f} %, rotation "
                         f"{self.segment_rotation_deg_per_m:.5f} deg/m")
        return lines


def path_distances(poses: np.ndarray) -> np.ndarray:
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def segment_errors(pred: np.ndarray, gt: np.ndarray) -> list[tuple[float, float]]:
    """Devkit segment errors: (translation error / length, rotation error rad / length)."""
    distances = path_distances(gt)
    errors = []
    for first in range(0, len(gt), SEGMENT_STEP):
        for length in SEGMENT_LENGTHS_M:
            beyond = np.nonzero(distances > distances[first] + length)[0]
            if len(beyond) == 0:
                continue
            last = int(beyond[0])
            delta_gt = twist.invert(gt[first]) @ gt[last]
            delta_pred = twist.invert(pred[first]) @ pred[last]
            error = twist.invert(delta_pred) @ delta_gt
            errors.append((float(np.linalg.norm(error[:3, 3])) / length,
                           np.radians(twist.rotation_angle_deg(error)) / length))
    return errors


def relative_errors(pred: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per consecutive frame pair: translation (m) and rotation (deg) of
    ``(gt_i^-1 gt_i+1)^-1 (pred_i^-1 pred_i+1)``, evo's RPE with delta 1 frame."""
    translations, rotations = [], []
    for i in range(len(gt) - 1):
        error = twist.invert(twist.invert(gt[i]) @ gt[i + 1]) @ (twist.invert(pred[i]) @ pred[i + 1])
        translations.append(float(np.linalg.norm(error[:3, 3])))
        rotations.append(twist.rotation_angle_deg(error))
    return np.array(translations), np.array(rotations)


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values)))) if len(values) else float("nan")


def evaluate(pred: np.ndarray, gt: np.ndarray) -> Evaluation:
    """Compare predicted and ground-truth poses (same frames, first frames aligned)."""
    if len(pred) != len(gt):
        raise ConfigError(f"evaluation: {len(pred)} predicted poses but {len(gt)} ground-truth poses")
    length = float(path_distances(gt)[-1])
    end = twist.invert(pred[-1]) @ gt[-1]
    end_error = float(np.linalg.norm(pred[-1][:3, 3] - gt[-1][:3, 3]))
    segments = segment_errors(pred, gt)
    seg_t = seg_r = None
    if segments:
        seg_t = 100.0 * float(np.mean([s[0] for s in segments]))
        seg_r = float(np.degrees(np.mean([s[1] for s in segments])))
    ape = np.linalg.norm(pred[:, :3, 3] - gt[:, :3, 3], axis=1)
    rpe_t, rpe_r = relative_errors(pred, gt)
    return Evaluation(len(gt), length, end_error, 100.0 * end_error / length if length > 0 else float("nan"),
                      twist.rotation_angle_deg(end), seg_t, seg_r, len(segments),
                      _rms(ape), _rms(rpe_t), _rms(rpe_r))

"""KITTI odometry metrics (the files are read by ``drivers.kitti_files``):
end-point drift (% of path length), end rotation error (deg), the absolute and relative pose
errors as ``evo`` defines them (APE without alignment, RPE between consecutive frames; a test
checks both against evo on the same files) and the devkit's segment errors."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from appliance.errors import ConfigError
from appliance.estimators.egomotion import twist
from drivers.kitti_files import format_pose, read_calib, read_poses, write_calib, write_poses

__all__ = ["Evaluation", "evaluate", "format_pose", "read_calib", "read_poses", "write_calib",
           "write_poses"]

SEGMENT_LENGTHS_M = (100, 200, 300, 400, 500, 600, 700, 800)  # KITTI devkit
SHORT_LENGTHS_M = (10, 20, 30, 40, 50, 60, 70, 80)  # a tenth of them, for excerpts under 100 m
SEGMENT_STEP = 10  # devkit: a segment starts every 10th frame


@dataclass(frozen=True)
class Evaluation:
    frames: int
    path_length_m: float
    end_error_m: float
    end_drift_pct: float
    end_rotation_deg: float
    segment_translation_pct: float | None  # KITTI t_err averaged over the segment lengths
    segment_rotation_deg_per_m: float | None
    segments: int
    ape_rmse_m: float = float("nan")  # RMS of ||t_pred - t_gt|| over frames (evo APE, no alignment)
    rpe_translation_rmse_m: float = float("nan")  # frame-to-frame (evo RPE, delta 1 frame)
    rpe_rotation_rmse_deg: float = float("nan")
    segment_lengths_m: tuple[int, ...] = ()  # the segment lengths that fit the path

    def report(self) -> list[str]:
        lines = [f"frames {self.frames}, path {self.path_length_m:.2f} m",
                 f"end-point error {self.end_error_m:.3f} m = drift {self.end_drift_pct:.3f} % of path",
                 f"end rotation error {self.end_rotation_deg:.3f} deg",
                 f"APE translation RMSE {self.ape_rmse_m:.4f} m (no alignment)",
                 f"RPE per frame: translation RMSE {self.rpe_translation_rmse_m:.4f} m, rotation RMSE "
                 f"{self.rpe_rotation_rmse_deg:.4f} deg"]
        if self.segment_translation_pct is None:
            lines.append(f"KITTI segment errors: path shorter than {SHORT_LENGTHS_M[0]} m, none")
        else:
            lengths = ", ".join(str(n) for n in self.segment_lengths_m)
            lines.append(f"KITTI segment errors over {self.segments} segments of {lengths} m: translation "
                         f"{self.segment_translation_pct:.3f} %, rotation "
                         f"{self.segment_rotation_deg_per_m:.5f} deg/m")
        return lines


def path_distances(poses: np.ndarray) -> np.ndarray:
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def segment_lengths(path_m: float) -> tuple[int, ...]:
    """The devkit's segment lengths (m) shorter than the path, or, on a path under 100 m, a
    tenth of them (so a short excerpt still gets KITTI's relative errors)."""
    for lengths in (SEGMENT_LENGTHS_M, SHORT_LENGTHS_M):
        fit = tuple(n for n in lengths if n < path_m)
        if fit:
            return fit
    return ()


def segment_errors(pred: np.ndarray, gt: np.ndarray,
                   lengths: tuple[int, ...] = SEGMENT_LENGTHS_M) -> list[tuple[float, float]]:
    """Devkit segment errors: (translation error / length, rotation error rad / length)."""
    distances = path_distances(gt)
    errors = []
    for first in range(0, len(gt), SEGMENT_STEP):
        for length in lengths:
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
    lengths = segment_lengths(length)
    segments = segment_errors(pred, gt, lengths)
    seg_t = seg_r = None
    if segments:
        seg_t = 100.0 * float(np.mean([s[0] for s in segments]))
        seg_r = float(np.degrees(np.mean([s[1] for s in segments])))
    ape = np.linalg.norm(pred[:, :3, 3] - gt[:, :3, 3], axis=1)
    rpe_t, rpe_r = relative_errors(pred, gt)
    return Evaluation(len(gt), length, end_error, 100.0 * end_error / length if length > 0 else float("nan"),
                      twist.rotation_angle_deg(end), seg_t, seg_r, len(segments),
                      _rms(ape), _rms(rpe_t), _rms(rpe_r), lengths if segments else ())

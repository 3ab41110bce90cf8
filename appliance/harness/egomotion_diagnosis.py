"""Where a stereo sequence breaks the odometry: a per-frame log against the ground truth.

For each frame: inliers and how they spread over the image (share of the 8x4 grid cells that
hold one), the share of far inliers (key-frame disparity < ``FAR_PX``), the share on repeated
texture (their stereo match has a second correlation peak along the row nearly as good as the
first: guard rails, lane dashes), the share inconsistent with the true motion (reprojected by
the ground-truth motion more than ``OFF_TRUTH_PX`` away: vehicles moving on their own, or bad
matches), the translation error of the frame's increment (m and % of the true step) and the
end-point error the frame carries (how much the end error falls when this frame's increment is
replaced by the true one). Pictures: the left image with its inliers drawn by class."""

from __future__ import annotations

import csv
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from appliance.errors import OutputError
from appliance.estimators.egomotion import twist
from appliance.estimators.egomotion.odometry import Evidence, Step
from appliance.estimators.egomotion.rig import StereoRig

FAR_PX = 5.0  # disparity (px) below which a point counts as far
OFF_TRUTH_PX = 2.0  # reprojection error (px) under the true motion that marks a point as moving,
OFF_TRUTH_FLOW = 0.2  # plus this share of its image motion (the ground truth's own step error)
REPEAT_RATIO = 0.9  # second correlation peak at least this share of the first: repeated texture
REPEAT_GAP_PX = 3  # ... at least this far from the first along the row
PATCH = 11  # correlation patch side (px)
MAX_DISPARITY_PX = 128
GRID = (8, 4)


@dataclass(frozen=True)
class FrameLog:
    frame: int
    motion: str
    inliers: int
    tracked: int
    spread: float  # share of grid cells holding an inlier
    far_share: float
    repeated_share: float
    off_truth_share: float
    step_m: float  # true translation of the frame
    translation_error_m: float
    translation_error_pct: float
    carried_m: float  # end-point error removed by making this frame's increment true


def repeated(left: np.ndarray, right: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Mask (N,) of left-image ``pixels`` whose row in the right image holds a second normalised
    correlation peak within ``REPEAT_RATIO`` of the best, ``REPEAT_GAP_PX`` or more away."""
    half, out = PATCH // 2, np.zeros(len(pixels), bool)
    h, w = left.shape
    for i, (x, y) in enumerate(np.round(pixels).astype(int)):
        if not (half <= y < h - half and half <= x < w - half):
            continue
        patch = left[y - half:y + half + 1, x - half:x + half + 1]
        x0 = max(x - MAX_DISPARITY_PX - half, 0)
        strip = right[y - half:y + half + 1, x0:x + half + 1]
        if strip.shape[1] < PATCH + REPEAT_GAP_PX:
            continue
        score = cv2.matchTemplate(strip, patch, cv2.TM_CCOEFF_NORMED)[0]
        best = int(np.argmax(score))
        if score[best] <= 0:
            continue
        away = np.abs(np.arange(len(score)) - best) >= REPEAT_GAP_PX
        peaks = (score[1:-1] >= score[:-2]) & (score[1:-1] >= score[2:])
        second = score[1:-1][peaks & away[1:-1]]
        out[i] = len(second) > 0 and second.max() >= REPEAT_RATIO * score[best]
    return out


def off_truth(rig: StereoRig, evidence: Evidence, truth_motion: np.ndarray) -> np.ndarray:
    """Mask (N,) of inliers the true motion (key camera -> this camera, 4x4 point transform)
    reprojects more than ``OFF_TRUTH_PX`` plus ``OFF_TRUTH_FLOW`` of their image motion from
    where they were tracked, in either image."""
    moved = twist.transform_points(truth_motion, evidence.points)
    error = np.maximum(np.linalg.norm(rig.project(0, moved) - evidence.left, axis=1),
                       np.linalg.norm(rig.project(1, moved) - evidence.right, axis=1))
    flow = np.linalg.norm(evidence.left - evidence.key_left, axis=1)
    return np.nan_to_num(error, nan=np.inf) > OFF_TRUTH_PX + OFF_TRUTH_FLOW * flow


def spread(pixels: np.ndarray, shape: tuple[int, int]) -> float:
    if len(pixels) == 0:
        return 0.0
    columns, rows = GRID
    cell = (np.clip((pixels[:, 1] * rows / shape[0]).astype(int), 0, rows - 1) * columns
            + np.clip((pixels[:, 0] * columns / shape[1]).astype(int), 0, columns - 1))
    return len(np.unique(cell)) / (columns * rows)


def carried(poses: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per frame (N,): the end-point error (m) removed by replacing that frame's increment with
    the true one (frame 0: nothing)."""
    increments = [twist.invert(poses[i - 1]) @ poses[i] for i in range(1, len(poses))]
    true_increments = [twist.invert(truth[i - 1]) @ truth[i] for i in range(1, len(truth))]

    def end_error(swap: int) -> float:
        pose = poses[0].copy()
        for i, increment in enumerate(increments, 1):
            pose = pose @ (true_increments[i - 1] if i == swap else increment)
        return float(np.linalg.norm(pose[:3, 3] - truth[-1][:3, 3]))

    base = end_error(-1)
    return np.array([0.0] + [base - end_error(i) for i in range(1, len(poses))])


def frame_logs(rig: StereoRig, frames: list[tuple[np.ndarray, np.ndarray]], steps: list[Step],
               truth: np.ndarray) -> list[FrameLog]:
    poses = np.array([s.pose for s in steps])
    carry = carried(poses, truth)
    logs = []
    for index, step in enumerate(steps):
        evidence = step.evidence
        true_step = twist.invert(truth[index - 1]) @ truth[index] if index else np.eye(4)
        step_m = float(np.linalg.norm(true_step[:3, 3]))
        error = float(np.linalg.norm(step.increment[:3, 3] - true_step[:3, 3])) if index else 0.0
        shares = (0.0, 0.0, 0.0, 0.0)
        if evidence is not None and len(evidence.points):
            left, right = frames[evidence.key_frame]
            truth_motion = twist.invert(truth[index]) @ truth[evidence.key_frame]
            disparity = evidence.key_left[:, 0] - evidence.key_right[:, 0]
            shares = (spread(evidence.left, left.shape), float(np.mean(disparity < FAR_PX)),
                      float(np.mean(repeated(left, right, evidence.key_left))),
                      float(np.mean(off_truth(rig, evidence, truth_motion))))
        logs.append(FrameLog(index, str(step.motion), step.inliers, step.tracked, *shares, step_m, error,
                             100.0 * error / step_m if step_m > 0 else 0.0, float(carry[index])))
    return logs


def cause(log: FrameLog) -> str:
    """The most likely reason a frame went wrong, from its log."""
    reasons = []
    if log.motion == "lost":
        reasons.append("lost or coasting: no motion with enough inliers inside the gate")
    elif log.inliers < 30:
        reasons.append(f"few inliers ({log.inliers})")
    if log.off_truth_share > 0.1:
        reasons.append(f"{100 * log.off_truth_share:.0f} % of inliers off the true motion "
                       "(moving vehicle or bad matches)")
    if log.repeated_share > 0.2:
        reasons.append(f"{100 * log.repeated_share:.0f} % on repeated texture")
    if log.far_share > 0.5:
        reasons.append(f"{100 * log.far_share:.0f} % far points (disparity < {FAR_PX:g} px)")
    if log.spread < 0.35:
        reasons.append(f"inliers in {100 * log.spread:.0f} % of the image cells")
    return "; ".join(reasons) or "no single cause: image noise on the inliers"


def worst(logs: list[FrameLog], count: int = 5) -> list[FrameLog]:
    """The frames that carry the most end-point error."""
    return sorted(logs, key=lambda log: -log.carried_m)[:count]


def write_csv(path: Path, logs: list[FrameLog]) -> None:
    try:
        with open(path, "w", newline="", encoding="utf-8") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(asdict(logs[0])))
            writer.writeheader()
            for log in logs:
                row = asdict(log)
                writer.writerow({k: round(v, 5) if isinstance(v, float) else v for k, v in row.items()})
    except OSError as exc:
        raise OutputError(f"frame log {path}: {exc.strerror}") from exc


def draw_inliers(path: Path, rig: StereoRig, frames: list[tuple[np.ndarray, np.ndarray]], step: Step,
                 truth: np.ndarray, index: int) -> None:
    """The frame's left image with its inliers: green consistent with the true motion, red not,
    yellow on repeated texture, blue far (disparity < FAR_PX); a line to the key-frame position."""
    image = cv2.cvtColor(frames[index][0], cv2.COLOR_GRAY2BGR)
    evidence = step.evidence
    if evidence is not None and len(evidence.points):
        key_left, key_right = frames[evidence.key_frame]
        bad = off_truth(rig, evidence, twist.invert(truth[index]) @ truth[evidence.key_frame])
        again = repeated(key_left, key_right, evidence.key_left)
        far = evidence.key_left[:, 0] - evidence.key_right[:, 0] < FAR_PX
        for i, (now, then) in enumerate(zip(evidence.left, evidence.key_left, strict=True)):
            colour = (0, 0, 230) if bad[i] else (0, 220, 255) if again[i] else (230, 120, 0) if far[i] \
                else (0, 200, 0)
            a, b = tuple(np.round(now).astype(int)), tuple(np.round(then).astype(int))
            cv2.line(image, b, a, colour, 1, cv2.LINE_AA)
            cv2.circle(image, a, 3, colour, 1, cv2.LINE_AA)
    legend = f"frame {index}: {step.inliers} inliers  green static, red off truth, yellow repeated, blue far"
    cv2.putText(image, legend, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1)
    if not cv2.imwrite(str(path), image):
        raise OutputError(f"picture {path}: cannot be written")

"""``egomotion evaluate`` agrees with evo, the field's standard odometry evaluator, on the same
KITTI pose files: APE (no alignment), RPE between consecutive frames, end-point error."""

from __future__ import annotations

import numpy as np
import pytest

from appliance.estimators.egomotion import kitti, twist

evo_metrics = pytest.importorskip("evo.core.metrics")
file_interface = pytest.importorskip("evo.tools.file_interface")


def drifting_pair(frames: int = 80, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A curving ground-truth drive and an estimate with scale, heading and noise errors."""
    rng = np.random.default_rng(seed)
    gt, pred = [np.eye(4)], [np.eye(4)]
    for i in range(frames - 1):
        step = twist.exp(np.array([0.02 * np.sin(i / 9), 0.0, 1.2, 0.0, 0.01 * np.cos(i / 7), 0.0]))
        noisy = twist.exp(np.array([0.0, 0.0, 1.2 * 0.015, 0.0, 0.0005, 0.0]) + rng.normal(0, 0.004, 6))
        gt.append(gt[-1] @ step)
        pred.append(pred[-1] @ step @ noisy)
    return np.array(gt), np.array(pred)


def test_evaluate_agrees_with_evo_on_the_same_files(tmp_path):
    gt, pred = drifting_pair()
    kitti.write_poses(tmp_path / "gt.txt", gt)
    kitti.write_poses(tmp_path / "pred.txt", pred)
    ours = kitti.evaluate(kitti.read_poses(tmp_path / "pred.txt"), kitti.read_poses(tmp_path / "gt.txt"))

    ref = file_interface.read_kitti_poses_file(str(tmp_path / "gt.txt"))
    est = file_interface.read_kitti_poses_file(str(tmp_path / "pred.txt"))
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    ape_rot = evo_metrics.APE(evo_metrics.PoseRelation.rotation_angle_deg)
    ape_rot.process_data((ref, est))
    rpe_t = evo_metrics.RPE(evo_metrics.PoseRelation.translation_part, 1, evo_metrics.Unit.frames,
                            all_pairs=False)
    rpe_t.process_data((ref, est))
    rpe_r = evo_metrics.RPE(evo_metrics.PoseRelation.rotation_angle_deg, 1, evo_metrics.Unit.frames,
                            all_pairs=False)
    rpe_r.process_data((ref, est))
    rmse = evo_metrics.StatisticsType.rmse

    assert ours.ape_rmse_m == pytest.approx(ape.get_statistic(rmse), rel=1e-6)
    assert ours.end_error_m == pytest.approx(ape.error[-1], rel=1e-6)
    assert ours.end_rotation_deg == pytest.approx(ape_rot.error[-1], rel=1e-4)
    assert ours.rpe_translation_rmse_m == pytest.approx(rpe_t.get_statistic(rmse), rel=1e-6)
    assert ours.rpe_rotation_rmse_deg == pytest.approx(rpe_r.get_statistic(rmse), rel=1e-4)
    assert ours.end_drift_pct > 0.5  # the case is not trivially exact

"""The windowed bundle adjustment pulls perturbed key-frame poses back to the truth, ignores a
few gross outliers (Cauchy loss), keeps the oldest frame fixed, and runs inside the odometry."""

from __future__ import annotations

import numpy as np
import pytest

from appliance.estimators.egomotion import twist
from appliance.estimators.egomotion.rig import StereoRig
from appliance.estimators.egomotion.window import SlidingWindow, WindowFrame, WindowParams

pytest.importorskip("gtsam")


def rig() -> StereoRig:
    p0 = np.array([[700.0, 0, 600, 0], [0, 700, 180, 0], [0, 0, 1, 0]])
    p1 = p0.copy()
    p1[0, 3] = -700.0 * 0.5
    return StereoRig(p0, p1)


def window_of(poses, noise_px=0.3, outliers=0, seed=0):
    rng = np.random.default_rng(seed)
    stereo = rig()
    points = np.column_stack([rng.uniform(-10, 10, 200), rng.uniform(-2, 2, 200), rng.uniform(5, 60, 200)])
    window = SlidingWindow(stereo, WindowParams(size=len(poses)))
    for index, pose in enumerate(poses):
        camera = twist.transform_points(twist.invert(pose), points)
        left = stereo.project(0, camera) + rng.normal(0, noise_px, (200, 2))
        right = stereo.project(1, camera) + rng.normal(0, noise_px, (200, 2))
        right[:, 1] = left[:, 1]
        left[:outliers] += rng.uniform(20, 40, (outliers, 2))  # tracks that jumped
        start = pose if index == 0 else pose @ twist.exp(rng.normal(0, 0.01, 6))
        window.add(WindowFrame(start, np.arange(200), left, right, stereo.triangulate(left, right)))
    return window


def drive(frames=5):
    poses = [np.eye(4)]
    for _ in range(frames - 1):
        poses.append(poses[-1] @ twist.exp(np.array([0.02, 0, 1.0, 0, 0.01, 0])))
    return poses


def pose_errors(window, truth):
    pairs = zip(window.frames, truth, strict=True)
    return [float(np.linalg.norm(twist.log(twist.invert(f.pose) @ t))) for f, t in pairs]


@pytest.mark.parametrize("outliers", [0, 15])
def test_refinement_recovers_the_poses(outliers):
    truth = drive()
    window = window_of(truth, outliers=outliers)
    before = pose_errors(window, truth)
    newest = window.refine()
    after = pose_errors(window, truth)
    assert after[0] == pytest.approx(0.0, abs=1e-12)  # the gauge frame stays where it was
    assert max(after[1:]) < 0.2 * min(before[1:])
    np.testing.assert_allclose(newest, window.frames[-1].pose)


def test_no_window_means_no_refinement():
    window = SlidingWindow(rig(), WindowParams(size=0))
    assert not window.enabled and window.refine() is None


def test_odometry_with_a_window_follows_a_simulated_route():
    from appliance.estimators.egomotion import kitti
    from appliance.estimators.egomotion.odometry import OdometryParams, StereoOdometry
    from simulator.stereo_world import StereoWorld

    world = StereoWorld("lab", seed=1, frames=15)
    odometry = StereoOdometry(StereoRig.from_calibration(world.calibration),
                              OdometryParams(window=WindowParams(size=4)))
    poses = np.array([odometry.process(*world.render_index(i)).pose for i in range(world.frames)])
    truth = np.array([world.camera_pose(i) for i in range(world.frames)])
    evaluation = kitti.evaluate(poses, truth)
    assert evaluation.end_error_m < 0.03 and evaluation.end_rotation_deg < 0.3
    assert len(odometry.window.frames) == 4

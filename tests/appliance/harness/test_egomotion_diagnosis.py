"""The per-frame diagnosis: which frames carry the end-point error, repeated texture, points off
the true motion, and a short simulated run logged and drawn."""

import numpy as np
import pytest

from appliance.estimators.egomotion import twist
from appliance.estimators.egomotion.odometry import Evidence, StereoOdometry
from appliance.estimators.egomotion.rig import StereoRig
from appliance.harness import egomotion_diagnosis as diagnosis
from simulator.stereo_world import StereoWorld


def drive(steps):
    poses = [np.eye(4)]
    for step in steps:
        poses.append(poses[-1] @ twist.exp(np.array([0.0, 0.0, step, 0.0, 0.0, 0.0])))
    return np.array(poses)


def test_the_frame_with_the_wrong_step_carries_the_end_error():
    truth = drive([1.0] * 6)
    pred = drive([1.0, 1.0, 1.3, 1.0, 1.0, 1.0])  # frame 3 went 0.3 m too far
    carried = diagnosis.carried(pred, truth)
    assert int(np.argmax(carried)) == 3 and carried[3] == pytest.approx(0.3)
    assert np.allclose(np.delete(carried, 3), 0.0)


def test_repeated_texture_is_found_and_random_texture_is_not():
    rng = np.random.default_rng(0)
    random = (rng.random((60, 300)) * 255).astype(np.uint8)
    stripes = np.tile((127 + 100 * np.sin(np.arange(300) * 2 * np.pi / 12)).astype(np.uint8), (60, 1))
    points = np.array([[200.0, 30.0], [250.0, 30.0]])
    assert diagnosis.repeated(random, np.roll(random, -8, axis=1), points).tolist() == [False, False]
    assert diagnosis.repeated(stripes, np.roll(stripes, -8, axis=1), points).tolist() == [True, True]


def test_points_that_moved_on_their_own_are_off_the_true_motion():
    world = StereoWorld("road", seed=1)
    rig = StereoRig.from_calibration(world.calibration)
    points = np.array([[-3.0, 1.0, 15.0], [4.0, 0.5, 25.0], [0.0, 0.0, 40.0]])
    motion = twist.exp(np.array([0.0, 0.0, -2.0, 0.0, 0.0, 0.0]))  # key camera -> this camera
    moved = twist.transform_points(motion, points)
    moved[1] += [0.0, 0.0, -1.5]  # a car coming towards us
    evidence = Evidence(points, rig.project(0, points), rig.project(1, points), rig.project(0, moved),
                        rig.project(1, moved), 0)
    assert diagnosis.off_truth(rig, evidence, motion).tolist() == [False, True, False]


def test_a_short_run_is_logged_and_its_worst_frame_drawn(tmp_path):
    world = StereoWorld("road", seed=1)
    rig = StereoRig.from_calibration(world.calibration)
    frames = [world.render_index(i) for i in range(4)]
    truth = np.array([world.camera_pose(i) for i in range(4)])
    odometry = StereoOdometry(rig)
    steps = [odometry.process(*frame) for frame in frames]
    logs = diagnosis.frame_logs(rig, frames, steps, truth)
    assert [log.frame for log in logs] == [0, 1, 2, 3]
    assert all(log.inliers > 30 and 0 < log.spread <= 1 for log in logs[1:])
    assert all(log.translation_error_pct < 5 for log in logs[1:])
    worst = diagnosis.worst(logs, 1)[0]
    assert isinstance(diagnosis.cause(worst), str)
    diagnosis.write_csv(tmp_path / "frames.csv", logs)
    assert (tmp_path / "frames.csv").read_text().count("\n") == 5
    diagnosis.draw_inliers(tmp_path / "worst.png", rig, frames, steps[worst.frame], truth, worst.frame)
    assert (tmp_path / "worst.png").stat().st_size > 1000


def test_bench_diagnose_writes_the_log_the_path_and_the_worst_frames(tmp_path):
    import argparse

    from appliance.harness.bench.egomotion import diagnose, simulated_case

    rig, pairs, truth = simulated_case("road", 4, 0)
    args = argparse.Namespace(seed=0, set=[], diagnose=tmp_path)
    figures = diagnose("sim:road", rig, pairs, truth, args)
    out = tmp_path / "sim_road"
    assert (out / "frames.csv").exists() and (out / "trajectory.png").exists()
    assert len(list(out.glob("frame_*.png"))) == len(figures["worst"]) == 4  # 4 frames: all drawn
    assert figures["end_drift_pct"] < 5 and "carries" in figures["report"][2]

"""Odometry on simulated routes: standing still keeps the key frame (no drift), driving follows."""

import numpy as np
import pytest

from appliance.estimators.egomotion import twist
from appliance.estimators.egomotion.disparity import DisparityParams
from appliance.estimators.egomotion.features import FeatureParams
from appliance.estimators.egomotion.odometry import Motion, OdometryParams, StereoOdometry
from appliance.estimators.egomotion.rig import StereoRig
from simulator.stereo_world import StereoWorld


def run(world, count, params=None):
    odometry = StereoOdometry(StereoRig.from_calibration(world.calibration), params)
    steps = [odometry.process(*world.render_index(i)) for i in range(count)]
    return odometry, steps


def test_standing_still_keeps_the_key_frame_and_does_not_drift():
    world = StereoWorld("pole", seed=3, sway_deg=0.0, sway_m=0.0, bump_s=1e9)
    odometry = StereoOdometry(StereoRig.from_calibration(world.calibration))
    odometry.process(*world.render_index(0))
    first_key = odometry.key
    steps = [odometry.process(*world.render_index(i)) for i in range(1, 12)]
    assert [s.motion for s in steps] == [Motion.STILL] * 11
    assert odometry.key is first_key
    assert np.linalg.norm(steps[-1].pose[:3, 3]) < 0.002
    assert twist.rotation_angle_deg(steps[-1].pose) < 0.01


@pytest.mark.parametrize("right_by_stereo", [True, False])
def test_road_follows_ground_truth(right_by_stereo):
    world = StereoWorld("road", seed=1)  # the easy road (the motorway is hard on purpose)
    # independent right tracks bias the learnt disparity offset over 10 frames (docs: limits):
    # that front end is tested with the calibration trusted
    params = OdometryParams(features=FeatureParams(right_by_stereo=right_by_stereo),
                            disparity=DisparityParams(estimate=right_by_stereo))
    _, steps = run(world, 10, params)
    assert all(s.motion == Motion.MOVED for s in steps[1:])
    error = twist.invert(steps[-1].pose) @ world.camera_pose(9)
    assert np.linalg.norm(error[:3, 3]) < 0.1 * np.linalg.norm(world.camera_pose(9)[:3, 3]) / 18
    assert twist.rotation_angle_deg(error) < 0.2


@pytest.mark.parametrize("coast_frames", [5, 0])
def test_a_jump_no_rig_makes_in_one_frame_is_coasted_over(coast_frames):
    """Frames 0-5 of the road, then frame 8: only a motion far outside the gate fits (what a
    lorry alongside looks like). Coasting keeps the predicted step; without it that motion is taken."""
    world = StereoWorld("road", seed=1)
    params = OdometryParams(coast_frames=coast_frames, disparity=DisparityParams(estimate=False))
    odometry = StereoOdometry(StereoRig.from_calibration(world.calibration), params)
    steps = [odometry.process(*world.render_index(i)) for i in (0, 1, 2, 3, 4, 5, 8)]
    assert all(s.motion == Motion.MOVED for s in steps[1:-1])
    true_step = np.linalg.norm((twist.invert(world.camera_pose(4)) @ world.camera_pose(5))[:3, 3])
    taken = np.linalg.norm(steps[-1].increment[:3, 3])
    if coast_frames:
        assert steps[-1].motion == Motion.LOST and taken == pytest.approx(true_step, rel=0.1)
    else:
        assert steps[-1].motion == Motion.MOVED and abs(taken - true_step) > 0.5 * true_step


@pytest.mark.parametrize("search_steps_m", [(1.0, 2.0, 4.0, -1.0), ()])
def test_the_first_motion_at_speed_is_searched_from_several_guesses(search_steps_m):
    """Motorway seed 2 at 30 m/s: tracked from a standstill guess, the guard-rail posts (2 m
    apart) alias and the first motion comes out backwards; guessing steps along the axis too,
    the most supported motion is the true one."""
    world = StereoWorld("motorway", seed=2)
    _, steps = run(world, 2, OdometryParams(search_steps_m=search_steps_m))
    truth = twist.invert(world.camera_pose(0)) @ world.camera_pose(1)
    error = np.linalg.norm(steps[1].increment[:3, 3] - truth[:3, 3])
    true_step = np.linalg.norm(truth[:3, 3])
    if search_steps_m:
        assert error < 0.05 * true_step
    else:
        assert error > 0.5 * true_step


@pytest.mark.parametrize("threads", [1, 2])
def test_a_pair_runs_on_opencv_threads_of_its_own_and_restores_the_callers(monkeypatch, threads):
    """Also the work left running beside the caller (two threads) runs on OpenCV's one thread;
    the caller's count comes back once it is done."""
    import cv2

    from appliance.estimators.egomotion import features, odometry

    seen = []
    track = features.track
    monkeypatch.setattr(features, "track", lambda *a, **k: (seen.append(cv2.getNumThreads()),
                                                            track(*a, **k))[1])
    callers = cv2.getNumThreads()
    try:
        cv2.setNumThreads(3)
        world = StereoWorld("road", seed=0)
        with StereoOdometry(StereoRig.from_calibration(world.calibration),
                            OdometryParams(threads=threads)) as stereo:
            for i in range(3):
                stereo.process(*world.render_index(i))
        assert cv2.getNumThreads() == 3
    finally:
        cv2.setNumThreads(callers)
    assert seen and set(seen) == {odometry.OPENCV_THREADS}

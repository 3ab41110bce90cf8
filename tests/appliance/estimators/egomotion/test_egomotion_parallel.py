"""A pair's feature work over threads gives the serial results: KLT split by points, FAST found
beside the solver, the key frame and the disparity offset updated beside the caller."""

import threading

import numpy as np
import pytest

from appliance.estimators.egomotion import features
from appliance.estimators.egomotion.features import FeatureParams
from appliance.estimators.egomotion.odometry import OdometryParams, StereoOdometry
from appliance.estimators.egomotion.parallel import Workers, offline_threads
from appliance.estimators.egomotion.rig import StereoRig
from simulator.stereo_world import StereoWorld


@pytest.fixture(scope="module")
def road():
    world = StereoWorld("road", seed=2)
    return world, [tuple(features.grey(i) for i in world.render_index(k)) for k in range(8)]


def helpers() -> set[str]:
    return {t.name for t in threading.enumerate() if t.name.startswith("egomotion")}


def test_split_klt_equals_one_call(road):
    _, frames = road
    (left0, right0), (left1, _) = frames[0], frames[1]
    params = FeatureParams()
    points = features.detect(left0, params)
    assert len(points) > 150  # split in three parts of at least MIN_CHUNK
    workers = Workers(3)
    try:
        for ours, theirs in (
                (workers.track(left0, left1, points, params), features.track(left0, left1, points, params)),
                (workers.stereo_match(left0, right0, points, params),
                 features.stereo_match(left0, right0, points, params))):
            assert np.array_equal(ours[0], theirs[0]) and np.array_equal(ours[1], theirs[1])
        assert helpers()  # the split ran on helper threads
    finally:
        workers.close()
    assert not helpers()


def test_one_thread_has_no_helpers_and_runs_inline():
    workers = Workers(1)
    assert not workers.parallel
    assert workers.submit(lambda x: x + 1, 1).result() == 2
    assert workers.background(lambda: threading.current_thread().name).result() == \
        threading.current_thread().name
    assert offline_threads() >= 1


def test_corners_found_beforehand_give_the_same_detection(road):
    _, frames = road
    image, params = frames[3][0], FeatureParams()
    occupied = features.detect(image, params)[::3]
    assert np.array_equal(features.detect(image, params, occupied),
                          features.detect(image, params, occupied, found=features.corners(image, params)))


def test_odometry_on_threads_gives_the_serial_poses(road):
    world, frames = road
    rig = StereoRig.from_calibration(world.calibration)
    runs = []
    for threads in (1, 2, 3):  # 2: corners found beside RANSAC; 3: KLT split too
        with StereoOdometry(rig, OdometryParams(threads=threads)) as odometry:
            steps = [odometry.process(left, right) for left, right in frames]
            runs.append((steps, odometry.disparity.offset_px, len(odometry.key.points)))
        assert not helpers()
    (serial, offset_1, points_1), *threaded_runs = runs
    for threaded, offset, points in threaded_runs:
        assert [s.motion for s in threaded] == [s.motion for s in serial]
        for a, b in zip(serial, threaded, strict=True):
            assert np.array_equal(a.pose, b.pose) and a.inliers == b.inliers
        assert offset == offset_1 and points == points_1
    error = np.linalg.norm(threaded[-1].pose[:3, 3] - world.camera_pose(7)[:3, 3])
    assert error < 0.05

"""Arm angles, segmentation, resampling, the density criterion, primitives and recognition."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from appliance.estimators.gesture.angles import (
    arm_angles,
    arm_features,
    frame_from_axes,
    hang_angle,
    pose_features,
    quaternion_frame,
)
from appliance.estimators.gesture.model import UNKNOWN, ModelParams, fit, train_resampled
from appliance.estimators.gesture.primitives import (
    angle_weights,
    class_stats,
    criterion,
    reconstruction_error,
    select_primitives,
    volume,
)
from appliance.estimators.gesture.segment import resample, segment_stream
from appliance.harness.gesture_training import simulated_groups, simulated_instances, simulated_training_set
from simulator.performer import GESTURES, Performer, Person


def _pose(upper, fore, shoulder=(0.0, 18.0, -20.0)):
    s = np.array(shoulder)
    e = s + 30 * np.asarray(upper, float) / np.linalg.norm(upper)
    w = e + 26 * np.asarray(fore, float) / np.linalg.norm(fore)
    return np.array([[[0.0, 0.0, 0.0], s, e, w]])


@pytest.mark.parametrize("upper, fore, expected", [
    ((0, 0, 1), (0, 0, 1), (-90, 0, 0, 0)),  # hanging straight
    ((1, 0, 0), (1, 0, 0), (0, 0, 0, 0)),  # pointing forward
    ((0, 1, 0), (0, 1, 0), (0, 90, 0, 0)),  # pointing out to the side
    ((0, 0, -1), (0, 0, -1), (90, 0, 0, 0)),  # raised overhead
    ((0, 0, 1), (1, 0, 0), (-90, 0, 0, 90)),  # hanging, forearm forward: elbow at 90
    ((0, 0, 1), (0, -1, 0), (-90, 0, -90, 90)),  # hanging, forearm across the body: twisted in
    ((1, 0, 0), (0, 0, -1), (0, 0, 0, 90)),  # "stop": upper arm forward, forearm up
])
def test_angles_on_hand_made_poses(upper, fore, expected):
    assert arm_angles(_pose(upper, fore))[0] == pytest.approx(expected, abs=1e-6)


def test_one_pose_in_floats_gives_the_array_functions_numbers():
    rng = np.random.default_rng(4)
    kinect = frame_from_axes("-z,x,-y")
    for _ in range(200):
        pose = rng.normal(size=(1, 4, 3)) * 30
        quaternion = rng.normal(size=4) * rng.uniform(0.5, 2.0)  # not unit length, as a sensor may send
        for frame, torso in ((kinect, None), (quaternion_frame(quaternion), quaternion[None])):
            features, hang = pose_features(*(tuple(p) for p in pose[0, 1:]), frame)
            assert features == pytest.approx(arm_features(pose, torso, kinect)[0], abs=1e-9)
            assert hang == pytest.approx(hang_angle(pose, torso, kinect)[0], abs=1e-9)
    with pytest.raises(ValueError, match="no length"):
        quaternion_frame((0.0, 0.0, 0.0, 0.0))


def test_torso_orientation_gives_the_body_frame():
    turn = Rotation.from_euler("z", 35, degrees=True)
    pose = _pose((0.3, 0.8, 0.2), (0.6, -0.2, -0.4))
    turned = turn.apply(pose.reshape(-1, 3)).reshape(pose.shape)
    x, y, z, w = turn.as_quat()
    angles = arm_angles(turned, np.array([[w, x, y, z]]))
    assert angles == pytest.approx(arm_angles(pose), abs=1e-6)
    assert hang_angle(_pose((0, 0, 1), (0, 0, 1))) == pytest.approx([0.0])


def test_tracker_frame_mapping():
    kinect = frame_from_axes("-z,x,-y")  # forward = -z, side = +x, down = -y
    pose = _pose((1, 0, 0), (1, 0, 0))
    as_kinect = pose @ kinect  # body -> tracker coordinates
    assert arm_angles(as_kinect, None, kinect) == pytest.approx(arm_angles(pose), abs=1e-9)
    with pytest.raises(ValueError, match="right-handed"):
        frame_from_axes("x,y,-z")


def test_spline_resampling_on_a_tiny_set():
    times = np.array([0.0, 0.4, 1.0, 1.2, 2.0])
    angles = np.stack([times**2, 3 * times, np.ones(5), -times], axis=1)
    out = resample(times + 10.0, angles, samples=11)
    t = np.linspace(0, 2, 11)
    assert out.shape == (11, 4)
    assert out == pytest.approx(np.stack([t**2, 3 * t, np.ones(11), -t], axis=1), abs=1e-9)
    wrapped = resample(np.arange(4.0), np.array([[170.0] * 4, [179.0] * 4, [-172.0] * 4, [-165.0] * 4]), 4)
    assert np.all(np.diff(wrapped[:, 0]) > 0)  # unwrapped across +-180


def test_density_measure_and_criterion_on_a_tiny_set():
    from scipy.linalg import helmert

    spread = np.array([1.0, 1.0, 0.1, 1.0, 1.0])  # the repetitions agree closely at t = 0.5
    contrasts = helmert(5).T  # (5 reps, 4 angles): zero-mean, orthonormal columns
    data = spread[None, :, None] * contrasts[:, None, :]
    data[:, 1, 0] += 10.0  # the mean bumps equally at t = 0.25 and t = 0.5 in angle 0
    data[:, 2, 0] += 10.0
    stats = class_stats(data)
    assert stats.mean[:, 0] == pytest.approx([0, 10, 10, 0, 0])
    assert stats.cov[2] == pytest.approx(np.eye(4) * 0.01 / 4)
    assert volume(stats.cov) == pytest.approx(spread**4 / 16)  # |C|^(1/2) with C = s^2/4 I
    weights = np.full(4, 0.25)
    plain = criterion(stats, [], weights, "none")
    dense = criterion(stats, [], weights, "inverse")
    assert plain[1] == pytest.approx(plain[2])  # equal gaps without density
    assert dense[2] > dense[1]  # the dense point wins with it
    assert angle_weights(stats.cov, "inverse").mean(axis=0) == pytest.approx(np.ones(4))
    assert select_primitives(stats, 1, density="inverse", optimise=False).primitives == (2,)
    assert reconstruction_error(stats.mean, [1, 2]) < reconstruction_error(stats.mean, [2])


def test_optimisation_never_makes_reconstruction_worse():
    rng = np.random.default_rng(1)
    t = np.linspace(0, 1, 40)[None, :, None]
    data = 40 * np.sin(3 * np.pi * t * np.array([1, 0.5, 0.3, 0.8])) + rng.normal(0, 2, (8, 40, 4))
    stats = class_stats(data)
    for density in ("inverse", "none"):
        plain = select_primitives(stats, 6, density=density, optimise=False)
        tuned = select_primitives(stats, 6, density=density, optimise=True)
        assert tuned.errors[-1] <= plain.errors[-1] + 1e-9
        assert len(set(tuned.primitives)) == 6 and 0 not in tuned.primitives and 39 not in tuned.primitives


def _resampled(person: int, reps: int, gestures=GESTURES) -> dict[str, np.ndarray]:
    return simulated_instances(person, reps, tuple(gestures))


@pytest.fixture(scope="module")
def training():
    return simulated_training_set(persons=3, reps=4)


def test_recognition_of_simulated_gestures_by_a_new_person(training):
    model = train_resampled(training, ModelParams(primitives=6))
    test = _resampled(7, 2)
    results = [(g, model.classify(x)) for g, xs in test.items() for x in xs]
    correct = sum(r.label == g for g, r in results)
    assert correct >= 0.9 * len(results), [(g, r.label) for g, r in results if r.label != g]
    assert all(0.0 <= r.confidence <= 1.0 for _, r in results)


def test_a_gesture_outside_the_model_is_unknown(training):
    known = {g: v for g, v in training.items() if g != "raise_hand"}
    model = fit(known, simulated_groups(known, reps=4), ModelParams(primitives=6))
    unseen = _resampled(8, 2, ("raise_hand",))["raise_hand"]
    assert all(model.classify(x).label == UNKNOWN for x in unseen)


def test_segmenting_a_continuous_stream_finds_each_gesture():
    from appliance.estimators.gesture.model import trial_features

    performer = Performer(Person.random(5, 0))
    sequence = ["point_right", "stop", "raise_hand", "move_left"]
    take = performer.take(sequence)
    wrist, angles, hang = trial_features(take.times, take.positions, take.quaternions[:, 0], np.eye(3))
    found = segment_stream(take.times, wrist, angles, hang)
    assert len(found) == len(sequence)
    for segment, (_, start, end) in zip(found, take.segments, strict=True):
        assert abs(segment.start_s - start) < 0.35 and abs(segment.end_s - end) < 0.5

import numpy as np
import pytest

from appliance.estimators.egomotion import twist
from drivers.url import DeviceUrl
from simulator.devices import open_sim
from simulator.stereo_world import ROUTES, StereoWorld


@pytest.mark.parametrize("route", sorted(ROUTES))
def test_routes_render_textured_pairs_with_known_poses(route):
    world = StereoWorld(route, seed=1)
    left, right = world.render_index(3)
    k = world.intrinsics
    assert left.shape == right.shape == (k.height, k.width) and left.dtype == np.uint8
    assert left.std() > 20  # textured, not blank
    np.testing.assert_allclose(world.camera_pose(0), np.eye(4), atol=1e-12)
    again = StereoWorld(route, seed=1).render_index(3)
    np.testing.assert_array_equal(again[0], left)


def test_pole_is_bumped_once():
    world = StereoWorld("pole")
    bump = int(world.params["bump_s"] * world.fps)
    angles = [twist.rotation_angle_deg(twist.invert(world.camera_pose(i - 1)) @ world.camera_pose(i))
              for i in range(1, world.frames)]
    assert max(angles) > 0.5 and abs(int(np.argmax(angles)) + 1 - bump) <= 2
    assert sorted(angles)[-4] < 0.1


def test_sim_stereo_url_serves_the_route():
    device = open_sim(DeviceUrl.parse("sim://stereo?route=lab&fps=30"))
    assert device.scene.route == "lab"
    with device:
        device.start()
        frame = device.read(timeout=10.0)
    assert frame is not None and frame.left.shape == (400, 640)
    assert frame.calibration.baseline_m == pytest.approx(0.12)


def test_unknown_route_is_refused():
    with pytest.raises(Exception, match="route 'moon'"):
        open_sim(DeviceUrl.parse("sim://stereo?route=moon"))


def test_motorway_has_a_kitti_rig_fast_motion_and_far_depth():
    world = StereoWorld("motorway", seed=2)
    k = world.intrinsics
    assert (k.width, k.height, k.fx) == (1241, 376, 718.0) and world.fps == 10.0
    assert world.calibration.baseline_m == pytest.approx(0.54)
    steps = [np.linalg.norm((twist.invert(world.camera_pose(i - 1)) @ world.camera_pose(i))[:3, 3])
             for i in range(1, world.frames)]
    assert min(steps) >= 2.5 and max(steps) <= 3.3 + 1e-9
    far = [np.linalg.norm(q.origin) for q in world.quads if q.origin[1] < -5.0]
    assert max(far) > 600.0  # the backdrop: well under a pixel of disparity


def test_motorway_vehicles_move_in_the_picture():
    world = StereoWorld("motorway", seed=2)
    moving = [q for q in world.quads if np.any(q.velocity)]
    assert {float(np.sign(q.velocity[2])) for q in moving} == {-1.0, 1.0}  # both directions
    pose = world.world_pose(0.0)
    still = world.draw(pose, 0.0), world.draw(pose, 0.0)
    np.testing.assert_array_equal(*still)
    assert np.any(world.draw(pose, 0.5) != still[0])  # the camera stood still: only vehicles moved


def _shift_px(a, b):
    """Horizontal shift (px) of image ``b`` against ``a`` (phase correlation, sub-pixel)."""
    import cv2

    (dx, _), _ = cv2.phaseCorrelate(a.astype(np.float64), b.astype(np.float64))
    return dx


def test_camera_faults_bias_the_disparity_and_change_the_exposure():
    clean = StereoWorld("road", seed=2, noise_dn=0.0)
    assert np.all(clean._gains == 1.0)  # the easy road keeps a perfect camera
    biased = StereoWorld("road", seed=2, noise_dn=0.0, disparity_bias_px=0.5)
    left, right = clean.render_index(4)
    left_b, right_b = biased.render_index(4)
    np.testing.assert_array_equal(left, left_b)  # only the right camera is off
    assert _shift_px(right, right_b) == pytest.approx(0.5, abs=0.1)  # right image moved right
    exposed = StereoWorld("road", seed=2, noise_dn=0.0, exposure_step=0.05, right_gain_sd=0.03)
    gains = exposed._gains
    assert gains.shape == (exposed.frames, 2) and 0.01 < np.std(np.log(gains[:, 0])) < 0.2
    assert np.std(np.log(gains[:, 1] / gains[:, 0])) == pytest.approx(0.03, rel=0.5)
    ratio = exposed.render_index(7)[0].astype(float).mean() / clean.render_index(7)[0].astype(float).mean()
    assert ratio == pytest.approx(gains[7, 0], rel=0.02)  # the left image is brighter by its gain


def test_motorway_camera_has_kitti_faults():
    world = StereoWorld("motorway", seed=0, frames=4)
    assert world.params["disparity_bias_px"] > 0 and world.params["blur_px"] > 0
    assert world.params["exposure_step"] > 0 and world.params["noise_dn"] > 1.5
    small = StereoWorld("motorway", seed=0, frames=4, width=640, height=480, fx=359.0)
    assert small.params["blur_px"] == pytest.approx(world.params["blur_px"] / 2)  # same optics,
    assert small.params["disparity_bias_px"] == pytest.approx(world.params["disparity_bias_px"] / 2)
    assert small.params["noise_dn"] == world.params["noise_dn"]  # half the pixels

"""The live estimator on simulated stereo frames: the pole is still, then bumped."""

import numpy as np
import pytest

from appliance import config as config_module
from appliance.clock import RealClock
from appliance.errors import ConfigError, EstimatorError
from appliance.estimator import EstimatorContext, Status, estimator_class
from appliance.estimators.egomotion.estimator import MOTION_LABELS, Egomotion, EgomotionParams
from appliance.workers import Worker
from drivers.samples import StereoFrame
from simulator.stereo_world import StereoWorld

CONFIG = """
[site]
name = "t"
[loop]
rate_hz = 30.0
[devices.rig]
url = "sim://stereo?route=pole"
[estimators.egomotion]
stereo = "rig"
{extra}
"""


def frames(world, count):
    for index in range(count):
        left, right = world.render_index(index)
        yield StereoFrame(left, right, 1000.0 + index / world.fps, index + 1, world.calibration, "test")


def test_registered_and_configurable():
    assert estimator_class("egomotion") is Egomotion
    config = config_module.loads(CONFIG.format(extra="moved_deg = 1.0\nscaling = false"))
    assert config.estimators["egomotion"].params.moved_deg == 1.0
    with pytest.raises(ConfigError, match="still_px"):
        config_module.loads(CONFIG.format(extra="still_px = -1"))


def test_pole_bump_raises_camera_moved_until_reset():
    world = StereoWorld("pole", seed=2, bump_s=0.4)
    estimator = Egomotion(EgomotionParams(), EstimatorContext("ego", None, RealClock(), 30.0))
    results = [estimator.step({"stereo": frame}, frame.timestamp) for frame in frames(world, 22)]
    names = [MOTION_LABELS[r.values["motion"]] for r in results]
    assert names[0] == "start" and all(r.status == Status.VALID for r in results)
    bump = int(0.4 * world.fps)
    assert not any(r.values["camera_moved"] for r in results[:bump])
    assert all(r.values["camera_moved"] for r in results[bump + 3:])
    assert "still" in names[1:bump]
    last = results[-1].values
    truth = world.camera_pose(21)
    assert np.hypot(last["x_m"] - truth[0, 3], last["z_m"] - truth[2, 3]) < 0.01
    assert last["inliers"] > 50 and last["reprojection_px"] < 0.5
    assert last["translation_sigma_m"] > 0
    estimator.command("reset_origin", 1)
    left, right = world.render_index(21)
    again = estimator.step({"stereo": StereoFrame(left, right, 2000.0, 99, world.calibration)}, 2000.0)
    assert again.values["camera_moved"] == 0 and abs(again.values["x_m"]) < 0.005
    with pytest.raises(EstimatorError):
        estimator.command("unknown", 1)


def test_too_few_points_is_reported_lost():
    world = StereoWorld("lab", seed=0)
    estimator = Egomotion(EgomotionParams(), EstimatorContext("ego", None, RealClock(), 30.0))
    first = next(iter(frames(world, 1)))
    estimator.step({"stereo": first}, 0.0)
    blank = np.full_like(first.left, 128)
    result = estimator.step({"stereo": StereoFrame(blank, blank, 1.0, 2, world.calibration)}, 1.0)
    assert result.status == Status.NOT_VISIBLE and MOTION_LABELS[result.values["motion"]] == "lost"
    assert "lost" in result.message
    garbage = StereoFrame(first.left, np.zeros(1000, np.uint8), 2.0, 3, world.calibration)
    with pytest.raises(EstimatorError, match="do not form a pair"):
        estimator.step({"stereo": garbage}, 2.0)


def test_runs_in_a_thread_worker_unless_the_config_names_one():
    config = config_module.loads(CONFIG.format(extra=""))
    assert config.estimators["egomotion"].worker == "thread"
    inline = config_module.loads(CONFIG.format(extra='worker = "inline"'))
    assert inline.estimators["egomotion"].worker == "inline"
    with pytest.raises(ConfigError, match="background: unknown key"):  # its own thread is gone
        config_module.loads(CONFIG.format(extra="background = true"))


def test_steps_and_reset_origin_through_a_thread_worker():
    world = StereoWorld("pole", seed=2, bump_s=0.4)
    worker = Worker(Egomotion(EgomotionParams(), EstimatorContext("ego", None, RealClock(), 30.0)),
                    "thread")
    try:
        results = [worker.submit(worker.step, {"stereo": frame}, frame.timestamp).result(timeout=60)
                   for frame in frames(world, 22)]
        assert results[-1].values["camera_moved"] == 1  # the bump at 0.4 s
        worker.command("reset_origin", 1)  # idle: runs now
        left, right = world.render_index(21)
        pair = StereoFrame(left, right, 2000.0, 99, world.calibration)
        again = worker.submit(worker.step, {"stereo": pair}, 2000.0).result(timeout=60)
        assert again.values["camera_moved"] == 0 and abs(again.values["x_m"]) < 0.005
    finally:
        worker.close()

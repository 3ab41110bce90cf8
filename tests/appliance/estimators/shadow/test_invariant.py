import numpy as np

from appliance.estimators.shadow.invariant import calibrate_angle, calibrate_angle_spread, invariant_image
from simulator.surveillance import camera_rgb


def patches_under_daylight(temperatures):
    """A row of coloured patches per temperature, lit by a Planckian source (B, G, R)."""
    rng = np.random.default_rng(0)
    albedo = rng.uniform(0.15, 0.9, (12, 3))
    frames = []
    for t in temperatures:
        light = camera_rgb(t)
        light = light / light.max()
        patch = 230 * albedo * light
        frames.append(np.repeat(np.repeat(patch[None, :, :], 8, axis=0), 8, axis=1).astype(np.uint8))
    return frames


def test_calibrated_angle_makes_patches_invariant_to_colour_temperature():
    frames = patches_under_daylight([3000, 4000, 5500, 7000, 10000])
    angle, curve = calibrate_angle(frames, step_deg=1.0)
    assert curve[:, 1].min() < np.median(curve[:, 1])
    stack = np.stack([invariant_image(f, angle)[0, ::8] for f in frames])
    spread = stack.std(axis=0).mean()
    wrong = np.stack([invariant_image(f, angle + 90)[0, ::8] for f in frames]).std(axis=0).mean()
    assert spread < wrong / 3


def test_spread_calibration_is_near_the_narrow_band_angle():
    frames = patches_under_daylight([3000, 4000, 5500, 7000, 10000])
    angle, _ = calibrate_angle_spread(frames, block=8)
    e = -1.0 / np.array([460.0, 540.0, 610.0])  # B, G, R peaks of the simulated camera
    narrow = np.degrees(np.arctan(-(e[2] - e[1]) / (e[0] - e[1])))  # eq. 14
    assert abs(angle - narrow) < 3.0

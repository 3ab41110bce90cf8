import numpy as np
import pytest

from appliance.estimators.egomotion import robust, solver, twist
from appliance.estimators.egomotion.robust import RansacParams
from tests.appliance.estimators.egomotion.egomotion_synthetic import motion, observe, rig, scene


def lines(stereo, left, right):
    return (solver.observation_lines(stereo, 0, left), solver.observation_lines(stereo, 1, right))


def motion_error(estimated, truth):
    error = twist.invert(estimated) @ truth
    return float(np.linalg.norm(error[:3, 3])), twist.rotation_angle_deg(error)


@pytest.mark.parametrize("scaling", [False, True])
def test_exact_correspondences_give_the_motion(scaling):
    rng = np.random.default_rng(0)
    stereo, truth = rig(), motion()
    points = scene(rng, 30, 4.0, 60.0)
    moved = twist.transform_points(truth, points)
    left, right = stereo.project(0, moved), stereo.project(1, moved)
    solution = solver.solve(points, lines(stereo, left, right), scaling=scaling)
    np.testing.assert_allclose(solution.transform, truth, atol=1e-9)
    assert solution.rms_residual < 1e-9
    assert solution.iterations < 15


def test_noisy_correspondences_give_the_motion_with_a_covariance():
    rng = np.random.default_rng(1)
    stereo, truth = rig(), motion()
    points, left, right = observe(stereo, scene(rng, 200, 4.0, 40.0), truth, rng, 0.3)
    solution = solver.solve(points, lines(stereo, left, right), scaling=True)
    translation_error, rotation_error = motion_error(solution.transform, truth)
    assert translation_error < 0.03
    assert rotation_error < 0.05
    sigma = np.sqrt(np.diag(solution.covariance))
    assert np.all(sigma > 0) and np.all(sigma[:3] < 0.05) and np.all(sigma[3:] < 0.005)


def scaled_vs_unscaled(near, far, trials=12):
    """Mean image error (px) on held-out points of motions solved from 12 correspondences,
    as in the paper's experiment, without and with scaling."""
    stereo, truth = rig(), motion()
    errors = {False: [], True: []}
    for seed in range(trials):
        rng = np.random.default_rng(100 + seed)
        points, left, right = observe(stereo, scene(rng, 60, near, far), truth, rng, 0.5)
        use, test = np.arange(12), np.arange(12, 60)
        for scaling in (False, True):
            solution = solver.solve(points[use], lines(stereo, left[use], right[use]), scaling=scaling)
            moved = twist.transform_points(solution.transform, points[test])
            clean = twist.transform_points(truth, points[test])
            errors[scaling].append(np.mean(np.linalg.norm(stereo.project(0, moved)
                                                          - stereo.project(0, clean), axis=1)))
    return float(np.mean(errors[False])), float(np.mean(errors[True]))


def test_scaling_helps_with_large_depth_range_and_not_hurts_with_a_small_one():
    unscaled, scaled = scaled_vs_unscaled(3.0, 150.0)
    assert scaled < 0.8 * unscaled
    unscaled, scaled = scaled_vs_unscaled(4.0, 5.0)
    assert scaled < 1.05 * unscaled


def test_ransac_rejects_injected_outliers():
    rng = np.random.default_rng(2)
    stereo, truth = rig(), motion()
    points, left, right = observe(stereo, scene(rng, 150, 4.0, 50.0), truth, rng, 0.3)
    bad = rng.choice(150, 45, replace=False)
    left[bad] += rng.uniform(5, 60, (45, 2)) * rng.choice([-1, 1], (45, 2))
    right[bad] = left[bad] - rng.uniform(0, 50, (45, 1)) * [1, 0]
    estimate = robust.estimate(stereo, points, left, right, True, RansacParams(), rng)
    assert estimate is not None
    assert not estimate.inliers[bad].any()
    assert estimate.inliers.sum() > 0.75 * 105  # genuine points with large noise may fall out too
    translation_error, rotation_error = motion_error(estimate.transform, truth)
    assert translation_error < 0.03 and rotation_error < 0.05
    plain = solver.solve(points, lines(stereo, left, right))
    assert motion_error(plain.transform, truth)[0] > 3 * translation_error


def test_the_refinement_threshold_follows_the_inliers_errors():
    """Matches 1.2 px off pass the fixed 1.5 px threshold; with clean data around them (median
    error ~0.1 px) the refinement's 2.5-medians threshold (clipped at 1.0 px) drops them."""
    rng = np.random.default_rng(4)
    stereo, truth = rig(), motion()
    points, left, right = observe(stereo, scene(rng, 150, 4.0, 50.0), truth, rng, 0.05)
    off = rng.choice(150, 20, replace=False)
    left[off, 0] += 1.2
    right[off, 0] += 1.2
    fixed = robust.estimate(stereo, points, left, right, True, RansacParams(threshold_medians=0.0),
                            np.random.default_rng(0))
    adaptive = robust.estimate(stereo, points, left, right, True, RansacParams(threshold_medians=2.5),
                               np.random.default_rng(0))
    assert fixed is not None and adaptive is not None
    assert fixed.inliers[off].sum() >= 15
    assert adaptive.inliers[off].sum() <= 2
    assert adaptive.inlier_count >= 120
    assert motion_error(adaptive.transform, truth)[0] < motion_error(fixed.transform, truth)[0]


def test_ransac_gives_up_on_too_few_points():
    rng = np.random.default_rng(3)
    stereo = rig()
    points = scene(rng, 3, 4.0, 10.0)
    assert robust.estimate(stereo, points, points[:, :2], points[:, :2], True, RansacParams(), rng) is None


def test_covariance_is_consistent_with_the_errors_when_scaled():
    """Normalised estimation error squared (6 degrees of freedom, ideal mean 6) over 60 trials:
    with scaling the constraint weights match the image noise, without they do not."""
    stereo, truth = rig(), motion()
    nees = {True: [], False: []}
    for seed in range(60):
        rng = np.random.default_rng(1000 + seed)
        points, left, right = observe(stereo, scene(rng, 100, 4.0, 40.0), truth, rng, 0.3)
        for scaling in nees:
            solution = solver.solve(points, lines(stereo, left, right), scaling=scaling)
            error = twist.log(truth @ twist.invert(solution.transform))
            nees[scaling].append(float(error @ np.linalg.solve(solution.covariance, error)))
    assert 4.0 < np.mean(nees[True]) < 12.0
    assert np.mean(nees[False]) > 1.5 * np.mean(nees[True])


def test_the_motion_gate_keeps_a_vehicle_with_more_corners_from_winning():
    rng = np.random.default_rng(4)
    stereo, truth = rig(), motion()
    static = observe(stereo, scene(rng, 40, 5.0, 300.0), truth, rng, 0.2)
    alongside = twist.exp(np.array([0.0, 0.0, -0.2, 0.0, 0.0, 0.0]))  # a lorry overtaken slowly
    lorry = observe(stereo, scene(rng, 90, 4.0, 12.0), alongside, rng, 0.2)
    points, left, right = (np.vstack([a, b]) for a, b in zip(static, lorry, strict=True))
    prior = twist.exp(np.array([0.1, -0.02, -0.95, 0.005, 0.035, 0.003]))  # last frame's velocity
    params = RansacParams()
    free = robust.estimate(stereo, points, left, right, True, params, np.random.default_rng(0), prior)
    gated = robust.estimate(stereo, points, left, right, True, params, np.random.default_rng(0), prior,
                            gated=True)
    assert free is not None and gated is not None
    assert free.inliers[40:].mean() > 0.9  # ungated, the bigger group wins
    assert gated.inliers[:40].mean() > 0.9 and not gated.inliers[40:].any()
    np.testing.assert_allclose(gated.transform[:3, 3], truth[:3, 3], atol=0.05)
    assert robust.in_gate(np.stack([truth, alongside]), prior, params).tolist() == [True, False]


def test_triangulation_matches_opencv():
    import cv2

    stereo = rig()
    points = scene(np.random.default_rng(4), 50, 3.0, 200.0)
    left, right = stereo.project(0, points), stereo.project(1, points)
    h = cv2.triangulatePoints(stereo.p_left, stereo.p_right, left.T, right.T)
    assert np.allclose(stereo.triangulate(left, right), (h[:3] / h[3]).T, rtol=1e-7, atol=1e-7)
    assert np.allclose(stereo.triangulate(left, right), points, rtol=1e-7)


def test_depth_weights_follow_the_depth_uncertainty_across_the_new_ray():
    stereo = rig()
    forward = twist.exp(np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0]))  # points come 1 m closer
    points = np.array([[0.0, 0.0, 60.0], [0.0, 0.0, 8.0], [4.0, 0.0, 8.0], [8.0, 0.0, 8.0]])
    moved = twist.transform_points(forward, points)
    observed = lines(stereo, stereo.project(0, moved), stereo.project(1, moved))
    left, right = solver.depth_weights(points, observed, forward, stereo.baseline_m, 1.4)
    assert left[:2] == pytest.approx([1.0, 1.0], abs=1e-6)  # on the motion's axis: error along the ray
    assert 1.0 > left[2] > left[3]  # off the axis the depth error shows, the more the farther off
    assert right[0] < 0.9 and right[0] == pytest.approx(right[1], rel=0.25)  # seen across the
    # baseline, a depth error is a disparity error: about the same share at 8 and 60 m, scaled
    assert np.all(solver.depth_weights(points, observed, forward, stereo.baseline_m, 0.0)[0] == 1.0)


def test_weighted_solve_still_gives_the_exact_motion():
    rng = np.random.default_rng(0)
    stereo, truth = rig(), motion()
    points = scene(rng, 30, 4.0, 60.0)
    moved = twist.transform_points(truth, points)
    observed = lines(stereo, stereo.project(0, moved), stereo.project(1, moved))
    weights = solver.depth_weights(points, observed, truth, stereo.baseline_m, 1.4)
    solution = solver.solve(points, observed, scaling=True, weights=weights)
    np.testing.assert_allclose(solution.transform, truth, atol=1e-9)

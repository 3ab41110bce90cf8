import numpy as np
import pytest
from scipy.linalg import expm

from appliance.estimators.egomotion import twist


@pytest.mark.parametrize("seed", range(5))
def test_exp_matches_matrix_exponential_and_log_inverts(seed):
    rng = np.random.default_rng(seed)
    xi = np.concatenate([rng.normal(0, 2, 3), rng.normal(0, 0.8, 3)])
    transform = twist.exp(xi)
    np.testing.assert_allclose(transform, expm(twist.twist_matrix(xi)), atol=1e-10)
    np.testing.assert_allclose(twist.log(transform), xi, atol=1e-9)


def test_batch_and_small_angles_round_trip():
    rng = np.random.default_rng(1)
    xi = np.concatenate([rng.normal(0, 1, (20, 3)), rng.normal(0, 1e-10, (20, 3))], axis=1)
    xi[0] = 0.0
    np.testing.assert_allclose(twist.log(twist.exp(xi)), xi, atol=1e-12)
    transform = twist.exp(xi[3])
    np.testing.assert_allclose(twist.exp(twist.log(transform)), transform, atol=1e-12)


def test_screw_form_rotates_about_its_axis():
    q = np.array([1.0, 2.0, 0.0])
    xi = twist.screw_to_twist([0, 0, 1], q, lam=0.0, alpha=np.pi / 2)
    transform = twist.exp(xi)
    np.testing.assert_allclose(twist.transform_points(transform, q[None])[0], q, atol=1e-12)
    np.testing.assert_allclose(twist.rotation_angle_deg(transform), 90.0)
    np.testing.assert_allclose(twist.invert(transform) @ transform, np.eye(4), atol=1e-12)

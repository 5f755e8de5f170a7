import numpy as np
import pytest

from cvo_ros import geometry as g


def random_trajectory(rng, n):
    poses = np.zeros((n, 3))
    poses[:, :2] = np.cumsum(rng.normal(0, 0.3, (n, 2)), axis=0)
    poses[:, 2] = g.wrap_angle(np.cumsum(rng.normal(0, 0.6, n)))
    return poses


@pytest.mark.parametrize("seed", range(20))
def test_composing_displacements_gives_trajectory_back(seed):
    rng = np.random.default_rng(seed)
    poses = random_trajectory(rng, 50)
    rebuilt = g.integrate(g.displacements(poses), start=poses[0])
    np.testing.assert_allclose(rebuilt[:, :2], poses[:, :2], atol=1e-9)
    np.testing.assert_allclose(g.wrap_angle(rebuilt[:, 2] - poses[:, 2]), 0.0, atol=1e-9)


@pytest.mark.parametrize("seed", range(10))
def test_inverse_undoes_and_relative_inverts(seed):
    rng = np.random.default_rng(seed)
    a, b = random_trajectory(rng, 2)
    d = g.relative(a, b)
    np.testing.assert_allclose(g.compose(a, d), b, atol=1e-9)
    np.testing.assert_allclose(g.compose(g.compose(a, d), g.inverse(d)), a, atol=1e-9)
    np.testing.assert_allclose(g.relative(b, a), g.inverse(d), atol=1e-9)


def test_forward_step_in_rotated_frame():
    a = np.array([1.0, 2.0, np.pi / 2])  # facing +y in map
    b = np.array([1.0, 2.25, np.pi / 2 + 0.1])
    np.testing.assert_allclose(g.relative(a, b), [0.25, 0.0, 0.1], atol=1e-12)


def test_habitat_mapping_round_trip_and_sign():
    # Habitat: -z is forward, +x is right. A forward step of 0.25 is dz = -0.25.
    np.testing.assert_allclose(g.habitat_to_rep103([-0.25, 0.1, 0.3]), [0.25, -0.1, 0.3])
    d = np.random.default_rng(0).normal(size=(7, 3))
    np.testing.assert_allclose(g.rep103_to_habitat(g.habitat_to_rep103(d)), d)


def test_quaternion_yaw_round_trip():
    yaw = np.linspace(-3.1, 3.1, 13)
    q = g.yaw_to_quaternion(yaw)
    np.testing.assert_allclose(g.quaternion_to_yaw(*q.T), yaw, atol=1e-12)


def test_bad_shape_is_rejected():
    with pytest.raises(ValueError, match="shape"):
        g.relative(np.zeros(2), np.zeros(2))


def test_planar_covariance_leaves_the_unobserved_axes_unknown():
    cov = g.planar_covariance([0.01, 0.04, 0.09])
    assert cov.shape == (6, 6) and np.count_nonzero(cov - np.diag(np.diag(cov))) == 0
    assert np.diag(cov).tolist() == [0.01, 0.04, g.UNKNOWN_VARIANCE, g.UNKNOWN_VARIANCE, g.UNKNOWN_VARIANCE, 0.09]


def test_planar_covariance_marks_unknown_axes_and_keeps_correlations():
    from cvo_ros.geometry import UNKNOWN_VARIANCE, planar_covariance

    cov = np.array([[4.0, 1.0, 0.5], [1.0, 9.0, 0.0], [0.5, 0.0, 1.0]]) * 1e-4
    out = planar_covariance(cov)
    assert out.shape == (6, 6) and np.allclose(out, out.T)
    np.testing.assert_allclose(out[np.ix_([0, 1, 5], [0, 1, 5])], cov)
    assert (np.diag(out)[2:5] == UNKNOWN_VARIANCE).all()
    unknown = planar_covariance([1e-4, np.inf, 1e-4])
    assert unknown[1, 1] == UNKNOWN_VARIANCE and unknown[0, 1] == 0.0 and np.isfinite(unknown).all()


def test_composed_covariance_matches_sampling():
    from cvo_ros.geometry import compose, compose_covariance

    rng = np.random.default_rng(0)
    pose, delta = np.array([1.0, 2.0, 0.7]), np.array([0.25, 0.02, 0.1])
    cp, cd = np.diag([1e-4, 2e-4, 3e-4]), np.diag([4e-4, 1e-4, 2e-4])
    poses = pose + rng.multivariate_normal(np.zeros(3), cp, 20000)
    deltas = delta + rng.multivariate_normal(np.zeros(3), cd, 20000)
    sampled = np.cov(compose(poses, deltas).T)
    np.testing.assert_allclose(compose_covariance(pose, delta, cp, cd), sampled, rtol=0.1, atol=2e-6)

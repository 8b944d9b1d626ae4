import numpy as np
import pytest
from scipy.stats import multivariate_normal

from emp_core.ds.mixture import GaussianMixture
from emp_core.exceptions import InvalidInputError


def random_mixture(rng, K=4, d=3):
    mu = rng.normal(size=(K, d))
    A = rng.normal(size=(K, d, d))
    cov = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(d)
    pri = rng.random(K) + 0.1
    return GaussianMixture(pri / pri.sum(), mu, cov)


def test_posterior_matches_scipy_and_is_finite_far_away():
    rng = np.random.default_rng(0)
    g = random_mixture(rng)
    X = rng.normal(size=(20, 3))
    ref = np.stack([g.priors[k] * multivariate_normal(g.means[k], g.covariances[k]).pdf(X)
                    for k in range(g.n_components)], axis=1)
    ref /= ref.sum(axis=1, keepdims=True)
    assert np.allclose(g.posterior(X), ref, atol=1e-12)
    far = g.posterior(np.full((1, 3), 1e4))
    assert np.all(np.isfinite(far)) and far.sum() == pytest.approx(1.0)
    assert np.allclose(g.posterior_one(X[0]), ref[0], atol=1e-12)


def test_arrays_copied_and_read_only():
    rng = np.random.default_rng(1)
    mu = rng.normal(size=(2, 3))
    cov = np.stack([np.eye(3)] * 2)
    g = GaussianMixture(np.array([0.5, 0.5]), mu, cov)
    mu[0, 0] = 99.0
    assert g.means[0, 0] != 99.0
    with pytest.raises(ValueError):
        g.means[0, 0] = 1.0
    g2 = GaussianMixture.from_dict(g.to_dict())
    assert np.allclose(g2.covariances, g.covariances)


def test_bad_mixtures_rejected():
    eye = np.stack([np.eye(2)] * 2)
    with pytest.raises(InvalidInputError, match="priors summing to 1"):
        GaussianMixture(np.array([0.5, 0.6]), np.zeros((2, 2)), eye)
    with pytest.raises(InvalidInputError, match="positive definite"):
        GaussianMixture(np.array([0.5, 0.5]), np.zeros((2, 2)), np.stack([np.eye(2), -np.eye(2)]))
    with pytest.raises(InvalidInputError, match="finite"):
        GaussianMixture(np.array([0.5, 0.5]), np.array([[np.nan, 0], [0, 0]]), eye)
    with pytest.raises(InvalidInputError, match="shape"):
        GaussianMixture(np.array([1.0]), np.zeros((1, 2)), np.eye(2))
    g = GaussianMixture(np.array([0.5, 0.5]), np.zeros((2, 2)), eye)
    with pytest.raises(InvalidInputError, match="shape \\(N, 2\\)"):
        g.posterior(np.zeros((3, 3)))


def _stored(g):
    return [g.priors, g.means, g.covariances, g._log_norm, g._chol, g._chol_inv, g._chol_inv_t, g._c]


def test_trusted_constructor_stores_what_the_public_one_does():
    rng = np.random.default_rng(2)
    ref = random_mixture(rng, K=5)
    S = rng.normal(size=(5, 3, 3))
    mu = ref.means @ S[0].T + 0.3
    cov = S @ ref.covariances @ np.swapaxes(S, 1, 2)  # not exactly symmetric
    pub = GaussianMixture(ref.priors, mu, cov)
    fast = GaussianMixture._trusted(ref.priors, mu.copy(), cov)
    for a, b in zip(_stored(pub), _stored(fast), strict=True):
        np.testing.assert_array_equal(a, b)
        assert not b.flags.writeable
    np.testing.assert_array_equal(fast._chol, np.linalg.cholesky(fast.covariances))
    with pytest.raises(InvalidInputError, match="finite mixture means"):
        GaussianMixture._trusted(ref.priors, np.full_like(mu, np.nan), cov)
    with pytest.raises(InvalidInputError, match="finite mixture covariances"):
        GaussianMixture._trusted(ref.priors, mu.copy(), np.full_like(cov, np.inf))
    with pytest.raises(InvalidInputError, match="positive definite"):
        GaussianMixture._trusted(ref.priors, mu.copy(), -cov)


@pytest.mark.parametrize("K", [1, 3, 12])
def test_stacked_posterior_equals_the_posterior(K):
    rng = np.random.default_rng(K)
    g = random_mixture(rng, K=K)
    # points near and far (1e3 sigma) from the Gaussians, offset from the origin
    X = 0.5 + np.concatenate([rng.normal(size=(200, 3)), 1e3 * rng.normal(size=(5, 3))])
    ref = g.posterior(X)
    got = g._posterior_stacked(X)
    assert got.shape == ref.shape
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-11)
    np.testing.assert_allclose(got.sum(axis=1), 1.0, rtol=0, atol=1e-14)
    assert np.isfinite(got).all()


@pytest.mark.parametrize("d", [1, 2, 3, 7, 9])
def test_log_joint_sums_like_numpy(d):
    # the squared Mahalanobis norms are added plane by plane (d < 8): bit for bit the
    # reduction numpy does
    rng = np.random.default_rng(d)
    g = random_mixture(rng, K=5, d=d)
    X = rng.normal(size=(40, d)) * 3.0
    z = (X[None] - g.means[:, None]) @ g._chol_inv_t
    ref = np.ascontiguousarray(np.sum(z * z, axis=2).T) * -0.5 + g._log_norm
    np.testing.assert_array_equal(g.log_joint(X), ref)

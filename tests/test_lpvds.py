"""Tests of emp_core.ds.lpvds: the LpvDs value object and fit_lpvds."""

from __future__ import annotations

import numpy as np
import pytest

import emp_core.ds.lpvds as lpvds_module
from emp_core.ds.lpvds import LpvDs, fit_lpvds
from emp_core.ds.mixture import GaussianMixture
from emp_core.exceptions import CertificateError, InvalidInputError


def spiral_demo_3d(n: int = 400):
    t = np.linspace(0.0, 4.0, n)
    r = 0.3 * np.exp(-0.7 * t)
    X = np.stack([r * np.cos(2.0 * t), r * np.sin(2.0 * t), 0.2 * np.exp(-t)], axis=1) + np.array(
        [0.5, 0.0, 0.3]
    )
    V = np.gradient(X, t, axis=0)
    return X, V


def time_split_mixture(X, K):
    """Mixture of K contiguous time segments (a stand-in for clustering)."""
    lab = np.minimum((np.arange(len(X)) * K) // len(X), K - 1)
    d = X.shape[1]
    means = np.stack([X[lab == k].mean(axis=0) for k in range(K)])
    covs = np.stack([np.cov(X[lab == k].T) + 1e-4 * np.eye(d) for k in range(K)])
    return GaussianMixture(np.bincount(lab) / len(X), means, covs), lab


def fitted_3d(p_method="gmm"):
    X, V = spiral_demo_3d()
    mix, lab = time_split_mixture(X, 6)
    return fit_lpvds(X, V, mix, p_method=p_method, labels=lab), X, V


def test_lyapunov_decreases_at_random_states():
    rng = np.random.default_rng(0)
    for p_method in ("gmm", "convex"):
        ds, X, _ = fitted_3d(p_method)
        assert np.all(ds.lmi_max_eigenvalues() <= -1e-2)
        lo, hi = X.min(axis=0) - 0.5, X.max(axis=0) + 0.5
        for x in rng.uniform(lo, hi, size=(300, 3)):
            e = x - ds.attractor
            assert ds.lyapunov_derivative(x) <= -1e-2 * (e @ e) * (1 - 1e-9)
            assert ds.lyapunov(x) > 0.0
        assert ds.lyapunov(ds.attractor) == 0.0
        np.testing.assert_allclose(ds.velocity(ds.attractor), 0.0, atol=1e-15)


def test_velocity_forms_agree_and_derivative_matches_finite_differences():
    ds, X, _ = fitted_3d()
    pts = X[::37] + 0.01
    Vb = ds.velocities(pts)
    for p, v in zip(pts, Vb, strict=True):
        np.testing.assert_allclose(ds.velocity(p), v, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(ds._velocity(p), v, rtol=1e-12, atol=1e-15)
        h = 1e-6
        fd = (ds.lyapunov(p + h * v) - ds.lyapunov(p - h * v)) / (2 * h)
        assert ds.lyapunov_derivative(p) == pytest.approx(fd, rel=1e-5, abs=1e-12)


def test_rollout_from_a_real_lasa_demo_converges(datasets_dir):
    from emp_core.data.datasets import load_lasa
    from emp_core.ds.gmm import fit_damm

    for name in ("CShape", "Sshape"):
        demo = load_lasa(name, datasets_dir)[2]
        X = np.asarray(demo.positions)
        V = np.asarray(demo.meta["velocities"])
        cl = fit_damm(X, V)
        for p_method in ("gmm", "convex", "baseline"):
            ds = fit_lpvds(X, V, cl.mixture, labels=cl.labels, p_method=p_method)
            traj = ds.rollout(X[0], dt=0.01, n_steps=4000)
            assert np.all(np.isfinite(traj))
            span = np.ptp(X, axis=0).max()
            assert np.linalg.norm(traj[-1] - ds.attractor) < 1e-3 * span
            # the rollout follows the demonstration: every demo point is near the rollout path
            dist = np.min(np.linalg.norm(X[::25, None, :] - traj[None, ::5, :], axis=2), axis=1)
            assert np.median(dist) < 0.1 * span


def test_rollout_3d_converges_and_stops_at_tol():
    ds, X, _ = fitted_3d()
    traj = ds.rollout(X[0], dt=0.01, n_steps=5000, tol=1e-4)
    assert np.linalg.norm(traj[-1] - ds.attractor) <= 1e-4
    assert len(traj) < 5001


def test_value_object_checks_and_read_only():
    ds, _, _ = fitted_3d()
    with pytest.raises(ValueError):
        ds.A[0, 0, 0] = 1.0
    mix = ds.mixture
    with pytest.raises(InvalidInputError, match="A with shape"):
        LpvDs(mixture=mix, A=np.zeros((2, 3, 3)), attractor=ds.attractor, P=ds.P)
    with pytest.raises(InvalidInputError, match="attractor with shape"):
        LpvDs(mixture=mix, A=ds.A, attractor=np.zeros(2), P=ds.P)
    with pytest.raises(InvalidInputError, match="positive definite P"):
        LpvDs(mixture=mix, A=ds.A, attractor=ds.attractor, P=-np.eye(3))
    with pytest.raises(InvalidInputError, match="symmetric P"):
        LpvDs(mixture=mix, A=ds.A, attractor=ds.attractor, P=np.triu(np.ones((3, 3))))
    with pytest.raises(InvalidInputError, match="finite A"):
        LpvDs(mixture=mix, A=np.full_like(ds.A, np.nan), attractor=ds.attractor, P=ds.P)
    with pytest.raises(InvalidInputError, match="position with shape"):
        ds.velocity(np.zeros(2))
    with pytest.raises(InvalidInputError, match="finite position"):
        ds.velocity(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(InvalidInputError, match="positions with shape"):
        ds.velocities(np.zeros(3))
    again = LpvDs.from_dict(ds.to_dict())
    pts = np.random.default_rng(1).normal(size=(20, 3))
    np.testing.assert_allclose(again.velocities(pts), ds.velocities(pts), rtol=1e-12)


def test_trusted_constructor_stores_what_the_public_one_does():
    ds, _, _ = fitted_3d()
    P = np.array(ds.P)
    P[0, 1] += 1e-15 * abs(P[0, 1])  # symmetric to rounding: symmetrised by both
    pub = LpvDs(mixture=ds.mixture, A=ds.A, attractor=ds.attractor, P=P)
    A, att = np.array(ds.A), np.array(ds.attractor)
    fast = LpvDs._trusted(ds.mixture, A, att, P)
    for nm in ("A", "attractor", "P", "_A_flat"):
        np.testing.assert_array_equal(getattr(pub, nm), getattr(fast, nm), err_msg=nm)
        assert not getattr(fast, nm).flags.writeable, nm
    assert fast.mixture is ds.mixture
    A[0, 0, 0] = 99.0  # copies: the caller's arrays stay the caller's
    assert fast.A[0, 0, 0] != 99.0 and A.flags.writeable


def test_fit_lpvds_bad_inputs():
    X, V = spiral_demo_3d()
    mix, lab = time_split_mixture(X, 4)
    with pytest.raises(InvalidInputError, match="p_method"):
        fit_lpvds(X, V, mix, p_method="sos")
    with pytest.raises(InvalidInputError, match="labels in 0..3"):
        fit_lpvds(X, V, mix, labels=lab + 1)
    with pytest.raises(InvalidInputError, match="integer labels"):
        fit_lpvds(X, V, mix, labels=lab.astype(float))
    with pytest.raises(InvalidInputError, match="positions with shape"):
        fit_lpvds(X[:, :2], V[:, :2], mix)
    with pytest.raises(InvalidInputError, match="velocities with shape"):
        fit_lpvds(X, V[:-1], mix)
    with pytest.raises(InvalidInputError, match="attractor"):
        fit_lpvds(X, V, mix, attractor=[0.0, 1.0])
    with pytest.raises(InvalidInputError, match="GaussianMixture"):
        fit_lpvds(X, V, {"means": mix.means})


def test_fit_lpvds_refuses_an_uncertified_result(monkeypatch):
    X, V = spiral_demo_3d()
    mix, lab = time_split_mixture(X, 4)

    def unstable(*args, **kwargs):
        return np.tile(np.eye(3), (4, 1, 1))

    monkeypatch.setattr(lpvds_module, "fit_lpv_matrices", unstable)
    with pytest.raises(CertificateError, match="fails its LMI"):
        fit_lpvds(X, V, mix, labels=lab)


def test_fit_lpvds_does_not_mutate_inputs():
    X, V = spiral_demo_3d()
    mix, lab = time_split_mixture(X, 5)
    X0, V0, lab0 = X.copy(), V.copy(), lab.copy()
    att = X[-1].copy()
    ds = fit_lpvds(X, V, mix, attractor=att, labels=lab, p_method="convex")
    np.testing.assert_array_equal(X, X0)
    np.testing.assert_array_equal(V, V0)
    np.testing.assert_array_equal(lab, lab0)
    att[0] += 1.0
    assert ds.attractor[0] != att[0]


def test_fit_is_equivariant_under_rigid_motions():
    """Rotating and translating the data rotates P and A_k: P' = R P R^T, A_k' = R A_k R^T."""
    from emp_core.geometry.rotations import matrix_from_quaternion

    X, V = spiral_demo_3d()
    mix, lab = time_split_mixture(X, 5)
    rng = np.random.default_rng(2)
    for p_method in ("gmm", "convex"):
        ds = fit_lpvds(X, V, mix, labels=lab, p_method=p_method)
        q = rng.normal(size=4)
        R = matrix_from_quaternion(q / np.linalg.norm(q))
        t = rng.normal(size=3)
        mix2 = GaussianMixture(
            mix.priors, mix.means @ R.T + t, R[None] @ mix.covariances @ R.T[None]
        )
        ds2 = fit_lpvds(X @ R.T + t, V @ R.T, mix2, labels=lab, p_method=p_method)
        np.testing.assert_allclose(ds2.P, R @ ds.P @ R.T, atol=1e-5)
        np.testing.assert_allclose(
            ds2.A, R[None] @ ds.A @ R.T[None], atol=1e-3 * np.abs(ds.A).max()
        )
        np.testing.assert_allclose(ds2.attractor, R @ ds.attractor + t, atol=1e-12)


def _nearly_still_segment(seed: int):
    """8 mm of motion in 2 s seen through 0.3 mm of tracker noise (a cup tilted in place)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 2.0, 0.01)
    s = t / t[-1]
    m = 10 * s**3 - 15 * s**4 + 6 * s**5
    x = np.array([0.5, -0.3, 0.3]) + np.outer(m, [0.006, 0.003, -0.004])
    x = x + 3e-4 * rng.normal(size=x.shape)
    v = np.gradient(x, t, axis=0)
    labels = np.minimum((3 * s).astype(int), 2)
    means = np.stack([x[labels == k].mean(axis=0) for k in range(3)])
    covs = np.stack([np.cov(x[labels == k].T) + 1e-6 * np.eye(3) for k in range(3)])
    mix = GaussianMixture(priors=np.bincount(labels) / len(t), means=means, covariances=covs)
    return x, v, mix, labels


@pytest.mark.parametrize("seed", [0, 3])
def test_rate_prior_removes_the_noise_spiral_of_a_nearly_still_segment(seed):
    x, v, mix, labels = _nearly_still_segment(seed)
    plain = fit_lpvds(x, v, mix, attractor=x[-1], labels=labels, prior_scale=0.0)
    ds = fit_lpvds(x, v, mix, attractor=x[-1], labels=labels)
    eig_plain = np.concatenate([np.linalg.eigvals(A) for A in plain.A])
    eig = np.concatenate([np.linalg.eigvals(A) for A in ds.A])
    assert np.abs(eig_plain.imag).max() > 5.0  # measured 13.2, 13.7 [1/s]: a spiral
    assert np.abs(eig.imag).max() < 0.5 and (-eig.real).min() > 0.3  # measured 0.05-0.07, 0.48-0.57

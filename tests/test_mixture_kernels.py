"""The compiled mixture / certificate kernels equal the numpy code up to rounding."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from emp_core.ds import ipm_kernels, mixture_kernels
from emp_core.ds.certificate import certify
from emp_core.ds.lpvds import LpvDs
from emp_core.ds.mixture import GaussianMixture
from emp_core.ds.policy import Se3Policy
from emp_core.ds.quaternion_ds import QuaternionDs

pytestmark = pytest.mark.skipif(not mixture_kernels.AVAILABLE, reason="numba not available")


def _mixture(rng: np.random.Generator, K: int, scale: float = 0.1) -> GaussianMixture:
    A = scale * rng.normal(size=(K, 3, 3))
    pri = rng.random(K) + 0.1
    return GaussianMixture(
        pri / pri.sum(), rng.normal(size=(K, 3)), A @ np.swapaxes(A, 1, 2) + 1e-3 * np.eye(3)
    )


def _stable(rng: np.random.Generator, K: int) -> np.ndarray:
    return -np.eye(3) * rng.uniform(1.0, 3.0, size=(K, 1, 1)) + 0.2 * rng.normal(size=(K, 3, 3))


def _policy(rng: np.random.Generator, K: int) -> Se3Policy:
    B = rng.normal(size=(3, 3))
    P = B @ B.T + np.eye(3)
    P /= np.trace(P)
    pos = LpvDs(mixture=_mixture(rng, K), A=_stable(rng, K), attractor=rng.normal(size=3), P=P)
    ori = QuaternionDs(
        mixture=_mixture(rng, K, 0.05), A=_stable(rng, K), attractor=np.array([0.0, 0.0, 0.0, 1.0])
    )
    return Se3Policy(position=pos, orientation=ori, orientation_dt=0.01)


def test_the_log_floor_is_the_mixtures():
    # (the mixture's private constant, read here only to pin the copy)
    from emp_core.ds import mixture

    assert mixture_kernels.LOG_FLOOR == mixture._LOG_FLOOR


@pytest.mark.parametrize("K", [1, 4, 12, 20])
def test_posteriors_equal_the_mixtures(K):
    rng = np.random.default_rng(K)
    g = _mixture(rng, K)
    # near points, far points (the log floor: 1e3 sigma) and a non-contiguous view
    X = np.concatenate([g.means[rng.integers(0, K, 300)] + 0.1 * rng.normal(size=(300, 3)),
                        1e3 * rng.normal(size=(5, 3))])  # fmt: skip
    got = mixture_kernels.posteriors(g, X)
    np.testing.assert_allclose(got, g._posterior_unchecked(X), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(got.sum(axis=1), 1.0, rtol=1e-14)
    Xv = np.asfortranarray(X)[::2]
    np.testing.assert_allclose(
        mixture_kernels.posteriors(g, Xv), g._posterior_unchecked(np.array(Xv)), rtol=1e-12,
        atol=1e-14,
    )  # fmt: skip
    with pytest.raises(RuntimeError, match="3-D only"):
        mixture_kernels.posteriors(
            GaussianMixture(np.ones(2) / 2, np.zeros((2, 2)), np.stack([np.eye(2)] * 2)),
            np.zeros((3, 2)),
        )


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_certificate_equals_the_numpy_certificate(seed):
    rng = np.random.default_rng(seed)
    policy = _policy(rng, 3 + 3 * seed)
    got = certify(policy, n_samples=400, seed=seed)
    with ipm_kernels.numpy_only():
        ref = certify(policy, n_samples=400, seed=seed)
    assert got.ok == ref.ok and got.failures == ref.failures
    for nm in ("position_lmi", "orientation_lmi", "position_vdot_max", "orientation_vdot_max",
               "position_rate", "orientation_rate"):  # fmt: skip
        np.testing.assert_allclose(getattr(got, nm), getattr(ref, nm), rtol=1e-11, err_msg=nm)


def test_certificate_failures_are_the_numpy_ones():
    rng = np.random.default_rng(5)
    policy = _policy(rng, 4)
    pos = policy.position
    A = np.array(pos.A)
    A[1] = -A[1]  # unstable: the LMI, the rate and the sampled Vdot fail
    cases = [
        replace(policy, position=LpvDs(mixture=pos.mixture, A=A, attractor=pos.attractor, P=pos.P)),
        # a P that is not positive definite: the rates are nan
        replace(policy, position=LpvDs._trusted(pos.mixture, pos.A, pos.attractor, -pos.P)),
    ]  # fmt: skip
    for bad in cases:
        got = certify(bad, n_samples=400)
        with ipm_kernels.numpy_only():
            ref = certify(bad, n_samples=400)
        assert not got.ok
        assert [f.split(" (")[0][:40] for f in got.failures] == [
            f.split(" (")[0][:40] for f in ref.failures
        ]
        np.testing.assert_allclose(got.position_vdot_max, ref.position_vdot_max, rtol=1e-11)
        np.testing.assert_allclose(got.orientation_vdot_max, ref.orientation_vdot_max, rtol=1e-11)


def test_sampled_vdot_is_nan_on_nan_and_minus_inf_without_points_off_the_attractor():
    rng = np.random.default_rng(7)
    policy = _policy(rng, 3)
    pos = policy.position
    draws = (np.zeros(8, dtype=np.int64), np.zeros((8, 3)), np.zeros((2, 3)))
    # every point on a mean that is the attractor: none off it
    mix = GaussianMixture(np.ones(3) / 3, np.tile(pos.attractor, (3, 1)), pos.mixture.covariances)
    assert mixture_kernels.sampled_vdot_max(mix, pos.A, pos.P, pos.attractor, draws, 0.0) == -np.inf
    A = np.array(pos.A)
    A[0, 0, 0] = np.nan
    draws = (rng.integers(0, 3, 40), rng.uniform(-3, 3, (40, 3)), rng.normal(size=(10, 3)))
    assert np.isnan(
        mixture_kernels.sampled_vdot_max(pos.mixture, A, pos.P, pos.attractor, draws, 0.0)
    )


def test_compiled_and_numpy_certificates_switch_with_numpy_only():
    assert mixture_kernels.use_kernels()
    with ipm_kernels.numpy_only():
        assert not mixture_kernels.use_kernels()


def test_a_numba_that_cannot_compile_leaves_the_numpy_code_with_a_warning(monkeypatch):
    from emp_core.adapt import edit_kernels

    for mod in (mixture_kernels, edit_kernels):

        def broken():
            raise TypeError("an internal changed")

        monkeypatch.setattr(mod, "_compile", broken)
        with pytest.warns(RuntimeWarning, match="numpy .* used"):
            assert mod._compile_or_fall_back() is None

"""The stacked computations of an elastic update equal the one-at-a-time ones, bit for bit.

``ChainPair`` (both chains of an update edited as one set of array operations),
``GaussianMixture._trusted_many`` (the moved mixtures' tables together),
``GaussianMixture._posteriors_stacked`` (both scheduling weights normalised together) and the
certificate's single eigenvalue call (its rates against the generalised eigenvalues).
These are the numpy implementations: the module runs inside ``ipm_kernels.numpy_only()``
(the compiled versions the update uses by default, :mod:`emp_core.adapt.edit_kernels` and
:mod:`emp_core.ds.mixture_kernels`, are equal to them up to rounding:
``tests/test_edit_kernels.py``, ``tests/test_mixture_kernels.py``).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from emp_core.adapt.laplacian import (
    ChainEditor,
    ChainPair,
    transform_mixture_impl,
    transform_mixtures_impl,
)
from emp_core.ds import ipm_kernels
from emp_core.ds.mixture import GaussianMixture
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import matrix_from_quaternion, quaternion_from_rotvec


@pytest.fixture(autouse=True)
def _numpy_paths():
    """The numpy implementations (bit for bit claims are theirs)."""
    with ipm_kernels.numpy_only():
        yield


def _quat(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return quaternion_from_rotvec(axis * rng.uniform(0.0, max_angle))


def _chain(rng: np.random.Generator, K: int, scale: float) -> np.ndarray:
    steps = scale * (np.array([1.0, 0.3, 0.0]) + 0.5 * rng.normal(size=(K, 3)))
    return np.vstack([np.zeros(3), np.cumsum(steps, axis=0)]) + rng.normal(size=3)


def _mixture(rng: np.random.Generator, K: int) -> GaussianMixture:
    A = rng.normal(size=(K, 3, 3))
    pri = rng.random(K) + 0.1
    return GaussianMixture(
        pri / pri.sum(), rng.normal(size=(K, 3)), A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(3)
    )


def _assert_edits_equal(got, ref) -> None:
    for nm in ("nodes", "node_rotations", "segment_rotations", "segment_maps"):
        np.testing.assert_array_equal(getattr(got, nm), getattr(ref, nm), err_msg=nm)
    assert got.shape_error == ref.shape_error


@pytest.mark.parametrize(
    ("K", "blocks", "refine"),
    [(2, (1, 1), 0), (3, (1, 1), 0), (5, (1, 2), 0), (12, (2, 3), 0), (12, (1, 1), 0), (6, (1, 1), 2)],
)
def test_chain_pair_edits_like_its_two_editors(K, blocks, refine):
    rng = np.random.default_rng(K + 10 * refine)
    for trial in range(5):
        a = ChainEditor(
            _chain(rng, K, 0.1), start_segments=blocks[0], end_segments=blocks[1],
            refine_iterations=refine,
        )  # fmt: skip
        b = ChainEditor(
            _chain(rng, K, 0.05), start_segments=blocks[0], end_segments=blocks[1],
            refine_iterations=refine,
        )  # fmt: skip
        pair = ChainPair(a, b)
        # the last trial: no rotation at all (the interpolation's special case)
        qs = _quat(rng, np.pi) if trial < 4 else np.array([0.0, 0.0, 0.0, 1.0])
        qe = _quat(rng, np.pi) if trial < 4 else np.array([0.0, 0.0, 0.0, 1.0])
        Rs, Re = matrix_from_quaternion(qs), matrix_from_quaternion(qe)
        anchors_a = a.rigid_end_anchors(rng.normal(size=3), Rs, rng.normal(size=3), Re)
        anchors_b = (
            rng.normal(size=(a.start_fixed.size, 3)),
            rng.normal(size=(a.end_fixed.size, 3)),
        )
        got_a, got_b = pair.edit(anchors_a, anchors_b, Rs, Re, qs, qe)
        _assert_edits_equal(got_a, a.edit(*anchors_a, Rs, Re, qs, qe))
        _assert_edits_equal(got_b, b.edit(*anchors_b, Rs, Re, qs, qe))
        # rigid_end_anchors are edit_rigid_ends' anchors
        start, end = rng.normal(size=3), rng.normal(size=3)
        _assert_edits_equal(
            a.edit(*a.rigid_end_anchors(start, Rs, end, Re), Rs, Re, qs, qe),
            a.edit_rigid_ends(start, Rs, end, Re, qs, qe),
        )


def _stored(g: GaussianMixture) -> list[np.ndarray]:
    return [g.priors, g.means, g.covariances, g._log_norm, g._chol, g._chol_inv, g._chol_inv_t, g._c]


@pytest.mark.parametrize("K", [1, 4, 12])
def test_trusted_many_stores_what_trusted_does(K):
    rng = np.random.default_rng(K)
    mixes = [_mixture(rng, K) for _ in range(3)]
    S = rng.normal(size=(3, K, 3, 3))
    means = [m.means @ S[i, 0].T + 0.2 for i, m in enumerate(mixes)]
    covs = [S[i] @ m.covariances @ np.swapaxes(S[i], 1, 2) for i, m in enumerate(mixes)]
    got = GaussianMixture._trusted_many(
        [m.priors for m in mixes], [mu.copy() for mu in means], covs
    )
    for g, m, mu, cov in zip(got, mixes, means, covs, strict=True):
        ref = GaussianMixture._trusted(m.priors, mu.copy(), cov)
        for x, y in zip(_stored(g), _stored(ref), strict=True):
            assert x.shape == y.shape
            np.testing.assert_array_equal(x, y)
            assert not x.flags.writeable
        X = rng.normal(size=(50, 3))
        np.testing.assert_array_equal(g._posterior_stacked(X), ref._posterior_stacked(X))
        np.testing.assert_array_equal(g.posterior(X), ref.posterior(X))


def test_trusted_many_raises_what_trusted_raises_first():
    rng = np.random.default_rng(3)
    a, b = _mixture(rng, 4), _mixture(rng, 4)
    pri = [a.priors, b.priors]
    # a's covariances not positive definite, b's means not finite: a's error first
    with pytest.raises(InvalidInputError, match="positive definite"):
        GaussianMixture._trusted_many(
            pri, [a.means.copy(), np.full((4, 3), np.nan)], [-a.covariances, b.covariances]
        )
    with pytest.raises(InvalidInputError, match="finite mixture covariances"):
        GaussianMixture._trusted_many(
            pri, [a.means.copy(), b.means.copy()], [a.covariances, np.full((4, 3, 3), np.inf)]
        )
    with pytest.raises(InvalidInputError, match="positive definite"):
        GaussianMixture._trusted_many(
            pri, [a.means.copy(), b.means.copy()], [a.covariances, -b.covariances]
        )


def test_transform_mixtures_equals_one_at_a_time():
    rng = np.random.default_rng(5)
    K = 6
    items = []
    for _ in range(2):
        old, new = _chain(rng, K, 0.1), _chain(rng, K, 0.1)
        items.append((_mixture(rng, K), old, new, rng.normal(size=(K, 3, 3))))
    for got, it in zip(transform_mixtures_impl(tuple(items)), items, strict=True):
        ref = transform_mixture_impl(*it)
        for x, y in zip(_stored(got), _stored(ref), strict=True):
            np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("K", [2, 12])
def test_posteriors_stacked_equal_each_posterior(K):
    rng = np.random.default_rng(K)
    a, b = _mixture(rng, K), _mixture(rng, K)
    # near and far (1e3 sigma: the log floor) points, different counts
    Xa = np.concatenate([rng.normal(size=(300, 3)), 1e3 * rng.normal(size=(4, 3))])
    Xb = rng.normal(size=(17, 3))
    ga, gb = GaussianMixture._posteriors_stacked((a, b), (Xa, Xb))
    np.testing.assert_array_equal(ga, a._posterior_stacked(Xa))
    np.testing.assert_array_equal(gb, b._posterior_stacked(Xb))


def test_certificate_rates_are_the_generalised_eigenvalues():
    # the rates now come from the certificate's single eigenvalue call
    from emp_core.ds.certificate import certify
    from emp_core.ds.lpvds import LpvDs
    from emp_core.ds.policy import Se3Policy
    from emp_core.ds.quaternion_ds import QuaternionDs

    rng = np.random.default_rng(7)
    K = 4
    mix_x, mix_z = _mixture(rng, K), _mixture(rng, K)
    A = -np.eye(3) * rng.uniform(1.0, 3.0, size=(K, 1, 1)) + 0.1 * rng.normal(size=(K, 3, 3))
    Az = -np.eye(3) * rng.uniform(1.0, 3.0, size=(K, 1, 1)) + 0.1 * rng.normal(size=(K, 3, 3))
    B = rng.normal(size=(3, 3))
    P = B @ B.T + np.eye(3)
    P /= np.trace(P)
    pos = LpvDs(mixture=mix_x, A=A, attractor=np.zeros(3), P=P)
    ori = QuaternionDs(mixture=mix_z, A=Az, attractor=np.array([0.0, 0.0, 0.0, 1.0]))
    rep = certify(Se3Policy(position=pos, orientation=ori, orientation_dt=0.01), n_samples=40)
    # alpha = min_k min generalised eigenvalue of (-(A^T P + P A) / 2, P)
    want = min(
        scipy.linalg.eigh(-0.5 * (a.T @ P + P @ a), P, eigvals_only=True)[0] for a in A
    )
    want_z = min(np.linalg.eigvalsh(-0.5 * (a + a.T))[0] for a in Az)
    assert rep.position_rate == pytest.approx(want, rel=1e-10)
    assert rep.orientation_rate == pytest.approx(want_z, rel=1e-10)
    PA = P @ A
    np.testing.assert_array_equal(
        rep.position_lmi, np.linalg.eigvalsh(PA + np.swapaxes(PA, 1, 2))[:, -1]
    )

"""The compiled point moves of the elastic edit equal the numpy code up to rounding."""

from __future__ import annotations

import numpy as np
import pytest

from emp_core.adapt import edit_kernels
from emp_core.adapt.laplacian import (
    ChainEditor,
    ChainPair,
    blend_segment_maps,
    transform_mixtures_impl,
)
from emp_core.adapt.samples import TimeDerivative
from emp_core.ds import ipm_kernels
from emp_core.ds.mixture import GaussianMixture
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.riemannian import quaternions_from_chart_impl
from emp_core.geometry.rotations import matrix_from_quaternion, quaternion_from_rotvec

pytestmark = pytest.mark.skipif(not edit_kernels.AVAILABLE, reason="numba not available")

_FIELDS = ("priors", "means", "covariances", "_log_norm", "_chol", "_chol_inv", "_chol_inv_t", "_c")


def _quat(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    axis = rng.normal(size=3)
    return quaternion_from_rotvec(axis / np.linalg.norm(axis) * rng.uniform(0.0, max_angle))


def _chain(rng: np.random.Generator, K: int, scale: float) -> np.ndarray:
    steps = scale * (np.array([1.0, 0.3, 0.0]) + 0.5 * rng.normal(size=(K, 3)))
    return np.vstack([np.zeros(3), np.cumsum(steps, axis=0)]) + rng.normal(size=3)


def _mixture(rng: np.random.Generator, K: int) -> GaussianMixture:
    A = rng.normal(size=(K, 3, 3))
    pri = rng.random(K) + 0.1
    return GaussianMixture(
        pri / pri.sum(), rng.normal(size=(K, 3)), A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(3)
    )


@pytest.mark.parametrize("K", [2, 5, 12])
def test_blend_equals_numpy(K):
    rng = np.random.default_rng(K)
    X = rng.normal(size=(200, 3))
    W = rng.random((200, K))
    W /= W.sum(axis=1, keepdims=True)
    old, new = _chain(rng, K, 0.1), _chain(rng, K, 0.1)
    S = rng.normal(size=(K, 3, 3))
    got = edit_kernels.blend_segment_maps(X, W, old, new, S)
    np.testing.assert_allclose(got, blend_segment_maps(X, W, old, new, S), rtol=1e-13, atol=1e-14)
    # read-only and non-contiguous inputs (copied as needed), the input left alone
    Xr = np.asfortranarray(X)
    Xr.setflags(write=False)
    np.testing.assert_allclose(edit_kernels.blend_segment_maps(Xr, W, old, new, S), got, rtol=1e-15)


@pytest.mark.parametrize(
    ("K", "blocks"), [(2, (1, 1)), (3, (1, 1)), (5, (1, 2)), (12, (2, 3)), (12, (1, 1))]
)
def test_chain_pair_compiled_equals_numpy(K, blocks):
    rng = np.random.default_rng(K + 100 * blocks[1])
    for trial in range(6):
        a = ChainEditor(_chain(rng, K, 0.1), start_segments=blocks[0], end_segments=blocks[1])
        b = ChainEditor(_chain(rng, K, 0.05), start_segments=blocks[0], end_segments=blocks[1])
        pair = ChainPair(a, b)
        # the last trials: no rotation (the interpolation's special case), a half turn
        qs = _quat(rng, np.pi) if trial < 4 else np.array([0.0, 0.0, 0.0, 1.0])
        qe = _quat(rng, np.pi) if trial < 4 else np.array([0.0, 0.0, 0.0, 1.0])
        if trial == 5:
            qe = np.array([0.0, 0.0, 1.0, 0.0])
        Rs, Re = matrix_from_quaternion(qs), matrix_from_quaternion(qe)
        anchors_a = a.rigid_end_anchors(rng.normal(size=3), Rs, rng.normal(size=3), Re)
        anchors_b = (
            rng.normal(size=(a.start_fixed.size, 3)),
            rng.normal(size=(a.end_fixed.size, 3)),
        )
        got = pair.edit(anchors_a, anchors_b, Rs, Re, qs, qe)
        with ipm_kernels.numpy_only():
            ref = pair.edit(anchors_a, anchors_b, Rs, Re, qs, qe)
        for g, r in zip(got, ref, strict=True):
            for nm in ("nodes", "node_rotations", "segment_rotations", "segment_maps"):
                np.testing.assert_allclose(
                    getattr(g, nm), getattr(r, nm), rtol=1e-12, atol=1e-13, err_msg=nm
                )
            assert g.shape_error == pytest.approx(r.shape_error, rel=1e-9, abs=1e-15)


def test_chain_pair_compiled_handles_short_and_reversed_segments():
    rng = np.random.default_rng(3)
    a = ChainEditor(_chain(rng, 6, 0.1))
    b = ChainEditor(_chain(rng, 6, 0.1))
    pair = ChainPair(a, b)
    q = np.array([0.0, 0.0, 0.0, 1.0])
    R = np.eye(3)
    # end anchors on the start anchors (zero-length edits) and a chain turned back on itself
    for anchors_b in (
        (b.nodes[b.start_fixed], b.nodes[b.start_fixed][[0]].repeat(b.end_fixed.size, axis=0)),
        (b.nodes[b.start_fixed], 2 * b.nodes[0] - b.nodes[b.end_fixed]),
    ):
        anchors_a = a.rigid_end_anchors(a.nodes[0], R, a.nodes[-1], R)
        got = pair.edit(anchors_a, anchors_b, R, R, q, q)
        with ipm_kernels.numpy_only():
            ref = pair.edit(anchors_a, anchors_b, R, R, q, q)
        for g, r in zip(got, ref, strict=True):
            np.testing.assert_allclose(g.segment_maps, r.segment_maps, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(g.nodes, r.nodes, rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("K", [1, 4, 12])
def test_moved_mixtures_equal_numpy(K):
    rng = np.random.default_rng(K)
    items = tuple(
        (_mixture(rng, K), _chain(rng, K, 0.1), _chain(rng, K, 0.1), rng.normal(size=(K, 3, 3)))
        for _ in range(2)
    )
    got = transform_mixtures_impl(items)
    with ipm_kernels.numpy_only():
        ref = transform_mixtures_impl(items)
    for g, r in zip(got, ref, strict=True):
        for nm in _FIELDS:
            x, y = getattr(g, nm), getattr(r, nm)
            assert x.shape == y.shape and not x.flags.writeable
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12, err_msg=nm)
        X = rng.normal(size=(40, 3))
        np.testing.assert_allclose(g.posterior(X), r.posterior(X), rtol=1e-10, atol=1e-14)


def test_moved_mixtures_raise_what_numpy_raises():
    rng = np.random.default_rng(4)
    m = _mixture(rng, 3)
    old, new = _chain(rng, 3, 0.1), _chain(rng, 3, 0.1)
    S = rng.normal(size=(3, 3, 3))
    cases = [
        ((m, old, np.full_like(new, np.nan), S), "finite mixture means"),
        ((m, old, new, np.full_like(S, np.inf)), "finite mixture"),
        ((m, old, new, np.zeros_like(S)), "positive definite"),
    ]
    for item, msg in cases:
        with pytest.raises(InvalidInputError, match=msg):
            transform_mixtures_impl((item,))
        with (
            ipm_kernels.numpy_only(),
            np.errstate(invalid="ignore"),
            pytest.raises(InvalidInputError, match=msg),
        ):
            transform_mixtures_impl((item,))


def test_joint_distances_equal_the_quaternion_formulas():
    rng = np.random.default_rng(6)
    K = 7
    P_old, P_new = _chain(rng, K, 0.1), _chain(rng, K, 0.1)
    Z_old, Z_new = 0.3 * rng.normal(size=(2, K + 1, 3))
    att, x_t = rng.normal(size=(2, 3))
    q_t = _quat(rng, np.pi)
    R_e = matrix_from_quaternion(_quat(rng, np.pi))
    jd, ed, ang = edit_kernels.joint_distances(P_old, P_new, att, x_t, R_e, Z_old, Z_new)
    j = slice(1, -1)
    np.testing.assert_allclose(jd, np.linalg.norm(P_new[j] - P_old[j], axis=1), rtol=1e-14)
    rigid = (P_old[j] - att) @ R_e.T + x_t
    np.testing.assert_allclose(ed, np.linalg.norm(P_new[j] - rigid, axis=1), rtol=1e-13)
    q1 = quaternions_from_chart_impl(q_t, Z_old[j] @ R_e.T)
    q2 = quaternions_from_chart_impl(q_t, Z_new[j])
    want = 2.0 * np.arccos(np.minimum(np.abs((q1 * q2).sum(axis=1)), 1.0))
    np.testing.assert_allclose(ang, want, rtol=1e-9, atol=1e-7)  # (acos near 1: ~1e-8 rad)


@pytest.mark.parametrize("times", ["uniform", "uneven", "two"])
def test_time_derivative_compiled_equals_numpy_bit_for_bit(times):
    # TimeDerivative's compiled loop: the numpy formulas element by element, the same values
    rng = np.random.default_rng(len(times))
    if times == "uniform":
        t = 0.01 * np.arange(50)
    elif times == "uneven":
        t = np.cumsum(rng.uniform(0.004, 0.03, 60))
    else:
        t = np.array([0.0, 0.02])
    F = rng.normal(size=(t.shape[0], 3))
    td = TimeDerivative(t)
    got = td(F)
    with ipm_kernels.numpy_only():
        ref = td(F)
    np.testing.assert_array_equal(got, ref)
    np.testing.assert_array_equal(got, np.gradient(F, t, axis=0))
    # a Fortran-ordered array: the same values; float32 samples keep the numpy code (and dtype)
    np.testing.assert_array_equal(td(np.asfortranarray(F)), ref)
    assert td(F.astype(np.float32)).dtype == np.float32

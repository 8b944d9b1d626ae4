"""Tests of the chain geometry of the elastic policy (emp_core.adapt.laplacian)."""

from __future__ import annotations

import numpy as np
import pytest

from emp_core.adapt.laplacian import (
    ChainEditor,
    apply_segment_maps,
    arc_length_parameters,
    chain_nodes,
    interpolate_rotations,
    joints_from_mixture,
    path_laplacian,
    rotation_between,
    segment_maps,
    transform_mixture,
)
from emp_core.ds.mixture import GaussianMixture
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import (
    matrix_from_quaternion,
    quat_conjugate,
    quat_multiply,
    quaternion_from_rotvec,
    rotvec_from_quaternion,
)

KS = (2, 3, 4, 8, 20)


def _rot(rng: np.random.Generator, max_angle: float = np.pi) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return matrix_from_quaternion(quaternion_from_rotvec(axis * rng.uniform(0.0, max_angle)))


def _random_chain(rng: np.random.Generator, K: int) -> np.ndarray:
    # a smooth-ish curve with random bends, 0.05..0.15 m per segment
    steps = np.cumsum(rng.normal(scale=0.4, size=(K, 3)), axis=0) + [1.0, 0.0, 0.0]
    steps *= rng.uniform(0.05, 0.15, size=(K, 1)) / np.linalg.norm(steps, axis=1, keepdims=True)
    return np.vstack([np.zeros(3), np.cumsum(steps, axis=0)]) + rng.normal(size=3)


def _random_mixture(rng: np.random.Generator, K: int, d: int = 3) -> GaussianMixture:
    mu = np.cumsum(rng.normal(size=(K, d)), axis=0)
    M = rng.normal(size=(K, d, d))
    cov = M @ np.swapaxes(M, 1, 2) + 0.1 * np.eye(d)
    pri = rng.uniform(0.5, 1.5, size=K)
    return GaussianMixture(pri / pri.sum(), mu, cov)


def test_joints_are_the_product_of_neighbouring_gaussians():
    rng = np.random.default_rng(0)
    for K in (2, 5):
        m = _random_mixture(rng, K)
        beta = joints_from_mixture(m)
        assert beta.shape == (K - 1, 3)
        for k in range(K - 1):
            Ia = np.linalg.inv(m.covariances[k])
            Ib = np.linalg.inv(m.covariances[k + 1])
            St = np.linalg.inv(Ia + Ib)
            ref = St @ (Ia @ m.means[k] + Ib @ m.means[k + 1])
            np.testing.assert_allclose(beta[k], ref, rtol=0, atol=1e-10)
    one = GaussianMixture(np.ones(1), np.zeros((1, 3)), np.eye(3)[None])
    assert joints_from_mixture(one).shape == (0, 3)


def test_chain_nodes_and_checks():
    m = _random_mixture(np.random.default_rng(1), 4)
    nodes = chain_nodes(m, np.zeros(3), np.ones(3))
    assert nodes.shape == (5, 3)
    np.testing.assert_array_equal(nodes[0], np.zeros(3))
    np.testing.assert_array_equal(nodes[-1], np.ones(3))
    with pytest.raises(InvalidInputError, match="start and attractor with shape"):
        chain_nodes(m, np.zeros(2), np.ones(3))


def test_path_laplacian_is_symmetric_with_zero_row_sums():
    for n in (2, 3, 7):
        L = path_laplacian(n)
        np.testing.assert_array_equal(L, L.T)
        np.testing.assert_array_equal(L.sum(axis=1), np.zeros(n))
        # positive semidefinite with a one-dimensional kernel (constants)
        w = np.linalg.eigvalsh(L)
        assert w[0] > -1e-12 and w[1] > 1e-6
    with pytest.raises(InvalidInputError, match="at least 2 nodes"):
        path_laplacian(1)


def test_arc_length_parameters():
    s = arc_length_parameters(np.array([[0.0, 0, 0], [1, 0, 0], [1, 3, 0]]))
    np.testing.assert_allclose(s, [0.0, 0.25, 1.0], atol=1e-15)
    np.testing.assert_allclose(arc_length_parameters(np.zeros((3, 3))), [0.0, 0.5, 1.0])


def test_rotation_interpolation_and_alignment():
    rng = np.random.default_rng(2)
    for _ in range(20):
        Ra, Rb = _rot(rng), _rot(rng)
        R = interpolate_rotations(Ra, Rb, np.array([0.0, 0.5, 1.0]))
        np.testing.assert_allclose(R[0], Ra, atol=1e-12)
        np.testing.assert_allclose(R[2], Rb, atol=1e-12)
        # the midpoint is equidistant (geodesic) from both ends
        da = np.arccos(np.clip((np.trace(R[1].T @ Ra) - 1) / 2, -1, 1))
        db = np.arccos(np.clip((np.trace(R[1].T @ Rb) - 1) / 2, -1, 1))
        assert abs(da - db) < 1e-6
        a, b = rng.normal(size=3), rng.normal(size=3)
        a /= np.linalg.norm(a)
        b /= np.linalg.norm(b)
        Q = rotation_between(a, b)
        np.testing.assert_allclose(Q @ a, b, atol=1e-12)
        np.testing.assert_allclose(Q.T @ Q, np.eye(3), atol=1e-12)
        assert np.linalg.det(Q) == pytest.approx(1.0, abs=1e-12)
    # antiparallel and identical vectors
    a = np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(rotation_between(a, -a) @ a, -a, atol=1e-12)
    assert np.linalg.det(rotation_between(a, -a)) == pytest.approx(1.0)
    np.testing.assert_allclose(rotation_between(a, a), np.eye(3), atol=1e-15)


def test_closed_form_slerp_matches_the_quaternion_helpers():
    """The hot-path slerp (Rodrigues on floats) equals qs * exp(s log(qs^-1 qe)) through
    the rotation helpers, shorter arc included (q and -q, identity, near-identity, pi)."""
    from emp_core.adapt.laplacian import _interpolate_quaternions

    def reference(qs, qe, s):
        r = rotvec_from_quaternion(quat_multiply(quat_conjugate(qs), qe))
        q = quat_multiply(qs[None, :], quaternion_from_rotvec(s[:, None] * r[None, :]))
        return matrix_from_quaternion(q)

    rng = np.random.default_rng(7)

    def unit(v):
        return v / np.linalg.norm(v)

    q0 = unit(rng.normal(size=4))
    pairs = [(unit(rng.normal(size=4)), unit(rng.normal(size=4))) for _ in range(100)]
    pairs += [
        (q0, q0),
        (q0, -q0),
        (q0, unit(q0 + 1e-9 * rng.normal(size=4))),
        (np.array([0.0, 0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0])),  # half turn
    ]
    s = np.concatenate([np.linspace(0.0, 1.0, 21), [0.37, 0.999]])
    for qs, qe in pairs:
        np.testing.assert_allclose(
            _interpolate_quaternions(qs, qe, s), reference(qs, qe, s), atol=1e-13
        )


@pytest.mark.parametrize("K", KS)
@pytest.mark.parametrize("refine", [0, 2])
def test_rigid_motion_of_both_ends_moves_the_chain_rigidly(K, refine):
    rng = np.random.default_rng(10 + K)
    X = _random_chain(rng, K)
    editor = ChainEditor(X, refine_iterations=refine)
    for _ in range(5):
        R = _rot(rng)
        t = rng.normal(size=3)
        Y = X @ R.T + t
        e = editor.edit_rigid_ends(Y[0], R, Y[-1], R)
        np.testing.assert_allclose(e.nodes, Y, rtol=0, atol=1e-12)
        assert e.shape_error < 1e-12
        np.testing.assert_allclose(e.segment_maps, np.broadcast_to(R, (K, 3, 3)), atol=1e-10)


@pytest.mark.parametrize("K", KS)
def test_edit_holds_its_constraints_and_is_the_least_squares_solution(K):
    rng = np.random.default_rng(20 + K)
    X = _random_chain(rng, K)
    X_copy = X.copy()
    editor = ChainEditor(X)
    L = path_laplacian(K + 1)
    for _ in range(10):
        Rs, Re = _rot(rng, np.pi / 2), _rot(rng, np.pi / 2)
        start = X[0] + rng.uniform(-0.3, 0.3, size=3)
        end = X[-1] + rng.uniform(-0.3, 0.3, size=3)
        e = editor.edit_rigid_ends(start, Rs, end, Re)
        Y = e.nodes
        np.testing.assert_allclose(Y[0], start, atol=1e-14)
        np.testing.assert_allclose(Y[-1], end, atol=1e-14)
        # last segment rigid in the end frame (always), first in the start frame (K >= 3)
        np.testing.assert_allclose(Y[-2] - Y[-1], Re @ (X[-2] - X[-1]), atol=1e-12)
        if K >= 3:
            np.testing.assert_allclose(Y[1] - Y[0], Rs @ (X[1] - X[0]), atol=1e-12)
        # optimality: perturbing any free node increases the Laplacian residual
        target = np.einsum("nij,nj->ni", e.node_rotations, L @ X)
        base = np.linalg.norm(L @ Y - target)
        assert e.shape_error == pytest.approx(base / np.linalg.norm(L @ X), rel=1e-9)
        for i in range(2, K - 1):
            for _ in range(3):
                Yp = Y.copy()
                Yp[i] += 1e-4 * rng.normal(size=3)
                assert np.linalg.norm(L @ Yp - target) > base
        # node rotations: the geodesic interpolation from Rs to Re
        np.testing.assert_allclose(e.node_rotations[0], Rs, atol=1e-12)
        np.testing.assert_allclose(e.node_rotations[-1], Re, atol=1e-12)
    np.testing.assert_array_equal(X, X_copy)  # caller's array untouched
    assert not editor.nodes.flags.writeable


def test_k2_gives_priority_to_the_end_frame():
    X = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0.05, 0]])
    editor = ChainEditor(X)
    Rs = _rot(np.random.default_rng(3), 1.0)
    Re = np.eye(3)
    e = editor.edit_rigid_ends([0.0, 0.2, 0.0], Rs, X[-1], Re)
    np.testing.assert_allclose(e.nodes[1], X[1], atol=1e-15)
    np.testing.assert_allclose(e.nodes[0], [0.0, 0.2, 0.0], atol=1e-15)
    # the first segment map still takes p_0 -> p'_0 and p_1 -> p'_1
    d_new = e.segment_maps[0] @ (X[1] - X[0])
    np.testing.assert_allclose(d_new, e.nodes[1] - e.nodes[0], atol=1e-12)


@pytest.mark.parametrize("K", (2, 6))
def test_segment_maps_and_mixture_transform(K):
    rng = np.random.default_rng(30 + K)
    X = _random_chain(rng, K)
    editor = ChainEditor(X)
    e = editor.edit_rigid_ends(
        X[0] + [0.2, -0.1, 0.05], _rot(rng, 1.0), X[-1] + [0.0, 0.1, 0.0], _rot(rng, 1.0)
    )
    S = e.segment_maps
    old, new = np.diff(X, axis=0), np.diff(e.nodes, axis=0)
    np.testing.assert_allclose(np.einsum("kij,kj->ki", S, old), new, atol=1e-12)
    for k in range(K):
        # S_k = R_k (I + (s - 1) u u^T): polar factor is a rotation, stretch only along u
        u = old[k] / np.linalg.norm(old[k])
        s = np.linalg.norm(new[k]) / np.linalg.norm(old[k])
        Rk = S[k] @ np.linalg.inv(np.eye(3) + (s - 1.0) * np.outer(u, u))
        np.testing.assert_allclose(Rk.T @ Rk, np.eye(3), atol=1e-10)
        assert np.linalg.det(Rk) == pytest.approx(1.0, abs=1e-10)
        # no gratuitous twist: R_k is the frame rotation up to the smallest re-alignment
        Fu = e.segment_rotations[k] @ u
        ang_seg = np.arccos(np.clip(Fu @ (new[k] / np.linalg.norm(new[k])), -1, 1))
        ang_tot = np.arccos(np.clip((np.trace(Rk @ e.segment_rotations[k].T) - 1) / 2, -1, 1))
        assert ang_tot == pytest.approx(ang_seg, abs=1e-6)
    # Gaussians placed on the chain follow the maps; covariances stay SPD
    mu = 0.5 * (X[:-1] + X[1:]) + rng.normal(scale=0.01, size=(K, 3))
    M = rng.normal(scale=0.02, size=(K, 3, 3))
    mix = GaussianMixture(np.full(K, 1.0 / K), mu, M @ np.swapaxes(M, 1, 2) + 1e-4 * np.eye(3))
    out = transform_mixture(mix, X, e.nodes, S)
    for k in range(K):
        np.testing.assert_allclose(out.means[k], e.nodes[k] + S[k] @ (mu[k] - X[k]), atol=1e-14)
        assert np.min(np.linalg.eigvalsh(out.covariances[k])) > 0.0
    # points and velocities: the joints map onto the new joints from both sides
    lab = np.arange(K)
    P_lo, _ = apply_segment_maps(X[:-1], lab, X, e.nodes, S)
    P_hi, V = apply_segment_maps(X[1:], lab, X, e.nodes, S, old)
    np.testing.assert_allclose(P_lo, e.nodes[:-1], atol=1e-12)
    np.testing.assert_allclose(P_hi, e.nodes[1:], atol=1e-12)
    np.testing.assert_allclose(V, new, atol=1e-12)


def test_degenerate_segment_is_only_rotated():
    X = np.array([[0.0, 0, 0], [0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]])
    R = _rot(np.random.default_rng(4), 1.0)
    S = segment_maps(X, X @ R.T, np.broadcast_to(R, (3, 3, 3)))
    np.testing.assert_allclose(S[0], R, atol=1e-12)
    assert np.all(np.isfinite(S))


def test_refinement_keeps_constraints_and_lowers_the_residual_on_a_stretch():
    rng = np.random.default_rng(5)
    X = _random_chain(rng, 10)
    plain = ChainEditor(X)
    refined = ChainEditor(X, refine_iterations=3)
    # pull the start far away without rotating: interior rotations must adapt
    start = X[0] + np.array([0.0, 0.4, 0.0])
    e0 = plain.edit_rigid_ends(start, np.eye(3), X[-1], np.eye(3))
    e1 = refined.edit_rigid_ends(start, np.eye(3), X[-1], np.eye(3))
    for e in (e0, e1):
        np.testing.assert_allclose(e.nodes[1] - e.nodes[0], X[1] - X[0], atol=1e-12)
        np.testing.assert_allclose(e.nodes[-2], X[-2], atol=1e-12)
    assert e1.shape_error <= e0.shape_error + 1e-12


def test_editor_input_checks():
    with pytest.raises(InvalidInputError, match=r"shape \(K\+1, 3\), K >= 2"):
        ChainEditor(np.zeros((2, 3)))
    with pytest.raises(InvalidInputError, match=r"shape \(K\+1, 3\)"):
        ChainEditor(np.zeros((4, 2)))
    with pytest.raises(InvalidInputError, match="finite chain nodes"):
        ChainEditor(np.full((4, 3), np.nan))
    with pytest.raises(InvalidInputError, match="refine_iterations >= 0"):
        ChainEditor(np.zeros((4, 3)), refine_iterations=-1)


@pytest.mark.parametrize("K,s,e", [(6, 2, 2), (6, 1, 3), (4, 3, 3), (3, 2, 2), (8, 1, 8)])
def test_rigid_blocks_at_both_ends(K, s, e):
    """Blocks of several segments follow their frame exactly; where they overlap, the end wins."""
    rng = np.random.default_rng(40 + K + s + e)
    X = _random_chain(rng, K)
    editor = ChainEditor(X, start_segments=s, end_segments=e)
    np.testing.assert_array_equal(editor.end_fixed, np.arange(K - e, K + 1))
    assert set(editor.start_fixed.tolist()).isdisjoint(editor.end_fixed.tolist())
    assert editor.start_fixed.size == (min(s, K - e - 1) + 1 if K - e >= 1 else 0)
    Rs, Re = _rot(rng, 1.0), _rot(rng, 1.0)
    start, end = X[0] + [0.1, 0.2, -0.1], X[-1] + [-0.2, 0.0, 0.1]
    ed = editor.edit_rigid_ends(start, Rs, end, Re)
    for i in editor.start_fixed:
        np.testing.assert_allclose(ed.nodes[i], start + Rs @ (X[i] - X[0]), atol=1e-12)
    for i in editor.end_fixed:
        np.testing.assert_allclose(ed.nodes[i], end + Re @ (X[i] - X[-1]), atol=1e-12)
    # segments inside a block are moved rigidly by that block's rotation
    for k in range(K):
        if k >= K - e:
            np.testing.assert_allclose(ed.segment_maps[k], Re, atol=1e-10)
        elif editor.start_fixed.size and k + 1 <= editor.start_fixed[-1]:
            np.testing.assert_allclose(ed.segment_maps[k], Rs, atol=1e-10)
    with pytest.raises(InvalidInputError, match="1 <= end_segments <= K"):
        ChainEditor(X, end_segments=0)
    with pytest.raises(InvalidInputError, match="1 <= start_segments <= K"):
        ChainEditor(X, start_segments=K + 1)

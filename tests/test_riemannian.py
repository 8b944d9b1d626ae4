"""Tests of emp_core.geometry.riemannian: log/exp, parallel transport, tangent basis, chart."""

from __future__ import annotations

import numpy as np
import pytest

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.riemannian import (
    chart_from_quaternions,
    exp_map,
    log_map,
    parallel_transport,
    quaternions_from_chart,
    tangent_basis,
)
from emp_core.geometry.rotations import quat_conjugate, quat_multiply, rotvec_from_quaternion


def _unit(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    q = rng.normal(size=(4,) if n is None else (n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _tangent(rng: np.random.Generator, p: np.ndarray, n: int | None = None) -> np.ndarray:
    v = rng.normal(size=(4,) if n is None else (n, 4))
    return v - np.multiply.outer(v @ p, p)


def test_log_exp_round_trip_random() -> None:
    rng = np.random.default_rng(0)
    for _ in range(300):
        p = _unit(rng)
        q = _unit(rng)
        if q @ p < -0.999:  # too close to the antipode for a tight tolerance
            continue
        v = log_map(p, q)
        np.testing.assert_allclose(exp_map(p, v), q, atol=1e-12)
        # the other way round, for tangent vectors shorter than pi
        w = _tangent(rng, p)
        w *= rng.uniform(0.0, np.pi - 1e-3) / np.linalg.norm(w)
        np.testing.assert_allclose(log_map(p, exp_map(p, w)), w, atol=1e-10)


def test_log_exp_batch_matches_single() -> None:
    rng = np.random.default_rng(1)
    p = _unit(rng)
    Q = _unit(rng, 20)
    V = log_map(p, Q)
    assert V.shape == (20, 4)
    for i in range(20):
        np.testing.assert_allclose(V[i], log_map(p, Q[i]), atol=1e-15)
    np.testing.assert_allclose(exp_map(p, V), Q, atol=1e-12)


def test_log_at_base_point_is_zero_and_exp_of_zero_is_identity() -> None:
    rng = np.random.default_rng(2)
    for _ in range(50):
        p = _unit(rng)
        v = log_map(p, p)
        assert np.all(np.isfinite(v))
        assert np.linalg.norm(v) < 1e-15
        np.testing.assert_allclose(exp_map(p, np.zeros(4)), p, atol=1e-15)
        # tiny steps are resolved (Taylor branch, no 0/0 and no loss of the direction)
        w = _tangent(rng, p)
        w *= 1e-11 / np.linalg.norm(w)
        np.testing.assert_allclose(
            log_map(p, exp_map(p, w)), w, rtol=0, atol=2e-15
        )  # ~ rounding of q


def test_antipodal_inputs_are_finite_and_documented() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        p = _unit(rng)
        v = log_map(p, -p)
        assert np.all(np.isfinite(v))
        assert abs(np.linalg.norm(v) - np.pi) < 1e-12
        assert abs(v @ p) < 1e-12
        np.testing.assert_allclose(v, np.pi * tangent_basis(p)[:, 0], atol=1e-12)
        # exp of the fallback lands on the antipode
        np.testing.assert_allclose(exp_map(p, v), -p, atol=1e-12)
        # the batch form handles a mix of antipodal and regular rows
        Q = np.stack([-p, p, _unit(rng)])
        V = log_map(p, Q)
        assert np.all(np.isfinite(V))
        np.testing.assert_allclose(V[0], v, atol=1e-12)
        # transport to the antipode is finite and an isometry
        X = _tangent(rng, p, 3)
        W = parallel_transport(p, -p, X)
        assert np.all(np.isfinite(W))
        np.testing.assert_allclose(W @ W.T, X @ X.T, atol=1e-10)
        # the chart folds -p onto p: coordinates of the antipode are zero
        np.testing.assert_allclose(chart_from_quaternions(p, (-p)[None]), 0.0, atol=1e-15)


def test_tangent_vectors_are_orthogonal_to_base() -> None:
    rng = np.random.default_rng(4)
    for _ in range(50):
        p = _unit(rng)
        V = log_map(p, _unit(rng, 10))
        assert np.max(np.abs(V @ p)) < 1e-14
        assert np.max(np.linalg.norm(V, axis=1)) <= np.pi + 1e-12


def test_tangent_basis_orthonormal_deterministic_smooth() -> None:
    rng = np.random.default_rng(5)
    e = np.eye(4)[:3]  # pure unit quaternions e_x, e_y, e_z (xyzw)
    for _ in range(50):
        p = _unit(rng)
        B = tangent_basis(p)
        assert B.shape == (4, 3)
        np.testing.assert_allclose(B.T @ B, np.eye(3), atol=1e-14)
        assert np.max(np.abs(p @ B)) < 1e-15
        # column i is the quaternion product e_i * p
        np.testing.assert_allclose(B, quat_multiply(e, p).T, atol=1e-15)
        np.testing.assert_array_equal(tangent_basis(p), B)
        np.testing.assert_allclose(tangent_basis(-p), -B, atol=0)
        # smooth: a small change of p changes the basis by as much (it is linear in p)
        dp = 1e-6 * rng.normal(size=4)
        p2 = (p + dp) / np.linalg.norm(p + dp)
        assert np.max(np.abs(tangent_basis(p2) - B)) < 4.0 * np.linalg.norm(p2 - p)


def test_parallel_transport_isometry_and_target_space() -> None:
    rng = np.random.default_rng(6)
    for _ in range(100):
        p = _unit(rng)
        q = _unit(rng)
        X = _tangent(rng, p, 5)
        W = parallel_transport(p, q, X)
        assert W.shape == (5, 4)
        assert np.max(np.abs(W @ q)) < 1e-12  # in T_q
        np.testing.assert_allclose(W @ W.T, X @ X.T, atol=1e-10)  # inner products kept
        if q @ p > -0.99:
            # inverse is the transport back; the geodesic direction maps to itself
            np.testing.assert_allclose(parallel_transport(q, p, W), X, atol=1e-10)
            np.testing.assert_allclose(
                parallel_transport(p, q, log_map(p, q)), -log_map(q, p), atol=1e-10
            )
        # single vector form agrees with the batch
        np.testing.assert_allclose(parallel_transport(p, q, X[0]), W[0], atol=1e-15)
    # p = q: identity
    p = _unit(rng)
    X = _tangent(rng, p, 3)
    np.testing.assert_allclose(parallel_transport(p, p, X), X, atol=1e-15)


def test_dlog_along_a_geodesic_is_the_transported_velocity() -> None:
    """FD check: d/dt log_p(g(t)) = PT_{g(t) -> p}(g'(t)) along a geodesic g from p."""
    rng = np.random.default_rng(7)
    h = 1e-6
    for _ in range(30):
        p = _unit(rng)
        v = _tangent(rng, p)
        v *= rng.uniform(0.2, 1.0) / np.linalg.norm(v)
        t0 = rng.uniform(0.1, 2.0)

        def g(t: float, p: np.ndarray = p, v: np.ndarray = v) -> np.ndarray:
            return exp_map(p, t * v)

        dlog = (log_map(p, g(t0 + h)) - log_map(p, g(t0 - h))) / (2 * h)
        g_dot = (g(t0 + h) - g(t0 - h)) / (2 * h)
        g_dot -= (g_dot @ g(t0)) * g(t0)  # FD velocity projected on T_g(t0)
        moved_back = parallel_transport(g(t0), p, g_dot)
        np.testing.assert_allclose(dlog, moved_back, atol=1e-7)
        np.testing.assert_allclose(dlog, v, atol=1e-7)


def test_dlog_at_the_base_point_is_the_curve_velocity() -> None:
    """FD check on a non-geodesic curve c(t) = exp_p(t a + t^2 b): d/dt log_p(c)|_0 = a."""
    rng = np.random.default_rng(8)
    h = 1e-6
    for _ in range(30):
        p = _unit(rng)
        a = _tangent(rng, p)
        b = _tangent(rng, p)
        dlog = (
            log_map(p, exp_map(p, h * a + h * h * b)) - log_map(p, exp_map(p, -h * a + h * h * b))
        ) / (2 * h)
        np.testing.assert_allclose(dlog, a, atol=1e-8)


def test_chart_round_trip_and_meaning() -> None:
    rng = np.random.default_rng(9)
    for _ in range(50):
        q_att = _unit(rng)
        Z = rng.normal(size=(20, 3))
        Z *= rng.uniform(0.0, np.pi / 2 - 1e-3, size=(20, 1)) / np.linalg.norm(
            Z, axis=1, keepdims=True
        )
        Q = quaternions_from_chart(q_att, Z)
        assert np.all(Q @ q_att > 0.0)
        np.testing.assert_allclose(chart_from_quaternions(q_att, Q), Z, atol=1e-10)
        # random signs do not matter (hemisphere choice, no data duplication)
        signs = rng.choice([-1.0, 1.0], size=(20, 1))
        np.testing.assert_allclose(chart_from_quaternions(q_att, signs * Q), Z, atol=1e-10)
        # z is half the world-frame rotation vector of q * q_att^-1
        half_rotvec = 0.5 * rotvec_from_quaternion(quat_multiply(signs * Q, quat_conjugate(q_att)))
        np.testing.assert_allclose(
            chart_from_quaternions(q_att, signs * Q), half_rotvec, atol=1e-10
        )
    # quaternion -> chart -> quaternion gives back the rotation
    q_att = _unit(rng)
    Q = _unit(rng, 100)
    back = quaternions_from_chart(q_att, chart_from_quaternions(q_att, Q))
    np.testing.assert_allclose(np.abs(np.sum(back * Q, axis=1)), 1.0, atol=1e-12)
    assert np.max(np.linalg.norm(chart_from_quaternions(q_att, Q), axis=1)) <= np.pi / 2 + 1e-12


def test_inputs_not_mutated() -> None:
    rng = np.random.default_rng(10)
    p = 2.0 * _unit(rng)  # not unit: normalised internally
    Q = _unit(rng, 4)
    p0, Q0 = p.copy(), Q.copy()
    V = _tangent(rng, p / np.linalg.norm(p), 4)
    V0 = V.copy()
    log_map(p, Q)
    exp_map(p, V)
    parallel_transport(p, Q[0], V)
    chart_from_quaternions(p, -Q)
    tangent_basis(p)
    np.testing.assert_array_equal(p, p0)
    np.testing.assert_array_equal(Q, Q0)
    np.testing.assert_array_equal(V, V0)


def test_bad_inputs_raise() -> None:
    p = np.array([0.0, 0.0, 0.0, 1.0])
    q = np.array([0.0, 0.0, 1.0, 0.0])
    with pytest.raises(InvalidInputError, match=r"shape \(4,\)"):
        log_map(np.ones(3), q)
    with pytest.raises(InvalidInputError, match="finite"):
        log_map(p, [np.nan, 0.0, 0.0, 1.0])
    with pytest.raises(InvalidInputError, match="non-zero"):
        log_map(p, np.zeros(4))
    with pytest.raises(InvalidInputError, match="non-zero"):
        tangent_basis(np.zeros(4))
    with pytest.raises(InvalidInputError, match=r"shape \(n, 4\)"):
        log_map(p, np.ones((2, 3)))
    with pytest.raises(InvalidInputError, match="tangent"):
        exp_map(p, [0.1, 0.0, 0.0, 0.5])
    with pytest.raises(InvalidInputError, match="tangent"):
        parallel_transport(p, q, [0.0, 0.0, 0.0, 1.0])
    with pytest.raises(InvalidInputError, match=r"shape \(4,\) or \(N, 4\)"):
        exp_map(p, np.zeros(3))
    with pytest.raises(InvalidInputError, match="finite"):
        exp_map(p, [np.inf, 0.0, 0.0, 0.0])
    with pytest.raises(InvalidInputError, match=r"shape \(n, 4\)"):
        chart_from_quaternions(p, q)  # single quaternion: the chart takes batches (N, 4)
    with pytest.raises(InvalidInputError, match=r"shape \(N, 3\)"):
        quaternions_from_chart(p, np.zeros(3))
    with pytest.raises(InvalidInputError, match="finite chart"):
        quaternions_from_chart(p, [[np.nan, 0.0, 0.0]])

"""Tests of emp_core.ds.lmi: certified least-squares fit of the LPV-DS matrices."""

from __future__ import annotations

import numpy as np
import pytest

from emp_core.ds.lmi import (
    fit_lpv_matrices,
    fit_lpv_matrices_batch,
    fit_lpv_matrices_cvxpy,
    lmi_max_eigenvalues,
    lpv_norms,
    lpv_objective,
)
from emp_core.ds.lmi import fit_lpv_matrices_batch_with_lmi as _fit_batch
from emp_core.exceptions import InvalidInputError


def random_problem(
    K: int, d: int, seed: int, N: int = 200, scale_A: float = 3.0, noise: float = 0.01
):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(N, d)) * 0.2
    centres = rng.normal(size=(K, d)) * 0.2
    lg = -np.sum((X[:, None, :] - centres[None]) ** 2, axis=2) / 0.02
    G = np.exp(lg - lg.max(axis=1, keepdims=True))
    G /= G.sum(axis=1, keepdims=True)
    A_true = rng.normal(size=(K, d, d)) * scale_A  # generally unstable: constraints bind
    V = np.einsum("nk,kij,nj->ni", G, A_true, X) + noise * rng.normal(size=(N, d))
    R = np.linalg.qr(rng.normal(size=(d, d)))[0]
    P = R @ np.diag(1.0 + 3.0 * rng.random(d)) @ R.T
    return X, V, G, P / np.trace(P)


def check_certified(A, P, eps, max_norm):
    assert np.all(np.isfinite(A))
    assert np.all(lmi_max_eigenvalues(A, P) <= -eps)
    assert np.all(lpv_norms(A, P) <= max_norm * (1.0 + 1e-6))


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("K", [1, 2, 20])
def test_result_is_certified(d, K):
    for seed, eps, max_norm in ((0, 1e-2, 20.0), (1, 0.5, 5.0)):
        X, V, G, P = random_problem(K, d, seed)
        for PP in (P, np.eye(d)):
            A = fit_lpv_matrices(X, V, G, PP, eps=eps, max_norm=max_norm)
            assert A.shape == (K, d, d)
            check_certified(A, PP, eps, max_norm)


def test_identity_p_gives_the_quaternion_ds_constraint():
    X, V, G, _ = random_problem(6, 3, seed=7, scale_A=6.0)
    A = fit_lpv_matrices(X, V, G, np.eye(3), eps=0.05, max_norm=20.0)
    sym = A + np.swapaxes(A, 1, 2)
    assert np.all(np.linalg.eigvalsh(sym)[:, -1] <= -0.05)
    assert np.all(np.linalg.norm(A, ord=2, axis=(1, 2)) <= 20.0 * (1 + 1e-6))


@pytest.mark.parametrize(
    "K,d,seed,use_identity", [(4, 3, 0, False), (8, 2, 1, False), (12, 3, 2, True), (3, 2, 3, True)]
)
def test_objective_matches_cvxpy(K, d, seed, use_identity):
    X, V, G, P = random_problem(K, d, seed)
    if use_identity:
        P = np.eye(d)
    A = fit_lpv_matrices(X, V, G, P)
    Ac = fit_lpv_matrices_cvxpy(X, V, G, P)
    f, fc = lpv_objective(A, X, V, G), lpv_objective(Ac, X, V, G)
    assert fc > 1e-3
    assert f == pytest.approx(fc, rel=1e-2)
    assert f <= fc * (1.0 + 1e-3)


def test_objective_matches_cvxpy_on_lasa(datasets_dir):
    from emp_core.data.datasets import load_lasa
    from emp_core.ds.gmm import fit_damm
    from emp_core.ds.lyapunov import fit_p_convex

    demo = load_lasa("Sshape", datasets_dir)[0]
    X = np.asarray(demo.positions)[::4]
    V = np.asarray(demo.meta["velocities"])[::4]
    cl = fit_damm(X, V)
    G = cl.mixture.posterior(X)
    P = fit_p_convex(X - X[-1], V)
    A = fit_lpv_matrices(X - X[-1], V, G, P)
    Ac = fit_lpv_matrices_cvxpy(X - X[-1], V, G, P)
    check_certified(A, P, 1e-2, 20.0)
    f, fc = lpv_objective(A, X - X[-1], V, G), lpv_objective(Ac, X - X[-1], V, G)
    assert f == pytest.approx(fc, rel=1e-2)


def test_feasible_truth_is_recovered():
    rng = np.random.default_rng(11)
    K, d, N = 3, 3, 300
    X = rng.normal(size=(N, d))
    G = rng.dirichlet(np.ones(K), size=N)
    A_true = np.stack(
        [-np.eye(d) * (1.0 + k) + 0.3 * (M - M.T) for k, M in enumerate(rng.normal(size=(K, d, d)))]
    )
    V = np.einsum("nk,kij,nj->ni", G, A_true, X)
    A = fit_lpv_matrices(X, V, G, np.eye(d), eps=1e-2, max_norm=50.0, tol=1e-9)
    np.testing.assert_allclose(A, A_true, atol=1e-3)
    assert lpv_objective(A, X, V, G) < 1e-6 * np.sum(V * V)


def test_norm_bound_binds():
    X, V, G, P = random_problem(5, 3, seed=4, scale_A=60.0)
    A = fit_lpv_matrices(X, V, G, P, max_norm=3.0)
    norms = lpv_norms(A, P)
    assert np.all(norms <= 3.0 * (1 + 1e-6))
    assert np.max(norms) > 3.0 * 0.999


def test_warm_start_gives_the_same_optimum():
    X, V, G, P = random_problem(8, 3, seed=5)
    A = fit_lpv_matrices(X, V, G, P)
    # nearby problem (perturbed data), warm-started from the previous solution
    V2 = V + 0.02 * np.random.default_rng(0).normal(size=V.shape)
    A_cold = fit_lpv_matrices(X, V2, G, P)
    A_warm = fit_lpv_matrices(X, V2, G, P, A0=A)
    f_cold, f_warm = lpv_objective(A_cold, X, V2, G), lpv_objective(A_warm, X, V2, G)
    # both are within the solver tolerance (1e-3 of the objective) of the optimum
    assert f_warm == pytest.approx(f_cold, rel=2e-3)
    # an infeasible warm start (wrong P) is ignored, not an error
    A_bad = fit_lpv_matrices(X, V2, G, P, A0=np.tile(np.eye(3), (8, 1, 1)))
    check_certified(A_bad, P, 1e-2, 20.0)


def test_bad_inputs_raise():
    X, V, G, P = random_problem(3, 3, seed=0)
    with pytest.raises(InvalidInputError, match="x_rel with shape"):
        fit_lpv_matrices(X[:, :1], V[:, :1], G, P)
    with pytest.raises(InvalidInputError, match="xdot with shape"):
        fit_lpv_matrices(X, V[:, :2], G, P)
    with pytest.raises(InvalidInputError, match="gamma with shape"):
        fit_lpv_matrices(X, V, G[:-1], P)
    with pytest.raises(InvalidInputError, match="non-negative gamma"):
        fit_lpv_matrices(X, V, -G, P)
    with pytest.raises(InvalidInputError, match="P with shape"):
        fit_lpv_matrices(X, V, G, np.eye(2))
    with pytest.raises(InvalidInputError, match="positive definite"):
        fit_lpv_matrices(X, V, G, np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(InvalidInputError, match="symmetric"):
        fit_lpv_matrices(X, V, G, np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))
    Xn = X.copy()
    Xn[0, 0] = np.inf
    with pytest.raises(InvalidInputError, match="finite x_rel"):
        fit_lpv_matrices(Xn, V, G, P)
    with pytest.raises(InvalidInputError, match="eps > 0"):
        fit_lpv_matrices(X, V, G, P, eps=0.0)
    with pytest.raises(InvalidInputError, match="max_norm > 0"):
        fit_lpv_matrices(X, V, G, P, max_norm=-1.0)
    with pytest.raises(InvalidInputError, match="Infeasible bounds"):
        fit_lpv_matrices(X, V, G, P, eps=10.0, max_norm=1.0)
    with pytest.raises(InvalidInputError, match="A0 with shape"):
        fit_lpv_matrices(X, V, G, P, A0=np.zeros((2, 3, 3)))


def test_no_caller_mutation():
    X, V, G, P = random_problem(4, 3, seed=9)
    arrays = (X, V, G, P)
    for a in arrays:
        a.setflags(write=False)
    copies = [a.copy() for a in arrays]
    A = fit_lpv_matrices(X, V, G, P)
    A0 = A.copy()
    fit_lpv_matrices(X, V, G, P, A0=A)
    for a, c in zip(arrays, copies, strict=True):
        np.testing.assert_array_equal(a, c)
    np.testing.assert_array_equal(A, A0)


def test_batch_equals_separate_fits():
    # two problems of the same (K, d) iterate in lockstep, the third alone; each result must
    # be bit-identical to its own fit_lpv_matrices call (own step lengths and stopping test)
    problems = []
    for seed, (K, d), P_identity, eps in ((0, (6, 3), False, 1e-2), (1, (6, 3), True, 0.2),
                                         (2, (4, 2), False, 1e-2)):
        X, V, G, P = random_problem(K, d, seed, scale_A=6.0)
        problems.append({"x_rel": X, "xdot": V, "gamma": G,
                         "P": np.eye(d) if P_identity else P, "eps": eps, "max_norm": 20.0})
    problems[1]["A0"] = fit_lpv_matrices(**{**problems[1], "eps": 0.3})
    out = fit_lpv_matrices_batch(problems)
    assert len(out) == 3
    for kw, A in zip(problems, out, strict=True):
        np.testing.assert_array_equal(A, fit_lpv_matrices(**kw))
        check_certified(A, kw["P"], kw["eps"], kw["max_norm"])
    # the internal variant also returns the eigenvalues of the final check, computed from
    # exactly the returned A (for P = I: those of A_k + A_k^T, as QuaternionDs computes them)
    As, lmis = _fit_batch(problems)
    for kw, A, A_pub, lm in zip(problems, As, out, lmis, strict=True):
        np.testing.assert_array_equal(A, A_pub)
        np.testing.assert_allclose(lm, lmi_max_eigenvalues(A, kw["P"]), rtol=1e-12, atol=1e-14)
        assert np.all(lm <= -kw["eps"] * (1.0 - 1e-9))
    # (the compiled fit's eigenvalues by Jacobi rotations: numpy's to rounding)
    np.testing.assert_allclose(
        lmis[1], np.linalg.eigvalsh(As[1] + np.swapaxes(As[1], 1, 2))[:, -1],
        rtol=1e-13, atol=1e-15,
    )  # fmt: skip
    with pytest.raises(InvalidInputError, match="missing"):
        fit_lpv_matrices_batch([{k: v for k, v in problems[0].items() if k != "P"}])
    with pytest.raises(InvalidInputError, match="unknown"):
        fit_lpv_matrices_batch([{**problems[0], "Q": 1.0}])


def test_closed_form_step_eigenvalues_and_inverses_match_lapack():
    # the interior point's step length (smallest eigenvalue of M^-1 dM, characteristic
    # polynomial in closed form) and its cofactor inverses, against numpy's LAPACK routines
    from emp_core.ds.linalg import min_generalized_eigenvalues as _min_gen_eigs
    from emp_core.ds.linalg import spd_inverses as _inv_sym

    rng = np.random.default_rng(7)
    for d in (2, 3):
        L = rng.normal(size=(64, d, d))
        M = L @ L.transpose(0, 2, 1) + 0.05 * np.eye(d)
        dM = rng.normal(size=(64, d, d)) * rng.uniform(0.01, 10.0, size=(64, 1, 1))
        dM = dM + dM.transpose(0, 2, 1)
        dM[0] = 0.0  # triple root
        dM[1] = 2.0 * M[1]  # eigenvalue 2, multiplicity d
        Mi = _inv_sym(M)
        np.testing.assert_allclose(Mi, np.linalg.inv(M), rtol=1e-9, atol=1e-9)
        ref = np.linalg.eigvals(np.linalg.solve(M, dM)).real.min(axis=1)
        scale = 1.0 + np.abs(np.linalg.eigvals(np.linalg.solve(M, dM))).max(axis=1)
        np.testing.assert_allclose(_min_gen_eigs(Mi, dM), ref, rtol=0, atol=1e-7 * scale.max())

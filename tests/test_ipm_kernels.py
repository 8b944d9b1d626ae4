"""The compiled interior-point kernels (numba) against the numpy implementations.

Both backends run the same method; their iterates differ only by rounding (sums taken in
another order), so at the elastic update's tolerances the iteration counts are equal and
the solutions agree far inside the solvers' tolerances (a tight stopping test can move by
an iteration or two). Skipped where numba is not installed (the numpy paths are the ones
every other test then runs).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from benchmarks.emp_update import make_task
from emp_core.adapt.elastic import ElasticMotionPolicy
from emp_core.data.datasets import load_demo
from emp_core.data.preprocess import preprocess
from emp_core.ds import ipm_kernels
from emp_core.ds.lmi import _check_compiled, fit_lpv_matrices, lmi_max_eigenvalues, lpv_norms
from emp_core.ds.lmi_ipm import _SETUP_CONSTS, LmiProblem, _start, repair, solve_ipm_batch
from emp_core.ds.lyapunov import fit_p_gmm, hinge_objective
from emp_core.ds.lyapunov_ipm import hinge_coefficients, solve_hinge
from emp_core.ds.policy import Se3Policy
from emp_core.exceptions import InvalidInputError, OptimizationError
from emp_core.geometry.rotations import quat_multiply, quaternion_from_rotvec

needs_numba = pytest.mark.skipif(not ipm_kernels.AVAILABLE, reason="numba not available")


def _lmi_problem(rng, K, d, *, max_norm=20.0, rate=0.0, noise=0.3):
    """A random LPV least-squares problem: samples of a stable linear DS with noise,
    scheduled by K random Gaussians, and a random SPD P."""
    N = 40 * K
    X = rng.normal(size=(N, d))
    A_true = -np.eye(d) + 0.4 * rng.normal(size=(d, d))
    V = X @ A_true.T + noise * rng.normal(size=(N, d))
    C = rng.normal(size=(K, d))
    logits = -((X[:, None, :] - C[None]) ** 2).sum(axis=2)
    G = np.exp(logits - logits.max(axis=1, keepdims=True))
    G /= G.sum(axis=1, keepdims=True)
    Q = rng.normal(size=(d, d))
    P = Q @ Q.T + d * np.eye(d)
    P /= np.trace(P)
    return {"x_rel": X, "xdot": V, "gamma": G, "P": P, "max_norm": max_norm, "rate": rate}


def _solve_both(p, tol=1e-3, A0=None):
    X, V, G, P = p["x_rel"], p["xdot"], p["gamma"], p["P"]
    pb = LmiProblem(X, V, G, P, 1e-2, p["max_norm"], None, p["rate"])
    phi0 = None if A0 is None else pb.from_A(A0)
    (a, ia, fa), = solve_ipm_batch([pb], tol, [phi0], backend="numpy")
    (b, ib, fb), = solve_ipm_batch([pb], tol, [phi0], backend="numba")
    return pb, (a, ia, fa), (b, ib, fb)


@needs_numba
@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("K", [2, 5])
@pytest.mark.parametrize("case", ["plain", "rate", "norm_bound", "warm"])
def test_lmi_kernel_matches_numpy(d, K, case):
    rng = np.random.default_rng(100 * d + 10 * K + len(case))
    kw = {"rate": 0.5} if case == "rate" else {"max_norm": 1.2} if case == "norm_bound" else {}
    p = _lmi_problem(rng, K, d, **kw)
    A0 = None
    if case == "warm":  # the previous solution of a perturbed problem, as in an update
        q = dict(p, xdot=p["xdot"] + 0.05 * rng.normal(size=p["xdot"].shape))
        A0 = fit_lpv_matrices(q["x_rel"], q["xdot"], q["gamma"], q["P"], max_norm=20.0)
    pb, (a, ia, fa), (b, ib, fb) = _solve_both(p, A0=A0)
    assert ia == ib
    assert fb == pytest.approx(fa, rel=1e-9)
    Aa, Ab = pb.to_A(a), pb.to_A(b)
    assert np.abs(Aa - Ab).max() <= 1e-7 * np.abs(Aa).max()
    if case == "norm_bound":  # the bound is active: the balls are where the optimum is
        nrm = np.linalg.norm(b.reshape(K, -1), axis=1)
        assert nrm.max() > 0.99 * 1.2
        assert nrm.max() < 1.2


@needs_numba
def test_lmi_kernel_tight_tolerance():
    rng = np.random.default_rng(7)
    p = _lmi_problem(rng, 4, 3, rate=0.2)
    pb, (a, ia, fa), (b, ib, fb) = _solve_both(p, tol=1e-9)
    # near a tight stopping test rounding can move it by a step or two; the solutions are
    # the same to far below the tolerance
    assert abs(ia - ib) <= 2
    assert fb == pytest.approx(fa, rel=1e-9)
    assert np.abs(a - b).max() <= 1e-6 * np.abs(a).max()


@needs_numba
@pytest.mark.parametrize("d", [2, 3])
def test_hinge_kernel_matches_numpy(d):
    rng = np.random.default_rng(d)
    n_active = n_other_count = 0
    for trial in range(20):
        N = 6 + 4 * trial
        X = rng.normal(size=(N, d))
        M = -np.eye(d) + 0.8 * rng.normal(size=(d, d))
        V = X @ M.T + 0.5 * rng.normal(size=(N, d))
        scale = 1.0 / (np.linalg.norm(X, axis=1) * np.linalg.norm(V, axis=1))
        G, c = hinge_coefficients(X, V, scale)
        c = c + 0.1  # a margin
        Pa, ja, ia = solve_hinge(G, c, d, 1e-2, 1e-9, backend="numpy")
        Pb, jb, ib = solve_hinge(G, c, d, 1e-2, 1e-9, backend="numba")
        # rounding can move the stopping test by one iteration (the gap crosses tol)
        assert abs(ia - ib) <= 1
        n_other_count += ia != ib
        assert jb == pytest.approx(ja, rel=1e-8, abs=1e-12)
        assert np.trace(Pb) == pytest.approx(1.0, abs=1e-12)
        assert np.linalg.eigvalsh(Pb)[0] >= 1e-2
        if ja > 1e-3:  # active hinge: a unique minimiser (else a region of optimal P)
            n_active += 1
            # a gap of tol = 1e-9 fixes P to ~sqrt(tol) where the optimum is degenerate
            assert np.abs(Pa - Pb).max() < 1e-5
    assert n_active >= 10
    assert n_other_count <= 2


@needs_numba
@pytest.mark.parametrize("d", [2, 3])
def test_compiled_gmm_p_qlf_matches_numpy(d):
    # fit_p_gmm's compiled path (hinge data and interior point in the kernels) against the
    # numpy code: informative points, weights, margin; the same P up to rounding
    rng = np.random.default_rng(10 + d)
    n_active = 0
    for trial in range(12):
        K = 4 + trial
        X = rng.normal(size=(K, d))
        M = -np.eye(d) + 0.8 * rng.normal(size=(d, d))
        V = X @ M.T + 1.0 * rng.normal(size=(K, d))
        X[trial % K] = 0.0  # a point at the attractor carries no information
        w = rng.uniform(0.5, 2.0, size=K) if trial % 2 else None
        P = fit_p_gmm(X, V, weights=w, tol=1e-9)
        with ipm_kernels.numpy_only():
            P_np = fit_p_gmm(X, V, weights=w, tol=1e-9)
        assert np.trace(P) == pytest.approx(1.0, abs=1e-12)
        assert np.linalg.eigvalsh(P)[0] >= 1e-2 * (1.0 - 1e-9)
        j = hinge_objective(P_np, X, V, weighting="normalized", margin=0.1, weights=w)
        if j > 1e-3:  # active hinge: a unique minimiser (else a region of optimal P)
            n_active += 1
            assert np.abs(P - P_np).max() < 1e-5
        assert hinge_objective(P, X, V, weighting="normalized", margin=0.1, weights=w) == (
            pytest.approx(j, rel=1e-6, abs=1e-9)
        )
        np.testing.assert_array_equal(P, fit_p_gmm(X, V, weights=w, tol=1e-9))
    assert n_active >= 4
    with pytest.raises(InvalidInputError, match="No point with both"):
        fit_p_gmm(np.zeros((3, d)), np.ones((3, d)))


@needs_numba
@pytest.mark.parametrize("d", [2, 3])
def test_compiled_lmi_eigenvalues_match_eigvalsh(d):
    # the largest eigenvalues of P A_k + A_k^T P returned with the compiled fit, against
    # numpy's eigvalsh: random A_k, and A_k near -a I (clustered eigenvalues, where a
    # closed-form cubic loses digits)
    rng = np.random.default_rng(d)
    for trial in range(40):
        K = 1 + trial % 7
        Q = rng.normal(size=(d, d))
        P = Q @ Q.T + 0.1 * np.eye(d) if trial % 3 else np.eye(d) / d
        spread = (1.0, 1e-6, 1e-12, 0.0)[trial % 4]
        A = -rng.uniform(0.1, 3.0) * np.eye(d) + spread * rng.normal(size=(K, d, d))
        ev = ipm_kernels.lmi_top_eigs_kernel(A, P)
        PA = P[None] @ A
        ref = np.linalg.eigvalsh(PA + np.swapaxes(PA, 1, 2))[:, -1]
        scale = np.abs(PA).max()
        assert np.abs(ev - ref).max() <= 1e-14 * scale, (trial, ev - ref)


def _book_update_policies(backend_numba: bool, monkeypatch):
    monkeypatch.setattr(ipm_kernels, "AVAILABLE", backend_numba)
    demo = preprocess(
        load_demo(Path(__file__).resolve().parents[1] / "data/se3_demos/book_placing.h5",
                  demo="demo_001")
    )  # fmt: skip
    policy = Se3Policy.fit(demo, n_components=6)
    task = make_task(demo, policy)
    nominal = dict(task.nominal_object_poses)
    emp = ElasticMotionPolicy(policy, demo, task)
    out = []
    for i, (dx, yaw) in enumerate(((0.1, 30.0), (-0.08, -45.0), (0.05, 60.0))):
        moved = dict(nominal)
        q = quat_multiply(quaternion_from_rotvec([0.0, 0.0, np.deg2rad(yaw)]), nominal["end_object"][3:])
        moved["end_object"] = np.concatenate(
            [nominal["end_object"][:3] + [dx, 0.04 * i, 0.0], q]
        )
        res = emp.adapt(moved)
        assert res.report.ok, res.report.reason
        out.append(res)
    return policy, out


@needs_numba
def test_elastic_update_equal_on_both_backends(monkeypatch):
    nominal_a, ra = _book_update_policies(True, monkeypatch)
    nominal_b, rb = _book_update_policies(False, monkeypatch)
    # the nominal fits (P-QLF and LMI through the same solvers) agree too
    assert np.abs(nominal_a.position.A - nominal_b.position.A).max() < 1e-6
    for a, b in zip(ra, rb, strict=True):
        pa, pb = a.policy, b.policy
        for part in ("position", "orientation"):
            Aa, Ab = np.asarray(getattr(pa, part).A), np.asarray(getattr(pb, part).A)
            assert np.abs(Aa - Ab).max() <= 1e-6 * np.abs(Ab).max(), part
            Pa, Pb = np.asarray(getattr(pa, part).P), np.asarray(getattr(pb, part).P)
            assert np.abs(Pa - Pb).max() <= 1e-6, part
        assert a.report.certificate.ok and b.report.certificate.ok


def test_backend_argument_is_checked():
    rng = np.random.default_rng(0)
    p = _lmi_problem(rng, 2, 2)
    pb = LmiProblem(p["x_rel"], p["xdot"], p["gamma"], p["P"], 1e-2, 20.0)
    with pytest.raises(InvalidInputError, match="Expected backend None, 'numba' or 'numpy'"):
        solve_ipm_batch([pb], 1e-3, [None], backend="fortran")
    G, c = hinge_coefficients(p["x_rel"], p["xdot"], np.ones(p["x_rel"].shape[0]))
    with pytest.raises(InvalidInputError, match="Expected backend"):
        solve_hinge(G, c, 2, 1e-2, 1e-9, backend="C")


def test_numba_backend_refused_when_unavailable(monkeypatch):
    monkeypatch.setattr(ipm_kernels, "AVAILABLE", False)
    rng = np.random.default_rng(1)
    p = _lmi_problem(rng, 2, 2)
    pb = LmiProblem(p["x_rel"], p["xdot"], p["gamma"], p["P"], 1e-2, 20.0)
    with pytest.raises(InvalidInputError, match="numba is not available"):
        solve_ipm_batch([pb], 1e-3, [None], backend="numba")
    # the default falls back to numpy
    (phi, _, _), = solve_ipm_batch([pb], 1e-3, [None])
    assert np.all(np.isfinite(phi))


@needs_numba
@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("case", ["plain", "rate", "warm"])
def test_compiled_setup_matches_lmi_problem(d, case):
    # the compiled set-up (Hessian, linear term, LMI bound, start) of fit_lpv_matrices'
    # compiled path against LmiProblem and _start, the numpy reference
    rng = np.random.default_rng(10 * d + len(case))
    K = 4
    p = _lmi_problem(rng, K, d, rate=0.3 if case == "rate" else 0.0)
    # a few posteriors far from their Gaussian: below the subnormal threshold, dropped
    p["gamma"][:3, 0] = 1e-300
    A0 = None
    if case == "warm":
        A0 = fit_lpv_matrices(p["x_rel"], p["xdot"] * 1.1, p["gamma"], p["P"], rate=0.0)
    X, V, G, P = p["x_rel"], p["xdot"], p["gamma"], p["P"]
    pb = LmiProblem(X, V, G, P, 1e-2, 20.0, None, p["rate"])
    H, q, Cup, phi0, qmax, tau = ipm_kernels.lmi_setup_kernel(
        X, V, G, pb.T, pb.Ti, pb.lam, 1e-2, 20.0, p["rate"], A0, _SETUP_CONSTS
    )
    np.testing.assert_allclose(H, pb.H, rtol=1e-12, atol=1e-14 * np.abs(pb.H).max())
    np.testing.assert_allclose(q, pb.q, rtol=1e-12, atol=1e-14 * np.abs(pb.q).max())
    np.testing.assert_array_equal(Cup, pb.C_up)
    assert qmax == pytest.approx(1.0 + np.abs(pb.q).max(), rel=1e-14)
    assert tau == pytest.approx(math.sqrt(pb.e_b * pb.beta / math.sqrt(d)), rel=1e-15)
    start = _start(pb, None if A0 is None else pb.from_A(A0))
    np.testing.assert_allclose(phi0, start, rtol=1e-13, atol=1e-15)
    if case == "warm":  # the warm start was strictly feasible: the blend, not the centre
        assert not np.allclose(phi0.reshape(K, d, d), -tau * np.eye(d))


@needs_numba
@pytest.mark.parametrize("case", ["plain", "rate", "norm_bound"])
def test_compiled_fit_matches_numpy_fit(case):
    # fit_lpv_matrices by the compiled kernels (set-up, solve, finish) and by numpy
    rng = np.random.default_rng(len(case))
    kw = {"rate": 0.5} if case == "rate" else {"max_norm": 1.2} if case == "norm_bound" else {}
    p = _lmi_problem(rng, 5, 3, **kw)
    A = fit_lpv_matrices(**p)
    with ipm_kernels.numpy_only():
        A_np = fit_lpv_matrices(**p)
    assert np.abs(A - A_np).max() <= 1e-7 * np.abs(A_np).max()
    np.testing.assert_array_equal(A, fit_lpv_matrices(**p))  # deterministic


@needs_numba
def test_compiled_finish_flags_and_repairs_the_boundary():
    rng = np.random.default_rng(5)
    K, d, beta = 3, 3, 2.0
    p = _lmi_problem(rng, K, d)
    pb = LmiProblem(p["x_rel"], p["xdot"], p["gamma"], p["P"], 1e-2, beta)
    tau = math.sqrt(pb.e_b * beta / math.sqrt(d))
    B = np.stack([-tau * np.eye(d)] * K) + 0.01 * rng.normal(size=(K, d, d))
    P = p["P"]
    A, nrm, bad, _ = ipm_kernels.lmi_finish_kernel(B.ravel(), pb.C_up, beta, pb.T, pb.Ti, P, 0.0, 1e-2, K, d)
    assert not bad
    np.testing.assert_allclose(A, pb.to_A(B.ravel()), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(nrm, lpv_norms(A, p["P"]), rtol=1e-12)
    # one component just outside the norm ball, one just across the LMI bound: both flagged
    B[1] *= beta * (1.0 + 1e-12) / np.linalg.norm(B[1])
    S = 0.5 * (B[2] + B[2].T)
    B[2] += (np.linalg.eigvalsh(pb.C_up - S)[0] * (1.0 + 1e-9)) * np.eye(d)
    for k in (1, 2):
        Bk = B.copy()
        Bk[3 - k] = -tau * np.eye(d)
        _, _, bad, _ = ipm_kernels.lmi_finish_kernel(
            Bk.ravel(), pb.C_up, beta, pb.T, pb.Ti, P, 0.0, 1e-2, K, d
        )
        assert bad, k
    fixed = repair(pb, B.ravel())
    _, _, bad, _ = ipm_kernels.lmi_finish_kernel(fixed, pb.C_up, beta, pb.T, pb.Ti, P, 0.0, 1e-2, K, d)
    assert not bad
    np.testing.assert_array_equal(fixed.reshape(K, d, d)[0], B[0])  # only the offenders move


@needs_numba
@pytest.mark.parametrize("d", [2, 3])
def test_compiled_lmi_check_agrees_with_eigenvalues(d):
    # the finish kernel's definiteness test of A_k^T P + P A_k + 2 rate P <= -eps I against
    # numpy's eigenvalues, with eps on either side of the largest eigenvalue
    rng = np.random.default_rng(30 + d)
    K = 6
    for trial in range(40):
        Q = rng.normal(size=(d, d))
        P = Q @ Q.T + 0.5 * np.eye(d)
        lam, U = np.linalg.eigh(P)
        T = np.sqrt(lam)[:, None] * U.T
        Ti = U / np.sqrt(lam)[None, :]
        A = -np.eye(d) * rng.uniform(0.5, 2.0) + 0.6 * rng.normal(size=(K, d, d))
        rate = 0.2 * (trial % 2)
        top = lmi_max_eigenvalues(A, P, rate)
        phi = (T[None] @ A @ Ti[None]).ravel()
        Cup = -np.eye(d)
        for k_bad, rel in ((int(np.argmax(top)), 1e-6), (None, -1e-6)):
            eps = -top.max() * (1.0 + rel)  # just beyond / just inside the largest eigenvalue
            if eps <= 0.0:
                continue
            _, _, _, ok = ipm_kernels.lmi_finish_kernel(phi, Cup, 1e3, T, Ti, P, rate, eps, K, d)
            assert ok is (k_bad is None), (trial, rel)
    # an unstable A_k fails the fit's final check with its eigenvalue in the message
    A[2] = np.eye(d)
    with pytest.raises(OptimizationError, match="A_2 fails its LMI"):
        _check_compiled(A, np.ones(K), False, P, 1e-2, 20.0, 0.0)


@needs_numba
@pytest.mark.parametrize(
    "breakage, warning",
    [("numba.types.UniTuple = None", "the compiled interior points are off")],
)
def test_a_numba_that_cannot_build_the_kernels_falls_back_to_numpy(breakage, warning):
    """The kernels are compiled for explicit signatures (no numba internal since the
    Cholesky factorisation is their own): a numba release that breaks them must leave the
    numpy solvers working, with a warning, not fail the import."""
    import subprocess
    import sys

    code = f"""
import warnings
import numba, numba.types
{breakage}
with warnings.catch_warnings(record=True) as w:
    warnings.simplefilter("always")
    from emp_core.ds import ipm_kernels
    from emp_core.ds.lmi import fit_lpv_matrices
print("AVAILABLE", ipm_kernels.AVAILABLE)
print("WARNED", any({warning!r} in str(x.message) for x in w))
import numpy as np
rng = np.random.default_rng(0)
X = rng.normal(size=(60, 2)); V = -X + 0.05 * rng.normal(size=X.shape)
A = fit_lpv_matrices(X, V, np.ones((60, 1)), np.eye(2), eps=1e-2, max_norm=20.0)
print("FIT", bool(np.all(np.isfinite(A))))
"""
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
        cwd=Path(__file__).resolve().parents[1],
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    assert "AVAILABLE False" in out.stdout and "WARNED True" in out.stdout, out.stdout
    assert "FIT True" in out.stdout, out.stdout


def test_a_failed_kernel_status_is_a_named_optimization_error():
    from emp_core.ds.lmi_ipm import _raise_on_failure

    _raise_on_failure(ipm_kernels.CONVERGED, 1e-9)  # no error
    with pytest.raises(OptimizationError, match="Schur complement not positive definite"):
        _raise_on_failure(ipm_kernels.SCHUR_FAILED, math.nan)
    with pytest.raises(OptimizationError, match=r"did not converge in \d+ iterations \(gap 0.5\)"):
        _raise_on_failure(ipm_kernels.NOT_CONVERGED, 0.5)


@needs_numba
@pytest.mark.parametrize("support", ["none", "middle"])
def test_compiled_setup_with_weights_of_partial_or_no_support(support):
    # the compiled Gram matrix sums each pair of Gaussians over the samples where both
    # weights are nonzero: a Gaussian without any weight, one whose weights start late and
    # end early, equal to LmiProblem's dense products
    rng = np.random.default_rng(len(support))
    K, d = 5, 3
    p = _lmi_problem(rng, K, d)
    G = p["gamma"]
    if support == "none":
        G[:, 2] = 0.0
    else:
        G[:25, 1] = 0.0
        G[-30:, 1] = 0.0
        G[:7, 4] = 0.0
    X, V, P = p["x_rel"], p["xdot"], p["P"]
    pb = LmiProblem(X, V, G, P, 1e-2, 20.0, None, 0.0)
    H, q, _, _, _, _ = ipm_kernels.lmi_setup_kernel(
        X, V, G, pb.T, pb.Ti, pb.lam, 1e-2, 20.0, 0.0, None, _SETUP_CONSTS
    )
    np.testing.assert_allclose(H, pb.H, rtol=1e-12, atol=1e-14 * np.abs(pb.H).max())
    np.testing.assert_allclose(q, pb.q, rtol=1e-12, atol=1e-14 * np.abs(pb.q).max())
    if support == "none":  # nothing couples the empty Gaussian: its rows are zero
        assert not H[18:27].any() and not q[18:27].any()


@needs_numba
@pytest.mark.parametrize("n", [1, 5, 36, 108, 181])
def test_compiled_cholesky_equals_lapack(n):
    from emp_core.ds.kernel_blocks import cholesky_lower

    rng = np.random.default_rng(n)
    B = rng.normal(size=(n, n))
    A = B @ B.T + n * np.eye(n)
    L = A.copy()
    assert cholesky_lower(L)
    ref = np.linalg.cholesky(A)
    np.testing.assert_allclose(np.tril(L), ref, rtol=0, atol=1e-13 * np.abs(ref).max())
    np.testing.assert_array_equal(np.triu(L, 1), np.triu(A, 1))  # the upper part untouched
    A[n // 2, n // 2] = -1.0  # not positive definite: refused
    assert not cholesky_lower(A.copy())


def _checked_fit(p, eps=1e-2, A0=None):
    """fit_lpv_matrices' checked compiled path on problem p: (A, LMI eigenvalues)."""
    from emp_core.ds.lmi import _check_inputs, _lmi_bound
    from emp_core.ds.lmi_ipm import solve_compiled

    X, V, G, P, eig = _check_inputs(p["x_rel"], p["xdot"], p["gamma"], p["P"])
    A, _, ok, _ = solve_compiled(
        X, V, G, P, eig, eps, p["max_norm"], p["rate"], A0, 1e-3, _lmi_bound(eps)
    )
    assert ok
    return A, ipm_kernels.lmi_top_eigs_kernel(A, P)


@needs_numba
@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("case", ["plain", "rate", "norm_bound", "warm"])
def test_solve_compiled_in_one_equals_the_checked_path(d, case):
    # solve_compiled_in_one: the checks, the eigendecomposition of P (numba's syevd call,
    # the same LAPACK routine as scipy's), set-up, solve, finish and eigenvalues in three
    # compiled calls
    from emp_core.ds.lmi import _lmi_bound
    from emp_core.ds.lmi_ipm import solve_compiled_in_one

    rng = np.random.default_rng(3 * d + len(case))
    kw = {"rate": 0.5} if case == "rate" else {"max_norm": 1.2} if case == "norm_bound" else {}
    p = _lmi_problem(rng, 4, d, **kw)
    A0 = None
    if case == "warm":  # the solution of a perturbed problem, as in an update
        A0 = fit_lpv_matrices(p["x_rel"], p["xdot"] * 1.1, p["gamma"], p["P"])
    got = solve_compiled_in_one(
        p["x_rel"], p["xdot"], p["gamma"], p["P"], 1e-2, p["max_norm"], p["rate"], 1e-3,
        _lmi_bound(1e-2), A0,
    )  # fmt: skip
    assert got is not None
    A, lmi = got
    A_ref, lmi_ref = _checked_fit(p, A0=A0)
    np.testing.assert_allclose(A, A_ref, rtol=0, atol=1e-12 * np.abs(A_ref).max())
    np.testing.assert_allclose(lmi, lmi_ref, rtol=1e-12)
    assert (lmi < 0).all()


@needs_numba
@pytest.mark.parametrize(
    "bad", ["nan_x", "negative_gamma", "asymmetric_p", "indefinite_p", "infeasible_bounds"]
)
def test_solve_compiled_in_one_leaves_refused_problems_to_the_checked_path(bad):
    # each refusal -> None, and fit_lpv_matrices (which tries solve_compiled_in_one first) raises the
    # checked path's error
    from emp_core.ds.lmi import _lmi_bound
    from emp_core.ds.lmi_ipm import solve_compiled_in_one

    rng = np.random.default_rng(11)
    p = _lmi_problem(rng, 3, 3)
    eps = 1e-2
    match = {
        "nan_x": "finite x_rel", "negative_gamma": "non-negative gamma",
        "asymmetric_p": "symmetric P", "indefinite_p": "positive definite P",
        "infeasible_bounds": "Infeasible bounds",
    }[bad]  # fmt: skip
    if bad == "nan_x":
        p["x_rel"][4, 1] = np.nan
    elif bad == "negative_gamma":
        p["gamma"][2, 0] = -1e-3
    elif bad == "asymmetric_p":
        p["P"][0, 1] += 1e-3
    elif bad == "indefinite_p":
        p["P"] = -p["P"]
    else:
        eps = 1e3
    got = solve_compiled_in_one(
        p["x_rel"], p["xdot"], p["gamma"], p["P"], eps, p["max_norm"], 0.0, 1e-3,
        _lmi_bound(eps),
    )  # fmt: skip
    assert got is None
    with pytest.raises(InvalidInputError, match=match):
        fit_lpv_matrices(p["x_rel"], p["xdot"], p["gamma"], p["P"], eps=eps, max_norm=p["max_norm"])

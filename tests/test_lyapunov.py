"""Tests of emp_core.ds.lyapunov: P-QLF estimators and the violation rate."""

from __future__ import annotations

import numpy as np
import pytest

from emp_core.ds.lyapunov import (
    fit_p_baseline,
    fit_p_convex,
    fit_p_convex_cvxpy,
    fit_p_gmm,
    fit_p_gmm_cvxpy,
    hinge_objective,
    violation_rate,
)
from emp_core.exceptions import InvalidInputError

PLAIN = {"weighting": "uniform", "margin": 0.0, "reweight_iterations": 0}


def spiral(n: int = 300, d: int = 2, seed: int = 0, noise: float = 0.05):
    """Points x (relative to the attractor) on a noisy inward spiral and their velocities."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 3.0, n)
    r = np.exp(-0.8 * t)
    ang = 2.5 * t
    X = np.stack([r * np.cos(ang), 0.5 * r * np.sin(ang)], axis=1)
    if d == 3:
        X = np.hstack([X, 0.3 * r[:, None] * np.cos(0.7 * t)[:, None]])
    V = np.gradient(X, t, axis=0) + noise * rng.normal(size=X.shape)
    return X, V


def lasa(datasets_dir, name: str, index: int = 0):
    from emp_core.data.datasets import load_lasa

    demo = load_lasa(name, datasets_dir)[index]
    X = np.asarray(demo.positions)
    V = np.asarray(demo.meta["velocities"])
    return X - X[-1], V


def check_p(P, d, eps):
    assert P.shape == (d, d)
    np.testing.assert_allclose(P, P.T, atol=1e-14)
    assert abs(np.trace(P) - 1.0) < 1e-9
    assert np.linalg.eigvalsh(P)[0] >= eps * (1.0 - 1e-9)


# ----------------------------------------------------------------------------- constraints


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_convex_p_is_spd_with_trace_and_eigen_bound(d, seed):
    X, V = spiral(d=d, seed=seed, noise=0.3)
    for eps in (1e-3, 0.01, 0.2):
        check_p(fit_p_convex(X, V, eps=eps), d, eps)
        check_p(fit_p_convex(X, V, eps=eps, **PLAIN), d, eps)


def test_eigen_bound_is_active_when_the_data_want_a_degenerate_p():
    # velocities radial only along e1: the best P concentrates on e1, hits lambda_min = eps
    rng = np.random.default_rng(3)
    X = rng.normal(size=(200, 2))
    V = np.stack([-X[:, 0], 5.0 * X[:, 0] * np.sign(X[:, 1])], axis=1)
    P = fit_p_convex(X, V, eps=0.05, **PLAIN)
    assert np.linalg.eigvalsh(P)[0] == pytest.approx(0.05, abs=1e-6)


@pytest.mark.parametrize("d", [2, 3])
def test_gmm_and_baseline_p_constraints(d):
    X, V = spiral(d=d, noise=0.2)
    idx = np.linspace(0, len(X) - 1, 7).astype(int)
    check_p(fit_p_gmm(X[idx], V[idx]), d, 0.01)
    check_p(fit_p_gmm(X[idx], V[idx], weights=np.arange(1.0, 8.0), eps=0.1), d, 0.1)
    Pb = fit_p_baseline(X, V)
    assert abs(np.trace(Pb) - 1.0) < 1e-9
    assert np.linalg.eigvalsh(Pb)[0] >= 0.1 - 1e-9


# ----------------------------------------------------------------------------- optimality


@pytest.mark.parametrize("d,seed", [(2, 0), (2, 5), (3, 1)])
def test_fast_convex_matches_cvxpy_optimum(d, seed):
    X, V = spiral(d=d, seed=seed, noise=0.4)
    for kw in (PLAIN, {"weighting": "normalized", "margin": 0.05, "reweight_iterations": 0}):
        P = fit_p_convex(X, V, **kw)
        Pc = fit_p_convex_cvxpy(X, V, **kw)
        hk = {"weighting": kw["weighting"], "margin": kw["margin"]}
        j, jc = hinge_objective(P, X, V, **hk), hinge_objective(Pc, X, V, **hk)
        assert jc > 1e-3  # a non-trivial problem
        assert j <= jc * (1.0 + 1e-2) + 1e-9
        assert j == pytest.approx(jc, rel=1e-3)


def test_fast_gmm_matches_cvxpy_optimum():
    X, V = spiral(noise=0.6, seed=4)
    idx = np.linspace(0, len(X) - 1, 9).astype(int)
    for margin in (0.0, 0.1, 0.4):
        P = fit_p_gmm(X[idx], V[idx], margin=margin)
        Pc = fit_p_gmm_cvxpy(X[idx], V[idx], margin=margin)
        j = hinge_objective(P, X[idx], V[idx], weighting="normalized", margin=margin)
        jc = hinge_objective(Pc, X[idx], V[idx], weighting="normalized", margin=margin)
        assert j <= jc * (1.0 + 1e-2) + 1e-7


def test_fast_convex_matches_cvxpy_on_lasa(datasets_dir):
    X, V = lasa(datasets_dir, "Sshape")
    P = fit_p_convex(X, V, **PLAIN)
    Pc = fit_p_convex_cvxpy(X, V, **PLAIN)
    j, jc = hinge_objective(P, X, V), hinge_objective(Pc, X, V)
    assert jc > 0.1
    assert j == pytest.approx(jc, rel=1e-3)


def test_reweighting_never_increases_the_violation_count():
    for seed in range(4):
        X, V = spiral(seed=seed, noise=0.8)
        base = dict(weighting="normalized", margin=0.05)
        v0 = violation_rate(fit_p_convex(X, V, reweight_iterations=0, **base), X, V)
        v2 = violation_rate(fit_p_convex(X, V, reweight_iterations=2, **base), X, V)
        assert v2 <= v0 + 1e-12


# ----------------------------------------------------------------------------- violation rate


def test_violation_rate_definition():
    P = np.eye(2) / 2
    X = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 0.0], [2.0, 0.0], [0.0, 1.0]])
    V = np.array([[-1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 0.0], [0.0, -2.0]])
    # informative rows: 0 (decreasing), 1 (increasing), 2 (orthogonal: Vdot = 0, a violation),
    # 5 (decreasing); rows 3 (x = 0) and 4 (xdot = 0) are excluded
    assert violation_rate(P, X, V) == pytest.approx(2 / 4)
    with pytest.raises(InvalidInputError, match="No point"):
        violation_rate(P, np.zeros((3, 2)), V[:3])


def test_violation_rates_on_lasa_are_sane(datasets_dir):
    rates_convex, rates_gmm, rates_identity = [], [], []
    from emp_core.ds.gmm import fit_damm

    for name in ("Angle", "CShape", "Sshape", "Worm", "heee"):
        X, V = lasa(datasets_dir, name)
        rates_convex.append(violation_rate(fit_p_convex(X, V), X, V))
        cl = fit_damm(X, V)  # LASA attractor = origin: X is also absolute
        lab = np.asarray(cl.labels)
        mv = np.stack([V[lab == k].mean(axis=0) for k in range(cl.n_components)])
        rates_gmm.append(violation_rate(fit_p_gmm(np.asarray(cl.mixture.means), mv), X, V))
        rates_identity.append(violation_rate(np.eye(2) / 2, X, V))
    for r in (rates_convex, rates_gmm):
        assert all(0.0 <= v <= 0.6 for v in r)
    # learning P must beat the naive V = |x|^2 and the data-point fit must beat the GMM one
    assert np.mean(rates_convex) < np.mean(rates_identity)
    assert np.mean(rates_convex) <= np.mean(rates_gmm) + 0.02
    assert np.mean(rates_convex) < 0.2


# ----------------------------------------------------------------------------- inputs


def test_bad_inputs_raise():
    X, V = spiral()
    with pytest.raises(InvalidInputError, match="x_rel with shape"):
        fit_p_convex(X[:, :1], V[:, :1])
    with pytest.raises(InvalidInputError, match="xdot with shape"):
        fit_p_convex(X, V[:-1])
    Xn = X.copy()
    Xn[3, 0] = np.nan
    with pytest.raises(InvalidInputError, match="finite"):
        fit_p_convex(Xn, V)
    with pytest.raises(InvalidInputError, match="eps < 1/d"):
        fit_p_convex(X, V, eps=0.5)
    with pytest.raises(InvalidInputError, match="eps < 1/d"):
        fit_p_convex(X, V, eps=0.0)
    with pytest.raises(InvalidInputError, match="weighting"):
        fit_p_convex(X, V, weighting="cosine")
    with pytest.raises(InvalidInputError, match="margin"):
        fit_p_convex(X, V, margin=-0.1)
    with pytest.raises(InvalidInputError, match="reweight_iterations"):
        fit_p_convex(X, V, reweight_iterations=1.5)
    with pytest.raises(InvalidInputError, match="No point"):
        fit_p_convex(X, np.zeros_like(V))
    with pytest.raises(InvalidInputError, match="weights"):
        fit_p_gmm(X[:5], V[:5], weights=[1.0, 2.0])
    with pytest.raises(InvalidInputError, match="means_rel with shape"):
        fit_p_gmm(X[:5, 0], V[:5, 0])
    with pytest.raises(InvalidInputError, match="min_eig"):
        fit_p_baseline(X, V, min_eig=0.6)
    with pytest.raises(InvalidInputError, match="P with shape"):
        violation_rate(np.eye(3), X, V)


def test_no_caller_mutation_and_read_only_inputs():
    X, V = spiral(d=3)
    X.setflags(write=False)
    V.setflags(write=False)
    X0, V0 = X.copy(), V.copy()
    fit_p_convex(X, V)
    fit_p_gmm(X[:6], V[:6], weights=np.ones(6))
    fit_p_baseline(X, V)
    violation_rate(np.eye(3) / 3, X, V)
    np.testing.assert_array_equal(X, X0)
    np.testing.assert_array_equal(V, V0)

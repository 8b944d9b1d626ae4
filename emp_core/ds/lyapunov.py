"""Quadratic Lyapunov functions (P-QLF) for the position LPV-DS.

The position DS ``f(x) = sum_k gamma_k(x) A_k (x - x*)`` is certified by the Lyapunov
function ``V(x) = (x - x*)^T P (x - x*)`` with P symmetric positive definite. P is
estimated from demonstration data first, then the ``A_k`` are fitted subject to
``A_k^T P + P A_k <= -eps I`` (:mod:`emp_core.ds.lmi`). A good P is one for which the
demonstrated velocities already decrease V: ``Vdot_i = 2 xdot_i^T P x_i < 0`` at the
demonstrated points (``x_i`` = position relative to the attractor).

Three estimators (the three rows of Table I of the Elastic Motion Policy paper):

* :func:`fit_p_baseline` -- the original non-convex P-QLF of LPV-DS (Figueroa & Billard
  2018, after Khansari-Zadeh & Billard 2014), solved with SciPy's SLSQP.
* :func:`fit_p_convex` -- the convex P-QLF: minimise ``sum_i ReLU(xdot_i^T P x_i)`` over
  ``{P symmetric, trace P = 1, P >= eps I}``, here with a small custom interior-point
  solver (no cvxpy; see below). :func:`fit_p_convex_cvxpy` is the same problem through
  cvxpy + Clarabel, the reference.
* :func:`fit_p_gmm` -- the GMM-informed convex P-QLF: the same problem on the K Gaussian
  means and the mean velocity of each Gaussian (:func:`fit_p_gmm_cvxpy`: reference).

Normalisation
-------------
The hinge objective is homogeneous in P, so P needs a scale: ``trace P = 1``. The
positivity bound is a TRUE eigenvalue bound ``lambda_min(P) >= eps`` with
``0 < eps < 1/d`` (default :data:`DEFAULT_EPS` = 0.01, hence ``cond(P) <= (1 - (d-1) eps)
/ eps``, 99 in 2-D). (The published cvxpy code writes ``P >> 1e-3``, which cvxpy reads as
``P - 1e-3 * ones((d, d)) >= 0``, an element-wise shift, not an eigenvalue bound.)

Convex family and the refinement
--------------------------------
All convex estimators minimise, over that set,

    J(P) = sum_i w_i ReLU(s_i(P) / n_i + margin),     s_i(P) = xdot_i^T P x_i,

with ``n_i = |x_i| |xdot_i|`` (``weighting="normalized"``: each point's score is the
cosine-like ``s_i / n_i`` in [-1, 1], so every point counts alike) or ``n_i`` = the mean
of ``|x_i| |xdot_i|`` (``weighting="uniform"``: the plain ``sum_i ReLU(xdot_i^T P x_i)``
up to a constant factor), a relative ``margin >= 0`` (hinge with margin) and weights
``w_i`` (1 at first). The plain published problem is ``weighting="uniform", margin=0,
reweight_iterations=0``.

The ReLU sum is a convex surrogate of the number of violating points. With
``reweight_iterations = R > 0`` the problem is re-solved R times with weights
``w_i = 1 / (ReLU(s_i(P_prev) / n_i + margin) + reweight_delta)``: a
majorise-minimise step for ``sum_i log(ReLU(.) + reweight_delta)``, which, like
reweighted l1 for sparsity, approaches the count (points far on the wrong side lose
weight, points near the boundary gain it). Among the 1 + R solutions the one with the
fewest violations on the data is returned (so the refinement never increases the
violation count). Defaults: normalized weighting, margin 0.05 and one reweighting for
:func:`fit_p_convex`; normalized weighting, margin 0.1 and no reweighting for
:func:`fit_p_gmm` (chosen on LASA, ``benchmarks/lasa_table1.py``).

Solver
------
The convex problems are small conic programs in the m = d(d+1)/2 - 1 free parameters of P
(2 in 2-D, 5 in 3-D), solved by a primal-dual interior-point method
(:mod:`emp_core.ds.lyapunov_ipm`) to a relative duality gap of ``tol`` (default 1e-9, i.e. at
the optimum to ~9 digits); the returned P satisfies the constraints exactly.

Violation rate
--------------
:func:`violation_rate` counts the points with ``2 xdot_i^T P x_i >= 0``. Points with
``xdot_i = 0`` or ``x_i = 0`` (to 1e-12 of the largest norm) are excluded from both the
count and the total: ``Vdot = 0`` there for every P, so they say nothing about P (the
last LASA sample of each demonstration is such a point).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError, OptimizationError

from . import ipm_kernels
from .lyapunov_ipm import hinge_coefficients, solve_gmm_hinge, solve_hinge

__all__ = [
    "DEFAULT_EPS",
    "DEFAULT_BASELINE_MIN_EIG",
    "DEFAULT_BASELINE_W",
    "fit_p_baseline",
    "fit_p_convex",
    "fit_p_convex_cvxpy",
    "fit_p_gmm",
    "fit_p_gmm_cvxpy",
    "hinge_objective",
    "violation_rate",
    "lyapunov_values",
]

#: Default eigenvalue bound of the convex estimators: lambda_min(P) >= eps, trace P = 1.
DEFAULT_EPS = 1e-2
#: Relative hinge margin of :func:`fit_p_convex` (cosine units for normalized weighting).
DEFAULT_CONVEX_MARGIN = 0.05
#: Re-weightings of :func:`fit_p_convex` (1 + this many convex solves).
DEFAULT_CONVEX_REWEIGHT = 1
#: Relative hinge margin of :func:`fit_p_gmm`.
DEFAULT_GMM_MARGIN = 0.1
#: Offset of the reweighting weights ``1 / (ReLU(.) + delta)``.
DEFAULT_REWEIGHT_DELTA = 0.05
#: Interior-point stopping tolerance on the relative duality gap.
DEFAULT_TOL = 1e-9
#: Baseline (non-convex) P-QLF: eigenvalue bound and weight of the non-violating points.
DEFAULT_BASELINE_MIN_EIG = 0.1
DEFAULT_BASELINE_W = 1e-4

_ZERO_REL = 1e-12
_NO_INFORMATIVE = "No point with both x != x* and xdot != 0: P is undetermined"
_WEIGHTINGS = ("normalized", "uniform")


# --------------------------------------------------------------------------- checks


def _check_pairs(
    x_rel: npt.ArrayLike, xdot: npt.ArrayLike, names: tuple[str, str] = ("x_rel", "xdot")
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    # read-only below (no copies needed)
    X = np.asarray(x_rel, dtype=float)
    V = np.asarray(xdot, dtype=float)
    if X.ndim != 2 or X.shape[1] not in (2, 3):
        raise InvalidInputError(f"Expected {names[0]} with shape (N, 2) or (N, 3), got {X.shape}")
    if V.shape != X.shape:
        raise InvalidInputError(f"Expected {names[1]} with shape {X.shape}, got {V.shape}")
    if X.shape[0] < 1:
        raise InvalidInputError(f"Expected at least one point in {names[0]}")
    if not (np.isfinite(X).all() and np.isfinite(V).all()):
        raise InvalidInputError(f"Expected finite {names[0]} and {names[1]}")
    return X, V


def _check_eps(eps: float, d: int) -> float:
    e = float(eps)
    if not (0.0 < e < 1.0 / d):
        raise InvalidInputError(f"Expected 0 < eps < 1/d = {1.0 / d:.4g}, got {eps}")
    return e


def _check_options(
    weighting: str, margin: float, reweight_iterations: int, reweight_delta: float, tol: float
) -> tuple[float, int, float, float]:
    if weighting not in _WEIGHTINGS:
        raise InvalidInputError(f"Expected weighting in {_WEIGHTINGS}, got {weighting!r}")
    m = float(margin)
    if not (m >= 0.0 and math.isfinite(m)):
        raise InvalidInputError(f"Expected a finite margin >= 0, got {margin}")
    if int(reweight_iterations) != reweight_iterations or reweight_iterations < 0:
        raise InvalidInputError(
            f"Expected an integer reweight_iterations >= 0, got {reweight_iterations}"
        )
    rd = float(reweight_delta)
    if not (rd > 0.0 and math.isfinite(rd)):
        raise InvalidInputError(f"Expected reweight_delta > 0, got {reweight_delta}")
    t = float(tol)
    if not (0.0 < t < 1e-2):
        raise InvalidInputError(f"Expected 0 < tol < 1e-2, got {tol}")
    return m, int(reweight_iterations), rd, t


def _informative(X: NDArray[np.float64], V: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Points whose Vdot depends on P: x != 0 and xdot != 0 (relative to the largest norm)."""
    nx = np.linalg.norm(X, axis=1)
    nv = np.linalg.norm(V, axis=1)
    return (nx > _ZERO_REL * max(nx.max(), 1e-300)) & (nv > _ZERO_REL * max(nv.max(), 1e-300))


def _check_p(P: npt.ArrayLike, d: int) -> NDArray[np.float64]:
    Pm = np.asarray(P, dtype=float)
    if Pm.shape != (d, d):
        raise InvalidInputError(f"Expected P with shape ({d}, {d}), got {Pm.shape}")
    if not np.all(np.isfinite(Pm)):
        raise InvalidInputError("Expected a finite P")
    return Pm


# --------------------------------------------------------------------------- metrics


def violation_rate(P: npt.ArrayLike, x_rel: npt.ArrayLike, xdot: npt.ArrayLike) -> float:
    """Share of points at which the demonstrated velocity does not decrease V.

    Parameters
    ----------
    P : array-like, shape (d, d)
        Lyapunov matrix of ``V(x) = (x - x*)^T P (x - x*)``.
    x_rel : array-like, shape (N, d)
        Positions relative to the attractor, ``x - x*`` (any length unit).
    xdot : array-like, shape (N, d)
        Velocities at those positions (same unit per second).

    Returns
    -------
    float
        In [0, 1]: share of the informative points with ``2 xdot_i^T P x_i >= 0``. Points
        with ``xdot_i = 0`` or ``x_i = 0`` (to 1e-12 of the largest norm) are excluded
        (``Vdot = 0`` there whatever P); see the module docstring.

    Raises
    ------
    InvalidInputError
        Bad shapes, non-finite values, or no informative point.
    """
    X, V = _check_pairs(x_rel, xdot)
    Pm = _check_p(P, X.shape[1])
    ok = _informative(X, V)
    if not np.any(ok):
        raise InvalidInputError("No point with both x != x* and xdot != 0")
    s = np.einsum("ij,jk,ik->i", V[ok], Pm, X[ok])
    return float(np.mean(s >= 0.0))


def lyapunov_values(P: npt.ArrayLike, x_rel: npt.ArrayLike) -> NDArray[np.float64]:
    """(N,) values ``V_i = x_i^T P x_i`` for ``x_rel`` (N, d) relative to the attractor."""
    X = np.asarray(x_rel, dtype=float)
    if X.ndim != 2:
        raise InvalidInputError(f"Expected x_rel with shape (N, d), got {X.shape}")
    Pm = _check_p(P, X.shape[1])
    return np.einsum("ij,jk,ik->i", X, Pm, X)


def _scores_scale(
    X: NDArray[np.float64], V: NDArray[np.float64], weighting: str
) -> NDArray[np.float64]:
    nn = np.linalg.norm(X, axis=1) * np.linalg.norm(V, axis=1)
    if weighting == "normalized":
        return nn
    return np.full(X.shape[0], nn.mean())


def hinge_objective(
    P: npt.ArrayLike,
    x_rel: npt.ArrayLike,
    xdot: npt.ArrayLike,
    *,
    weighting: str = "uniform",
    margin: float = 0.0,
    weights: npt.ArrayLike | None = None,
) -> float:
    """Value of ``J(P) = sum_i w_i ReLU(xdot_i^T P x_i / n_i + margin)`` (module docstring).

    Only informative points (x_i != 0, xdot_i != 0) enter, as in the estimators.
    ``weights`` (N,) default 1. With the defaults this is ``sum_i ReLU(xdot_i^T P x_i)``
    divided by the mean of ``|x_i| |xdot_i|``.
    """
    X, V = _check_pairs(x_rel, xdot)
    Pm = _check_p(P, X.shape[1])
    if weighting not in _WEIGHTINGS:
        raise InvalidInputError(f"Expected weighting in {_WEIGHTINGS}, got {weighting!r}")
    w = np.ones(X.shape[0]) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (X.shape[0],):
        raise InvalidInputError(f"Expected weights with shape ({X.shape[0]},), got {w.shape}")
    ok = _informative(X, V)
    X, V, w = X[ok], V[ok], w[ok]
    n = _scores_scale(X, V, weighting)
    s = np.einsum("ij,jk,ik->i", V, Pm, X) / n
    return float(np.sum(w * np.maximum(s + float(margin), 0.0)))


def _fit_hinge_family(
    X, V, *, eps, weighting, margin, reweight_iterations, reweight_delta, tol, base_weights=None
) -> NDArray[np.float64]:
    d = X.shape[1]

    def solve(X, V, n, w):
        G, c = hinge_coefficients(X, V, w / n)
        return solve_hinge(G, c + w * margin, d, eps, tol)[0]

    return _reweighted(
        X, V, weighting, margin, reweight_iterations, reweight_delta, base_weights, solve
    )


def _reweighted(X, V, weighting, margin, reweight_iterations, reweight_delta, base_weights, solve):
    """The hinge problem on the informative points, re-solved with weights ``w0 / (score^+
    + delta)``; ``solve(X, V, n, w)`` -> P. Returns the P with the fewest violations."""
    ok = _informative(X, V)
    if not ok.any():
        raise InvalidInputError(_NO_INFORMATIVE)
    X, V = X[ok], V[ok]
    w0 = np.ones(X.shape[0]) if base_weights is None else base_weights[ok]
    n = _scores_scale(X, V, weighting)
    best_P, best_count = None, None
    w = w0
    for r in range(reweight_iterations + 1):
        P = solve(X, V, n, w)
        if reweight_iterations == 0:
            return P  # the only candidate
        s = np.einsum("ij,jk,ik->i", V, P, X)
        count = int(np.count_nonzero(s >= 0.0))
        if best_count is None or count < best_count:
            best_P, best_count = P, count
        if r < reweight_iterations:
            w = w0 / (np.maximum(s / n + margin, 0.0) + reweight_delta)
    assert best_P is not None
    return best_P


def fit_p_convex(
    x_rel: npt.ArrayLike,
    xdot: npt.ArrayLike,
    *,
    eps: float = DEFAULT_EPS,
    weighting: str = "normalized",
    margin: float = DEFAULT_CONVEX_MARGIN,
    reweight_iterations: int = DEFAULT_CONVEX_REWEIGHT,
    reweight_delta: float = DEFAULT_REWEIGHT_DELTA,
    tol: float = DEFAULT_TOL,
) -> NDArray[np.float64]:
    """Convex P-QLF on the data points (fast interior-point solver, no cvxpy).

    Minimises the hinge objective of the module docstring over ``{P = P^T, trace P = 1,
    P >= eps I}``.

    Parameters
    ----------
    x_rel : array-like, shape (N, d), d in {2, 3}
        Demonstrated positions relative to the attractor, ``x - x*`` (any length unit).
    xdot : array-like, shape (N, d)
        Demonstrated velocities (length unit / s). Points with x = 0 or xdot = 0 are ignored.
    eps : float
        Eigenvalue bound, ``0 < eps < 1/d`` (default :data:`DEFAULT_EPS`).
    weighting : {"normalized", "uniform"}
        Score normalisation ``n_i`` (module docstring).
    margin : float
        Relative hinge margin, >= 0.
    reweight_iterations : int
        Number of reweighted re-solves (0 = the plain convex problem).
    reweight_delta : float
        Offset of the reweighting weights, > 0.
    tol : float
        Relative duality-gap tolerance of the interior-point method.

    Returns
    -------
    NDArray, shape (d, d)
        Symmetric P with trace 1 and eigenvalues >= eps.

    Raises
    ------
    InvalidInputError
        Bad shapes or values, no informative point.
    OptimizationError
        The interior-point method did not converge.
    """
    X, V = _check_pairs(x_rel, xdot)
    e = _check_eps(eps, X.shape[1])
    m, r, rd, t = _check_options(weighting, margin, reweight_iterations, reweight_delta, tol)
    return _fit_hinge_family(
        X, V, eps=e, weighting=weighting, margin=m, reweight_iterations=r, reweight_delta=rd, tol=t
    )


def _cvxpy_hinge(X, V, n, w, margin, eps):
    import cvxpy as cp

    d = X.shape[1]
    P = cp.Variable((d, d), symmetric=True)
    s = cp.sum(cp.multiply(V @ P, X), axis=1)
    obj = cp.sum(cp.multiply(w, cp.pos(cp.multiply(1.0 / n, s) + margin)))
    prob = cp.Problem(cp.Minimize(obj), [P - eps * np.eye(d) >> 0, cp.trace(P) == 1.0])
    try:
        prob.solve(solver=cp.CLARABEL)
    except cp.SolverError as exc:
        raise OptimizationError(f"cvxpy P-QLF failed: {exc}") from exc
    if prob.status not in ("optimal", "optimal_inaccurate") or P.value is None:
        raise OptimizationError(f"cvxpy P-QLF failed (status {prob.status})")
    Pv = np.asarray(P.value)
    return 0.5 * (Pv + Pv.T)


def _fit_hinge_family_cvxpy(
    X, V, *, eps, weighting, margin, reweight_iterations, reweight_delta, base_weights=None
):
    def solve(X, V, n, w):
        return _cvxpy_hinge(X, V, n, w, margin, eps)

    return _reweighted(
        X, V, weighting, margin, reweight_iterations, reweight_delta, base_weights, solve
    )


def fit_p_convex_cvxpy(
    x_rel: npt.ArrayLike,
    xdot: npt.ArrayLike,
    *,
    eps: float = DEFAULT_EPS,
    weighting: str = "normalized",
    margin: float = DEFAULT_CONVEX_MARGIN,
    reweight_iterations: int = DEFAULT_CONVEX_REWEIGHT,
    reweight_delta: float = DEFAULT_REWEIGHT_DELTA,
) -> NDArray[np.float64]:
    """Reference: :func:`fit_p_convex`'s problem written in cvxpy, solved by Clarabel.

    Same parameters and result (up to solver accuracy) as :func:`fit_p_convex`; the
    eigenvalue bound is written ``P - eps I >> 0``. Raises OptimizationError when the
    solver fails.
    """
    X, V = _check_pairs(x_rel, xdot)
    e = _check_eps(eps, X.shape[1])
    m, r, rd, _ = _check_options(weighting, margin, reweight_iterations, reweight_delta, 1e-9)
    return _fit_hinge_family_cvxpy(
        X, V, eps=e, weighting=weighting, margin=m, reweight_iterations=r, reweight_delta=rd
    )


def _check_gmm(means_rel, mean_velocities, weights):
    X, V = _check_pairs(means_rel, mean_velocities, ("means_rel", "mean_velocities"))
    if weights is None:
        return X, V, None
    w = np.array(weights, dtype=float, copy=True)
    if w.shape != (X.shape[0],) or not np.all(np.isfinite(w)) or np.any(w <= 0.0):
        raise InvalidInputError(f"Expected positive finite weights with shape ({X.shape[0]},)")
    return X, V, w


def fit_p_gmm(
    means_rel: npt.ArrayLike,
    mean_velocities: npt.ArrayLike,
    *,
    weights: npt.ArrayLike | None = None,
    eps: float = DEFAULT_EPS,
    weighting: str = "normalized",
    margin: float = DEFAULT_GMM_MARGIN,
    reweight_iterations: int = 0,
    reweight_delta: float = DEFAULT_REWEIGHT_DELTA,
    tol: float = DEFAULT_TOL,
) -> NDArray[np.float64]:
    """GMM-informed convex P-QLF: the convex problem on one point per Gaussian.

    Parameters
    ----------
    means_rel : array-like, shape (K, d), d in {2, 3}
        Gaussian means relative to the attractor, ``mu_k - x*``.
    mean_velocities : array-like, shape (K, d)
        Mean demonstrated velocity of each Gaussian (e.g. of the samples it owns).
    weights : array-like, shape (K,), optional
        Positive per-Gaussian weights ``w_k`` of the hinge terms (default 1).
    eps, weighting, margin, reweight_iterations, reweight_delta, tol
        As in :func:`fit_p_convex` (defaults: normalized, margin 0.1, no reweighting).

    Returns
    -------
    NDArray, shape (d, d)
        Symmetric P with trace 1 and eigenvalues >= eps.
    """
    X, V, w = _check_gmm(means_rel, mean_velocities, weights)
    e = _check_eps(eps, X.shape[1])
    m, r, rd, t = _check_options(weighting, margin, reweight_iterations, reweight_delta, tol)
    if weighting == "normalized" and r == 0 and ipm_kernels.use_kernel(None):
        # one solve: set up and solved by the compiled kernels (equal up to rounding)
        P = solve_gmm_hinge(X, V, np.ones(X.shape[0]) if w is None else w, m, _ZERO_REL, e, t)
        if P is None:
            raise InvalidInputError(_NO_INFORMATIVE)
        return P
    return _fit_hinge_family(
        X,
        V,
        eps=e,
        weighting=weighting,
        margin=m,
        reweight_iterations=r,
        reweight_delta=rd,
        tol=t,
        base_weights=w,
    )


def fit_p_gmm_cvxpy(
    means_rel: npt.ArrayLike,
    mean_velocities: npt.ArrayLike,
    *,
    weights: npt.ArrayLike | None = None,
    eps: float = DEFAULT_EPS,
    weighting: str = "normalized",
    margin: float = DEFAULT_GMM_MARGIN,
    reweight_iterations: int = 0,
    reweight_delta: float = DEFAULT_REWEIGHT_DELTA,
) -> NDArray[np.float64]:
    """Reference: :func:`fit_p_gmm`'s problem in cvxpy + Clarabel (same parameters)."""
    X, V, w = _check_gmm(means_rel, mean_velocities, weights)
    e = _check_eps(eps, X.shape[1])
    m, r, rd, _ = _check_options(weighting, margin, reweight_iterations, reweight_delta, 1e-9)
    return _fit_hinge_family_cvxpy(
        X,
        V,
        eps=e,
        weighting=weighting,
        margin=m,
        reweight_iterations=r,
        reweight_delta=rd,
        base_weights=w,
    )


# --------------------------------------------------------------------------- baseline


def _baseline_objective(theta, X, V, nv, iu, w, d):
    P = np.zeros((d, d))
    P[iu] = theta
    P = P + np.triu(P, 1).T
    PX = X @ P  # rows (P x_i)^T
    num = np.einsum("ij,ij->i", V, PX)
    npx = np.linalg.norm(PX, axis=1)
    den = npx * nv
    psi = num / den
    viol = psi > 0.0
    coef = np.where(viol, 1.0, -w)
    J = float(np.sum(coef * psi * psi))
    # dpsi/dP = sym(v x^T)/den - num/(den * |Px|^2) sym((P x) x^T)   (per point, then summed)
    a = 2.0 * coef * psi / den  # dJ/dnum
    b = -2.0 * coef * psi * num / (den * npx * npx)  # dJ/d(|Px|^2)/2 ... see below
    # d num = v^T dP x ;  d |Px|^2 / 2 = (Px)^T dP x
    M = (V * a[:, None]).T @ X + (PX * b[:, None]).T @ X
    Msym = 0.5 * (M + M.T)
    grad_full = 2.0 * Msym - np.diag(np.diag(Msym))  # derivative w.r.t. upper-triangle entries
    return J, grad_full[iu]


def fit_p_baseline(
    x_rel: npt.ArrayLike,
    xdot: npt.ArrayLike,
    *,
    w: float = DEFAULT_BASELINE_W,
    min_eig: float = DEFAULT_BASELINE_MIN_EIG,
    max_iter: int = 1000,
    ftol: float = 1e-10,
) -> NDArray[np.float64]:
    """The original non-convex P-QLF of LPV-DS (the Table I baseline).

    Minimises ``J(P) = sum_{psi_i > 0} psi_i^2 - w sum_{psi_i <= 0} psi_i^2`` with
    ``psi_i = Vdot_i / (|grad V(x_i)| |xdot_i|) = xdot_i^T P x_i / (|P x_i| |xdot_i|)``
    subject to ``trace P = 1`` and every eigenvalue of P ``>= min_eig``, over the
    d(d+1)/2 entries of symmetric P, with SciPy's SLSQP (analytic gradients, eigenvalue
    constraints with their gradients ``v v^T``), started from ``P = I/d``. Non-convex:
    a local optimum.

    Parameters
    ----------
    x_rel, xdot : array-like, shape (N, d)
        As in :func:`fit_p_convex`; points with x = 0 or xdot = 0 are ignored.
    w : float
        Weight of the non-violating points, >= 0 (default 1e-4).
    min_eig : float
        Eigenvalue bound, ``0 <= min_eig < 1/d`` (default 0.1).
    max_iter, ftol : SLSQP iteration limit and tolerance.

    Returns
    -------
    NDArray, shape (d, d)
        Symmetric P, trace 1, eigenvalues >= min_eig (to SLSQP's constraint tolerance,
        then clipped exactly).
    """
    from scipy.optimize import minimize

    X, V = _check_pairs(x_rel, xdot)
    d = X.shape[1]
    wv = float(w)
    if not (wv >= 0.0 and math.isfinite(wv)):
        raise InvalidInputError(f"Expected w >= 0, got {w}")
    me = float(min_eig)
    if not (0.0 <= me < 1.0 / d):
        raise InvalidInputError(f"Expected 0 <= min_eig < 1/d, got {min_eig}")
    ok = _informative(X, V)
    if not ok.any():
        raise InvalidInputError(_NO_INFORMATIVE)
    X, V = X[ok], V[ok]
    nv = np.linalg.norm(V, axis=1)
    iu = np.triu_indices(d)
    diag_mask = (iu[0] == iu[1]).astype(float)

    def unpack(theta):
        P = np.zeros((d, d))
        P[iu] = theta
        return P + np.triu(P, 1).T

    def eig_con(theta):
        return np.linalg.eigvalsh(unpack(theta)) - me

    def eig_jac(theta):
        _, U = np.linalg.eigh(unpack(theta))
        rows = []
        for j in range(d):
            vv = np.outer(U[:, j], U[:, j])
            g = 2.0 * vv - np.diag(np.diag(vv))
            rows.append(g[iu])
        return np.array(rows)

    cons = [
        {
            "type": "eq",
            "fun": lambda th: np.array([th @ diag_mask - 1.0]),
            "jac": lambda th: diag_mask[None, :],
        },
        {"type": "ineq", "fun": eig_con, "jac": eig_jac},
    ]
    theta0 = (np.eye(d) / d)[iu]
    res = minimize(
        _baseline_objective,
        theta0,
        args=(X, V, nv, iu, wv, d),
        jac=True,
        method="SLSQP",
        constraints=cons,
        options={"maxiter": int(max_iter), "ftol": float(ftol)},
    )
    if not np.all(np.isfinite(res.x)):
        raise OptimizationError(f"baseline P-QLF failed: {res.message}")
    P = unpack(res.x)
    # exact constraint restoration (SLSQP satisfies them to its tolerance only)
    lam, U = np.linalg.eigh(P)
    P = (U * _project_capped_simplex(lam, me)) @ U.T
    return 0.5 * (P + P.T)


def _project_capped_simplex(lam: NDArray[np.float64], lower: float) -> NDArray[np.float64]:
    """Euclidean projection of ``lam`` onto ``{l : sum l = 1, l >= lower}``."""
    # l = max(lam - tau, lower); find tau with sum = 1 (piecewise linear, decreasing in tau)
    y = np.sort(lam - lower)[::-1]
    target = 1.0 - lower * lam.size
    css = np.cumsum(y)
    k = np.arange(1, lam.size + 1)
    cond = y - (css - target) / k > 0
    r = int(np.nonzero(cond)[0][-1])
    tau = (css[r] - target) / (r + 1)
    return np.maximum(lam - lower - tau, 0.0) + lower

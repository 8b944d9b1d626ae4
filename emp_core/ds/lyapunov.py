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
:func:`fit_p_gmm` (measured on LASA in ``benchmarks/lasa_table1.py``).

Solver
------
With ``P = I/d + sum_j p_j E_j`` (E_j an orthonormal basis of the trace-free symmetric
matrices, m = d(d+1)/2 - 1 parameters: 2 in 2-D, 5 in 3-D) the problem is the small conic
program ``min 1^T t  s.t.  t >= c + G p,  t >= 0,  P(p) - eps I >= 0`` (N linear pairs and
one d x d semidefinite block). It is solved by a Mehrotra predictor-corrector primal-dual
interior-point method (HKM direction for the semidefinite block) that eliminates the N
slack/epigraph variables in closed form, so each iteration costs O(N m^2) plus an m x m
solve. It stops when the duality gap is below ``tol * (1 + |J|)`` (default 1e-9), i.e. at
the optimum to ~9 digits, and the returned P satisfies the constraints exactly (strictly
interior, trace 1 up to rounding).

Violation rate
--------------
:func:`violation_rate` counts the points with ``2 xdot_i^T P x_i >= 0``. Points with
``xdot_i = 0`` or ``x_i = 0`` (to 1e-12 of the largest norm) are excluded from both the
count and the total: ``Vdot = 0`` there for every P, so they say nothing about P (the
last LASA sample of each demonstration is such a point).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray
from scipy.linalg.lapack import dgesv as _dgesv
from scipy.linalg.lapack import dgetrf as _dgetrf
from scipy.linalg.lapack import dgetrs as _dgetrs
from scipy.linalg.lapack import dsyev as _dsyev

from emp_core.exceptions import InvalidInputError, OptimizationError

from .lmi import _inv_sym as _inv_sym_stack
from .lmi import _min_gen_eig as _min_gen_eig_stack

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
_WEIGHTINGS = ("normalized", "uniform")
_MAX_ITER = 100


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


# --------------------------------------------------------------------------- solver


@lru_cache(maxsize=8)
def _trace_free_basis(d: int) -> NDArray[np.float64]:
    """(m, d, d) orthonormal (Frobenius) basis of the symmetric trace-free d x d matrices."""
    basis = []
    for i in range(d - 1):
        E = np.zeros((d, d))
        E[np.arange(i + 1), np.arange(i + 1)] = 1.0
        E[i + 1, i + 1] = -(i + 1.0)
        basis.append(E / np.linalg.norm(E))
    for i in range(d):
        for j in range(i + 1, d):
            E = np.zeros((d, d))
            E[i, j] = E[j, i] = math.sqrt(0.5)
            basis.append(E)
    out = np.array(basis)
    out.setflags(write=False)
    return out


def _hinge_coefficients(
    X: NDArray[np.float64], V: NDArray[np.float64], scale: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """G (N, m), c (N,) with ``(xdot_i^T P(p) x_i) * scale_i = c_i + G_i . p``."""
    d = X.shape[1]
    E = _trace_free_basis(d)
    c = np.einsum("ij,ij->i", X, V) * (scale / d)
    if d == 2:
        r = math.sqrt(0.5)
        G = np.empty((X.shape[0], 2))
        G[:, 0] = r * (V[:, 0] * X[:, 0] - V[:, 1] * X[:, 1])
        G[:, 1] = r * (V[:, 0] * X[:, 1] + V[:, 1] * X[:, 0])
        G *= scale[:, None]
    else:
        G = np.einsum("ia,jab,ib->ij", V, E, X) * scale[:, None]
    return G, c


class _Small:
    """Operations on the d x d semidefinite block, generic numpy version (any d)."""

    def __init__(self, d: int) -> None:
        self.d = d
        self.E = np.asarray(_trace_free_basis(d))
        self.m = self.E.shape[0]
        self.Ef = self.E.reshape(self.m, -1)
        self.I = np.eye(d)

    def eye(self, a: float):
        return a * self.I

    def from_p(self, p) -> NDArray[np.float64]:
        return (np.asarray(p) @ self.Ef).reshape(self.d, self.d)

    def estar(self, M) -> NDArray[np.float64]:
        return self.Ef @ np.ravel(M)

    def inv(self, S):
        return np.linalg.inv(S)

    def hs(self, Z, Si) -> NDArray[np.float64]:
        # Hs_jk = tr(E_j Z E_k Si)
        return np.einsum("jab,kba->jk", self.E @ Z, self.E @ Si)

    def symprod(self, A, B, C):
        X = A @ B @ C
        return 0.5 * (X + X.T)

    def vdot(self, A, B) -> float:
        return float(np.vdot(A, B))

    def axpy(self, a: float, X, Y):
        return Y + a * X

    def lincomb(self, a: float, X, b: float, Y, c: float = 0.0, W=None):
        out = a * X + b * Y
        return out if W is None else out + c * W

    def neg(self, X):
        """``-X`` (= ``lincomb(-1, X, 0, X)``)."""
        return -X

    def scale(self, a: float, X):
        """``a X``."""
        return a * X

    def sub(self, X, Y):
        """``X - Y`` (= ``lincomb(1, X, -1, Y)``)."""
        return X - Y

    def min_gen_eig(self, M, dM) -> float:
        """Smallest eigenvalue of M^{-1} dM (M SPD, dM symmetric), closed form."""
        return _min_gen_eig_stack(_inv_sym_stack(M[None]), dM[None])

    def step_pre(self, M, Minv=None):
        """What :meth:`min_gen_eig_pre` needs of M (computed once per iteration)."""
        return M

    def min_gen_eig_pre(self, pre, dM) -> float:
        return self.min_gen_eig(pre, dM)

    def min_eig(self, M) -> float:
        return float(np.linalg.eigvalsh(M)[0])

    def to_array(self, M) -> NDArray[np.float64]:
        return np.asarray(M, dtype=float)

    def factor_m(self, H):
        """LU factors of the m x m Newton matrix (LAPACK getrf: the factorisation of
        ``np.linalg.solve``, done once for the predictor and corrector solves)."""
        lu, piv, info = _dgetrf(H)
        return None if info != 0 else (lu, piv)

    def solve_m(self, F, r) -> NDArray[np.float64]:
        if F is None:  # singular Newton matrix: numerical breakdown (caught by the caller)
            return np.full(r.shape, np.nan)
        x, info = _dgetrs(F[0], F[1], r)
        return x if info == 0 else np.full(r.shape, np.nan)


class _Small2(_Small):
    """The same operations for d = 2 on Python floats: symmetric 2x2 as (a, b, c)."""

    _R = math.sqrt(0.5)

    def __init__(self) -> None:
        super().__init__(2)

    def eye(self, a: float):
        return (a, 0.0, a)

    def from_p(self, p):
        p0, p1 = float(p[0]) * self._R, float(p[1]) * self._R
        return (p0, p1, -p0)

    def estar(self, M):
        a, b, c = M
        return np.array(((a - c) * self._R, 2.0 * b * self._R))

    def inv(self, S):
        a, b, c = S
        det = a * c - b * b
        return (c / det, -b / det, a / det)

    def hs(self, Z, Si):
        # E1 = diag(1, -1) r, E2 = [[0, 1], [1, 0]] r, r = 1/sqrt(2); Hs_jk = tr(E_j Z E_k Si)
        za, zb, zc = Z
        sa, sb, sc = Si
        h11 = 0.5 * (za * sa + zc * sc - 2.0 * zb * sb)
        h22 = 0.5 * (zc * sa + za * sc + 2.0 * zb * sb)
        h12 = 0.5 * (za * sb + zb * sa - zb * sc - zc * sb)
        return np.array(((h11, h12), (h12, h22)))

    def symprod(self, A, B, C):
        a1, b1, c1 = A
        a2, b2, c2 = B
        a3, b3, c3 = C
        # M = A B (general 2x2)
        m11 = a1 * a2 + b1 * b2
        m12 = a1 * b2 + b1 * c2
        m21 = b1 * a2 + c1 * b2
        m22 = b1 * b2 + c1 * c2
        # X = M C
        x11 = m11 * a3 + m12 * b3
        x12 = m11 * b3 + m12 * c3
        x21 = m21 * a3 + m22 * b3
        x22 = m21 * b3 + m22 * c3
        return (x11, 0.5 * (x12 + x21), x22)

    def vdot(self, A, B) -> float:
        return A[0] * B[0] + 2.0 * A[1] * B[1] + A[2] * B[2]

    def axpy(self, a: float, X, Y):
        return (Y[0] + a * X[0], Y[1] + a * X[1], Y[2] + a * X[2])

    def neg(self, X):
        return (-X[0], -X[1], -X[2])

    def scale(self, a: float, X):
        return (a * X[0], a * X[1], a * X[2])

    def sub(self, X, Y):
        return (X[0] - Y[0], X[1] - Y[1], X[2] - Y[2])

    def lincomb(self, a: float, X, b: float, Y, c: float = 0.0, W=None):
        if W is None:
            return (a * X[0] + b * Y[0], a * X[1] + b * Y[1], a * X[2] + b * Y[2])
        return (
            a * X[0] + b * Y[0] + c * W[0],
            a * X[1] + b * Y[1] + c * W[1],
            a * X[2] + b * Y[2] + c * W[2],
        )

    def min_gen_eig(self, M, dM) -> float:
        # roots of det(dM - lam M) = 0
        a, b, c = M
        e, f, g = dM
        qa = a * c - b * b
        qb = a * g + c * e - 2.0 * b * f
        qc = e * g - f * f
        disc = math.sqrt(max(qb * qb - 4.0 * qa * qc, 0.0))
        return (qb - disc) / (2.0 * qa)

    def min_eig(self, M) -> float:
        a, b, c = M
        return 0.5 * (a + c) - math.sqrt(0.25 * (a - c) ** 2 + b * b)

    def to_array(self, M) -> NDArray[np.float64]:
        a, b, c = M
        return np.array(((a, b), (b, c)))

    def factor_m(self, H):
        return H

    def solve_m(self, H, r):
        (h11, h12), (_, h22) = H.tolist()
        r0, r1 = float(r[0]), float(r[1])
        det = h11 * h22 - h12 * h12
        return np.array(((h22 * r0 - h12 * r1) / det, (h11 * r1 - h12 * r0) / det))


def _inv3(m: list[float]) -> list[float]:
    """Inverse of a 3x3 matrix given row-major as 9 floats (cofactors / determinant)."""
    a, b, c, d, e, f, g, h, i = m
    c00, c01, c02 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * c00 + b * c01 + c * c02
    r = 1.0 / det
    return [
        c00 * r, (c * h - b * i) * r, (b * f - c * e) * r,
        c01 * r, (a * i - c * g) * r, (c * d - a * f) * r,
        c02 * r, (b * g - a * h) * r, (a * e - b * d) * r,
    ]  # fmt: skip


_TWO_PI_3 = 2.0 * math.pi / 3.0


def _min_root3(a) -> float:
    """Smallest root of the characteristic polynomial of a 3x3 matrix (9 floats, row-major)
    with real eigenvalues (trigonometric form of the cubic)."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    tr = a0 + a4 + a8
    c1 = a0 * a4 - a1 * a3 + a0 * a8 - a2 * a6 + a4 * a8 - a5 * a7
    det = a0 * (a4 * a8 - a5 * a7) - a1 * (a3 * a8 - a5 * a6) + a2 * (a3 * a7 - a4 * a6)
    q = tr / 3.0
    p3 = max(q * q - c1 / 3.0, 0.0)
    s = math.sqrt(p3)
    den = 2.0 * s * p3
    if den <= 1e-300:
        return q
    r = c1 * q - 2.0 * q**3 - det
    arg = min(max(-r / den, -1.0), 1.0)
    return q + 2.0 * s * math.cos(math.acos(arg) / 3.0 + _TWO_PI_3)


class _Small3(_Small):
    """The d = 3 block with the step length in closed form on Python floats (numpy's
    per-call overhead dominates for one 3x3 matrix). The inverse (HKM direction) and
    ``min_eig`` (feasibility test) stay LAPACK's: the cofactor inverse and the cubic's
    smallest root lose digits near the boundary, which stalls the method. They call LAPACK
    directly (``gesv`` as ``np.linalg.inv``, ``syev`` without vectors): numpy's wrappers
    cost 3-6x the factorisation of a 3x3 matrix."""

    def __init__(self) -> None:
        super().__init__(3)
        # Hs_jk = tr(E_j Z E_k Si) = sum_{abce} E_j[a, b] E_k[c, e] Z[b, c] Si[e, a]:
        # one (m^2, 81) matrix applied to the outer product of vec Z and vec Si
        E = self.E
        m = self.m
        self._hs_op = np.einsum("jab,kce->jkbcea", E, E).reshape(m * m, 81)
        self._eye = np.eye(3)

    def inv(self, S):
        lu, piv, x, info = _dgesv(S, self._eye)
        if info != 0:
            raise np.linalg.LinAlgError("Singular matrix")
        return x

    def min_eig(self, M) -> float:
        w, _, info = _dsyev(M, compute_v=0)
        if info != 0:
            raise np.linalg.LinAlgError("Eigenvalues did not converge")
        return float(w[0])

    def hs(self, Z, Si) -> NDArray[np.float64]:
        return (self._hs_op @ (Z.reshape(9, 1) * Si.reshape(1, 9)).reshape(81)).reshape(
            self.m, self.m
        )

    def min_gen_eig(self, M, dM) -> float:
        """Smallest eigenvalue of M^{-1} dM (M SPD, dM symmetric): real spectrum."""
        return self.min_gen_eig_pre(self.step_pre(M), dM)

    def step_pre(self, M, Minv=None):
        """M^{-1} as 9 floats (row-major): LAPACK's ``Minv`` when given, else cofactors."""
        return Minv.ravel().tolist() if Minv is not None else _inv3(M.ravel().tolist())

    def min_gen_eig_pre(self, mi, dM) -> float:
        e0, e1, e2, e3, e4, e5, e6, e7, e8 = dM.ravel().tolist()
        m0, m1, m2, m3, m4, m5, m6, m7, m8 = mi
        # M^{-1} dM (row-major), entry (r, c) = sum_j mi[r, j] e[j, c] in the order j = 0, 1, 2
        return _min_root3(
            (
                m0 * e0 + m1 * e3 + m2 * e6, m0 * e1 + m1 * e4 + m2 * e7,
                m0 * e2 + m1 * e5 + m2 * e8, m3 * e0 + m4 * e3 + m5 * e6,
                m3 * e1 + m4 * e4 + m5 * e7, m3 * e2 + m4 * e5 + m5 * e8,
                m6 * e0 + m7 * e3 + m8 * e6, m6 * e1 + m7 * e4 + m8 * e7,
                m6 * e2 + m7 * e5 + m8 * e8,
            )
        )  # fmt: skip


@lru_cache(maxsize=4)
def _small(d: int) -> _Small:
    """The block operations for d (stateless after construction: shared)."""
    return _Small2() if d == 2 else _Small3()


def _solve_hinge(
    G: NDArray[np.float64], c: NDArray[np.float64], d: int, eps: float, tol: float
) -> tuple[NDArray[np.float64], float, int]:
    """Minimise ``sum_i ReLU(c_i + G_i p)`` over ``{p : I/d + E(p) >= eps I}``.

    Primal: ``min 1^T t`` s.t. ``u = t - G p - c >= 0``, ``t >= 0``, ``S = (1/d - eps) I +
    E(p) >= 0``. Dual: ``y + z = 1``, ``G^T y = E*(Z)``, ``y, z >= 0``, ``Z >= 0``. The LP
    pairs are stacked as ``x = [u; t]``, ``w = [y; z]``. Returns (P, objective, iterations).
    """
    N, m = G.shape
    sm = _small(d)
    GT = np.ascontiguousarray(G.T)
    p = np.zeros(m)
    t0 = np.maximum(c, 0.0) + 1.0
    # state vector: [u, t, y, z] (all > 0); x, w are views
    state = np.concatenate((t0 - c, t0, np.full(2 * N, 0.5)))
    x, w = state[: 2 * N], state[2 * N :]
    dstate = np.empty(4 * N)
    dx, dw = dstate[: 2 * N], dstate[2 * N :]
    ratio = np.empty(4 * N)
    # dual start: Z = zeta I + E(G^T y) is dual feasible for y = z = 1/2
    Zoff = sm.from_p(GT @ w[:N])
    Z = sm.lincomb(1.0, Zoff, 1.0, sm.eye(max(1.0, 1.0 - sm.min_eig(Zoff))))
    S = sm.eye(1.0 / d - eps)
    nu = 2.0 * N + d
    obj = float(t0.sum())
    gap = np.inf
    n_iter = 0
    p_ok, S_ok, gap_ok, obj_ok = p.copy(), S, np.inf, obj
    for it in range(_MAX_ITER):
        n_iter = it
        xw = x * w
        gap = float(xw.sum()) + sm.vdot(Z, S)
        obj = float(x[N:].sum())
        if not (math.isfinite(gap) and sm.min_eig(S) > 0.0):
            break  # numerical breakdown: fall back to the last good iterate
        p_ok, S_ok, gap_ok, obj_ok = p.copy(), S, gap, obj
        try:
            if gap <= tol * (1.0 + abs(obj)):
                break
            mu = gap / nu
            Si = sm.inv(S)
            R = x / w
            W = 1.0 / (R[:N] + R[N:])
            H = (GT * W) @ G + sm.hs(Z, Si)
            # predictor (sigma = 0): rc = -x w, Zt = -Z ; corrector: Mehrotra
            Hf = sm.factor_m(H)
            pre_S, pre_Z = sm.step_pre(S, Si), sm.step_pre(Z)
            rw = -x
            Zt = sm.neg(Z)
            smu = 0.0
            for corrector in (False, True):
                q = rw[:N] - rw[N:]
                dp = sm.solve_m(Hf, sm.estar(Zt) - GT @ (W * q))
                dy = W * (G @ dp + q)
                dw[:N] = dy
                np.negative(dy, out=dw[N:])
                np.multiply(R, dw, out=dx)
                np.subtract(rw, dx, out=dx)
                dS = sm.from_p(dp)
                dZ = sm.sub(Zt, sm.symprod(Z, dS, Si))
                np.divide(dstate, state, out=ratio)
                mx = max(
                    -float(ratio.min()),
                    -sm.min_gen_eig_pre(pre_S, dS),
                    -sm.min_gen_eig_pre(pre_Z, dZ),
                )
                alpha = 1.0 / mx if mx > 0.0 else np.inf
                if not corrector:
                    alpha = min(1.0, alpha)
                    mu_aff = (
                        float((x + alpha * dx) @ (w + alpha * dw))
                        + sm.vdot(sm.axpy(alpha, dZ, Z), sm.axpy(alpha, dS, S))
                    ) / nu
                    smu = (mu_aff / mu) ** 3 * mu
                    rw = (smu - xw - dx * dw) / w
                    C = sm.symprod(dZ, dS, Si)
                    Zt = sm.sub(sm.sub(sm.scale(smu, Si), Z), C)
                else:
                    alpha = min(1.0, 0.99 * alpha)
            p += alpha * dp
            state += alpha * dstate
            S = sm.axpy(alpha, dS, S)
            Z = sm.axpy(alpha, dZ, Z)
        except (ArithmeticError, np.linalg.LinAlgError):
            break  # numerical breakdown near the boundary: keep the last good iterate
    if not gap_ok <= 1e-6 * (1.0 + abs(obj_ok)):
        raise OptimizationError(
            f"P-QLF interior point did not converge in {n_iter + 1} iterations (gap {gap_ok:.3g})"
        )
    p, S = p_ok, S_ok
    P = sm.to_array(S) + eps * np.eye(d)
    # objective at the returned point (not the epigraph variables)
    val = float(np.maximum(c + G @ p, 0.0).sum())
    return 0.5 * (P + P.T), val, n_iter


def _fit_hinge_family(
    X, V, *, eps, weighting, margin, reweight_iterations, reweight_delta, tol, base_weights=None
) -> NDArray[np.float64]:
    d = X.shape[1]

    def solve(X, V, n, w):
        G, c = _hinge_coefficients(X, V, w / n)
        return _solve_hinge(G, c + w * margin, d, eps, tol)[0]

    return _reweighted(
        X, V, weighting, margin, reweight_iterations, reweight_delta, base_weights, solve
    )


def _reweighted(X, V, weighting, margin, reweight_iterations, reweight_delta, base_weights, solve):
    """The hinge problem on the informative points, re-solved with weights ``w0 / (score^+
    + delta)``; ``solve(X, V, n, w)`` -> P. Returns the P with the fewest violations."""
    ok = _informative(X, V)
    if not ok.any():
        raise InvalidInputError("No point with both x != x* and xdot != 0: P is undetermined")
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
        raise InvalidInputError("No point with both x != x* and xdot != 0: P is undetermined")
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

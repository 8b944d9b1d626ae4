"""The interior-point method of the convex P-QLF estimators (:mod:`emp_core.ds.lyapunov`).

With ``P = I/d + sum_j p_j E_j`` (E_j an orthonormal basis of the trace-free symmetric
matrices, :func:`trace_free_basis`; m = d(d+1)/2 - 1 parameters: 2 in 2-D, 5 in 3-D) the
hinge problem is the small conic program ``min 1^T t  s.t.  t >= c + G p,  t >= 0,
P(p) - eps I >= 0`` (N linear pairs and one d x d semidefinite block; :func:`hinge_coefficients`
builds G and c). :func:`solve_hinge` solves it by a Mehrotra predictor-corrector primal-dual
interior-point method (HKM direction for the semidefinite block) that eliminates the N
slack/epigraph variables in closed form, so each iteration costs O(N m^2) plus an m x m
solve. It stops when the duality gap is below ``tol * (1 + |J|)``, and the returned P
satisfies the constraints exactly (strictly interior, trace 1 up to rounding).

The d x d block operations are written for d = 2 on Python floats (:class:`_Small2`) and
for d = 3 with the step length in closed form (:class:`_Small3`): numpy's per-call
overhead dominates the arithmetic of one such block.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dgesv as _dgesv
from scipy.linalg.lapack import dgetrf as _dgetrf
from scipy.linalg.lapack import dgetrs as _dgetrs
from scipy.linalg.lapack import dsyev as _dsyev

from emp_core.exceptions import OptimizationError

from . import ipm_kernels
from .linalg import min_generalized_eigenvalue, spd_inverses

__all__ = ["hinge_coefficients", "solve_hinge", "trace_free_basis"]

#: Iteration limit of the interior-point method.
_MAX_ITER = 100


@lru_cache(maxsize=8)
def trace_free_basis(d: int) -> NDArray[np.float64]:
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


def hinge_coefficients(
    X: NDArray[np.float64], V: NDArray[np.float64], scale: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """G (N, m), c (N,) with ``(xdot_i^T P(p) x_i) * scale_i = c_i + G_i . p``."""
    d = X.shape[1]
    E = trace_free_basis(d)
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
        self.E = np.asarray(trace_free_basis(d))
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
        return min_generalized_eigenvalue(spd_inverses(M[None]), dM[None])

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


@lru_cache(maxsize=4)
def _basis_arg(d: int) -> NDArray[np.float64]:
    """:func:`trace_free_basis` as the compiled kernels take it (a writeable copy, never
    written: numba types read-only arrays apart)."""
    return np.array(trace_free_basis(d))


def solve_gmm_hinge(
    X: NDArray[np.float64],
    V: NDArray[np.float64],
    w: NDArray[np.float64],
    margin: float,
    zero_rel: float,
    eps: float,
    tol: float,
) -> NDArray[np.float64] | None:
    """The hinge problem of :func:`emp_core.ds.lyapunov.fit_p_gmm` (normalized weighting,
    one solve) set up and solved by the compiled kernels: the informative points (``|x_i|``,
    ``|xdot_i|`` above ``zero_rel`` times the largest), their coefficients with the weights
    ``w`` (N,) and ``margin``, and :func:`solve_hinge`'s interior point; ``X``, ``V``
    (N, d). Returns P (d, d), or None when no point is informative. Requires
    :data:`emp_core.ds.ipm_kernels.AVAILABLE`; equal to the numpy code up to rounding."""
    d = X.shape[1]
    E = _basis_arg(d)
    G, c = ipm_kernels.hinge_gmm_data_kernel(X, V, w, margin, zero_rel, E)
    if G.shape[0] == 0:
        return None
    P = np.empty((d, d))
    status, _, n_it, gap_k = ipm_kernels.hinge_ipm_kernel(
        G, c, E, float(eps), float(tol), _MAX_ITER, P
    )
    if status != ipm_kernels.CONVERGED:
        raise OptimizationError(
            f"P-QLF interior point did not converge in {n_it + 1} iterations (gap {gap_k:.3g})"
        )
    return P


def solve_hinge(
    G: NDArray[np.float64],
    c: NDArray[np.float64],
    d: int,
    eps: float,
    tol: float,
    *,
    backend: str | None = None,
) -> tuple[NDArray[np.float64], float, int]:
    """Minimise ``sum_i ReLU(c_i + G_i p)`` over ``{p : I/d + E(p) >= eps I}``.

    Primal: ``min 1^T t`` s.t. ``u = t - G p - c >= 0``, ``t >= 0``, ``S = (1/d - eps) I +
    E(p) >= 0``. Dual: ``y + z = 1``, ``G^T y = E*(Z)``, ``y, z >= 0``, ``Z >= 0``. The LP
    pairs are stacked as ``x = [u; t]``, ``w = [y; z]``. Returns (P, objective, iterations).
    ``backend``: None (the compiled kernel of :mod:`emp_core.ds.ipm_kernels` when numba is
    available, else numpy), ``"numba"`` or ``"numpy"`` (the same iterates up to rounding).
    """
    if ipm_kernels.use_kernel(backend):
        P = np.empty((d, d))
        status, val, n_it, gap_k = ipm_kernels.hinge_ipm_kernel(
            np.ascontiguousarray(G, dtype=float), np.ascontiguousarray(c, dtype=float),
            _basis_arg(d), float(eps), float(tol), _MAX_ITER, P,
        )  # fmt: skip
        if status != ipm_kernels.CONVERGED:
            raise OptimizationError(
                f"P-QLF interior point did not converge in {n_it + 1} iterations "
                f"(gap {gap_k:.3g})"
            )
        return P, val, n_it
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

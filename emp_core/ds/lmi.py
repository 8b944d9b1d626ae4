"""Certified least-squares fit of the LPV-DS system matrices A_k (the LMI problem).

Given demonstrated positions relative to the attractor ``x_i`` (N, d), velocities
``xdot_i`` (N, d), scheduling weights ``gamma_ik`` (N, K) and a Lyapunov matrix P (d, d),
:func:`fit_lpv_matrices` solves

    minimise    sum_i || xdot_i - sum_k gamma_ik A_k x_i ||^2
    subject to  A_k^T P + P A_k <= -eps I - 2 rate P   (stability LMI, exact)
                || T A_k T^{-1} ||_F <= max_norm     (norm bound; T^T T = P)

for k = 1..K. It is used for the position DS (P from :mod:`emp_core.ds.lyapunov`) and for the
orientation DS (``P = I``: ``A_k + A_k^T <= -eps I`` and ``||A_k||_F <= max_norm``).

Change of variables
-------------------
With ``P = U diag(lam) U^T`` let ``T = diag(sqrt(lam)) U^T`` (so ``T^T T = P``) and
``B_k = T A_k T^{-1}``. Then ``A_k^T P + P A_k = T^T (B_k + B_k^T) T``, so the LMI is
exactly ``sym(B_k) <= -(eps/2) diag(1/lam) - rate I`` with ``sym(B) = (B + B^T)/2`` -- no
conservatism. ``rate`` >= 0 [1/s] is a certified exponential rate: ``Vdot <= -2 rate V``
for ``V = x^T P x``, so ``|x|_P`` decays at least as ``exp(-rate t)`` in every direction
(default 0: the margin ``eps`` alone). The norm bound ``||B_k||_F <= max_norm`` is invariant under rotations of
the data and implies ``||A_k||_P <= max_norm`` (the operator norm induced by
``|x|_P = sqrt(x^T P x)``), ``||A_k||_2 <= sqrt(cond P) max_norm``, and for ``P = I``
``||A_k||_2 <= ||A_k||_F <= max_norm`` [1/s]. (The published fit has no bound; on LASA it
returns ``||A_k||_F`` up to ~94, which makes explicit integration overshoot near the
attractor.) In B-coordinates the objective is ``sum_b (1/lam_b) || (T xdot)_b -
Zeta phi_b ||^2`` (``Zeta`` the (N, K d) matrix of ``gamma_ik (T x_i)``): a quadratic whose
(K d^2) x (K d^2) Hessian is formed once per call.

Solver
------
A dense primal-dual interior-point method: HKM direction for the K d x d semidefinite
blocks ``-(eps/2) diag(1/lam) - sym(B_k) >= 0``; the norm bounds as the convex quadratic
constraints ``(max_norm^2 - |vec B_k|^2)/2 = t_k >= 0`` with slacks t_k (their curvature
enters the Newton matrix); predictor-corrector with Mehrotra's second-order terms and a
centring parameter set from the previous step length. It starts from the strictly
feasible ``B_k = -tau I`` (or from a blend of the warm start ``A0`` with it). Each iteration
forms the Schur complement (the constant Hessian plus block-diagonal terms), factorises it
once (LAPACK ``potrf``) and solves twice. With the dual residual below 1e-6, the
Lagrangian bound ``f* >= f(phi) - sum_k (<Z_k, S_k> + y_k g_k)`` holds at any iterate; the
method stops at a primal feasible point whose objective is within ``tol`` times itself of
that bound (so within ``1 + tol`` of the optimum; default 1e-3, in practice 1e-4 to 1e-3):
the iterate itself when it is feasible, else -- the norm constraints are nonlinear, so near
the optimum an iterate can lie slightly outside a ball (``g_k < 0``) for a few more
iterations -- the iterate with those B_k pulled into their balls along the segment to
``-tau I``. Typically 6-10 iterations (the dual start is centred, ``Z_k S_k = mu0 I``, at a
duality measure ``mu0`` of 1 % of the starting objective per barrier unit).
:func:`fit_lpv_matrices_batch` iterates several problems of the same size in lockstep
(one set of array operations for all, their own steps and stopping tests).
Components that rounding left on the boundary are blended with their interior point, so
the returned A_k satisfy the constraints exactly; they are re-checked with eigenvalues
before returning (:class:`~emp_core.exceptions.OptimizationError` otherwise).

:func:`fit_lpv_matrices_cvxpy` states the same problem in cvxpy (Clarabel): the reference.

Performance note: the solver does many small dense operations. A multi-threaded BLAS
(OpenBLAS' default) is much slower for them on a busy 2-core machine than a single
thread; real-time processes should set ``OPENBLAS_NUM_THREADS=1`` (before numpy loads).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from functools import lru_cache
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray
from scipy.linalg import lapack

from emp_core.exceptions import InvalidInputError, OptimizationError

__all__ = [
    "DEFAULT_EPS",
    "DEFAULT_MAX_NORM",
    "fit_lpv_matrices",
    "fit_lpv_matrices_batch",
    "fit_lpv_matrices_cvxpy",
    "rate_prior_samples",
    "lmi_max_eigenvalues",
    "lpv_objective",
    "lpv_norms",
]

#: Default stability margin eps [1/s] of ``A_k^T P + P A_k <= -eps I``.
DEFAULT_EPS = 1e-2
#: Default bound [1/s] on ``||T A_k T^{-1}||_F`` (see the module docstring).
DEFAULT_MAX_NORM = 20.0
#: Default tolerance of the interior-point method on the duality gap relative to the
#: objective (the returned objective is within this fraction of the optimum).
DEFAULT_TOL = 1e-3
_MAX_ITER = 60
# duality measure of the interior-point start relative to objective / barrier parameter
_MU0_REL = 1e-2
# internal margin inflation so that rounding never breaks the certified eps
_EPS_INFLATE = 1e-8
# relative magnitude below which Hessian entries are set to zero (subnormal avoidance)
_TINY = 1e-100
# relative magnitude below which scheduling weights are set to zero (subnormal avoidance)
_TINY_GAMMA = 1e-50


# --------------------------------------------------------------------------- checks


def _check_inputs(x_rel, xdot, gamma, P):
    # read-only use below: no copies (float arrays pass through np.asarray unchanged)
    X = np.asarray(x_rel, dtype=float)
    V = np.asarray(xdot, dtype=float)
    G = np.asarray(gamma, dtype=float)
    Pm = np.asarray(P, dtype=float)
    if X.ndim != 2 or X.shape[1] not in (2, 3) or X.shape[0] < 1:
        raise InvalidInputError(
            f"Expected x_rel with shape (N, 2) or (N, 3), N >= 1, got {X.shape}"
        )
    N, d = X.shape
    if V.shape != (N, d):
        raise InvalidInputError(f"Expected xdot with shape ({N}, {d}), got {V.shape}")
    if G.ndim != 2 or G.shape[0] != N or G.shape[1] < 1:
        raise InvalidInputError(f"Expected gamma with shape ({N}, K), K >= 1, got {G.shape}")
    if Pm.shape != (d, d):
        raise InvalidInputError(f"Expected P with shape ({d}, {d}), got {Pm.shape}")
    for nm, a in (("x_rel", X), ("xdot", V), ("gamma", G), ("P", Pm)):
        if not np.isfinite(a).all():
            raise InvalidInputError(f"Expected finite {nm}")
    if (G < 0.0).any():
        raise InvalidInputError("Expected non-negative gamma")
    PmT = Pm.T
    if not (Pm == PmT).all():  # (exactly symmetric: nothing to test or symmetrise)
        asym = np.abs(Pm - PmT)
        if not (asym <= 1e-12 * max(1.0, float(np.abs(Pm).max())) + 1e-9 * np.abs(PmT)).all():
            raise InvalidInputError("Expected a symmetric P")
    Pm = 0.5 * (Pm + PmT)
    # LAPACK syevd (np.linalg.eigh's driver) called directly: numpy's wrapper costs ~3x the
    # decomposition of a 3x3 matrix
    lam, U, info = lapack.dsyevd(Pm, compute_v=1, lower=1)
    if info != 0:
        raise InvalidInputError("Eigendecomposition of P failed")
    if lam[0] <= 0.0:
        raise InvalidInputError(f"Expected a positive definite P, smallest eigenvalue {lam[0]:.3g}")
    return X, V, G, Pm, (lam, U)


def _check_bounds(
    eps: float, max_norm: float, lam_min: float, d: int, rate: float = 0.0
) -> tuple[float, float, float]:
    e = float(eps)
    b = float(max_norm)
    r = float(rate)
    if not (e > 0.0 and math.isfinite(e)):
        raise InvalidInputError(f"Expected eps > 0, got {eps}")
    if not (b > 0.0 and math.isfinite(b)):
        raise InvalidInputError(f"Expected max_norm > 0, got {max_norm}")
    if not (r >= 0.0 and math.isfinite(r)):
        raise InvalidInputError(f"Expected a rate >= 0 [1/s], got {rate}")
    # the interior start B_k = -tau I needs (eps / (2 lambda_min) + rate) sqrt(d) < max_norm
    need = (e / (2.0 * lam_min) + r) * math.sqrt(d)
    if need >= b:
        raise InvalidInputError(
            f"Infeasible bounds: (eps / (2 lambda_min(P)) + rate) sqrt(d) = "
            f"{need:.4g} must be below max_norm = {b:.4g}"
        )
    return e, b, r


# --------------------------------------------------------------------------- helpers


def lmi_max_eigenvalues(A: npt.ArrayLike, P: npt.ArrayLike) -> NDArray[np.float64]:
    """(K,) largest eigenvalue of ``A_k^T P + P A_k`` for A (K, d, d), P (d, d)."""
    Am = np.asarray(A, dtype=float)
    Pm = np.asarray(P, dtype=float)
    if Am.ndim != 3 or Am.shape[1:] != Pm.shape or Pm.shape[0] != Pm.shape[1]:
        raise InvalidInputError(f"Expected A (K, d, d) and P (d, d), got {Am.shape} and {Pm.shape}")
    Q = np.swapaxes(Am, 1, 2) @ Pm + Pm @ Am
    return np.linalg.eigvalsh(0.5 * (Q + np.swapaxes(Q, 1, 2)))[:, -1]


def lpv_norms(A: npt.ArrayLike, P: npt.ArrayLike) -> NDArray[np.float64]:
    """(K,) Frobenius norms ``||T A_k T^{-1}||_F`` (P = T^T T, T = diag(sqrt(lam)) U^T).

    The quantity bounded by ``max_norm`` in :func:`fit_lpv_matrices`; it bounds the
    operator norm of A_k induced by ``|x|_P``.
    """
    Am = np.asarray(A, dtype=float)
    lam, U = np.linalg.eigh(np.asarray(P, dtype=float))
    T = np.sqrt(lam)[:, None] * U.T
    B = T[None] @ Am @ (U / np.sqrt(lam)[None, :])[None]
    return np.sqrt(np.sum(B * B, axis=(1, 2)))


def lpv_objective(
    A: npt.ArrayLike, x_rel: npt.ArrayLike, xdot: npt.ArrayLike, gamma: npt.ArrayLike
) -> float:
    """``sum_i || xdot_i - sum_k gamma_ik A_k x_i ||^2`` (units of xdot squared)."""
    Am = np.asarray(A, dtype=float)
    X = np.asarray(x_rel, dtype=float)
    V = np.asarray(xdot, dtype=float)
    G = np.asarray(gamma, dtype=float)
    pred = np.einsum("nk,kij,nj->ni", G, Am, X)
    return float(np.sum((V - pred) ** 2))


@lru_cache(maxsize=4)
def _symmetriser(d: int) -> NDArray[np.float64]:
    """(d^2, d^2) matrix of vec(B) -> vec(sym B) (row-major vec)."""
    d2 = d * d
    Fs = np.zeros((d2, d2))
    for a in range(d):
        for b in range(d):
            Fs[a * d + b, a * d + b] += 0.5
            Fs[b * d + a, a * d + b] += 0.5
    Fs.setflags(write=False)
    return Fs


# gathered index tables of a 3x3 matrix f (row-major, 9 entries), one gather per call.
# Inverse: cof = f[i1] f[i2] - f[i3] f[i4] (the rows of _INV_IDX).
_INV_IDX = np.array(
    [
        [4, 5, 3, 2, 0, 1, 1, 2, 0],
        [8, 6, 7, 7, 8, 6, 5, 3, 4],
        [5, 3, 4, 1, 2, 0, 2, 0, 1],
        [7, 8, 6, 8, 6, 7, 4, 5, 3],
    ]
).ravel()
_TWO_PI_3 = 2.0 * math.pi / 3.0


def _inv_sym(M: NDArray[np.float64]) -> NDArray[np.float64]:
    """Inverses of a stack (B, d, d) of symmetric positive definite matrices (closed form)."""
    B, d = M.shape[0], M.shape[1]
    if d == 2:
        f = M.reshape(B, 4)
        det = f[:, 0] * f[:, 3] - f[:, 1] * f[:, 1]
        sign = np.array([1.0, -1.0, -1.0, 1.0])
        return (f[:, [3, 1, 2, 0]] * sign / det[:, None]).reshape(B, 2, 2)
    f = M.reshape(B, 9)
    g = f[:, _INV_IDX].reshape(B, 2, 2, 9)
    pr = g[:, :, 0] * g[:, :, 1]
    cof = pr[:, 0] - pr[:, 1]
    det = (f[:, :3] * cof[:, :3]).sum(axis=1)
    cof /= det[:, None]
    return cof.reshape(B, 3, 3)  # symmetric: adj = cof^T = cof


def _min_gen_eig(Minv: NDArray[np.float64], dM: NDArray[np.float64]) -> float:
    """Smallest eigenvalue over the stack of ``M^{-1} dM`` (M SPD, dM symmetric)."""
    return float(np.min(_min_gen_eigs(Minv, dM)))


def _min_gen_eigs(Minv: NDArray[np.float64], dM: NDArray[np.float64]) -> NDArray[np.float64]:
    """(B,) smallest eigenvalue of each ``M_b^{-1} dM_b`` (M SPD, dM symmetric), closed form."""
    A = Minv @ dM
    B, d = A.shape[0], A.shape[1]
    if d == 2:
        f = A.reshape(B, 4)
        tr = f[:, 0] + f[:, 3]
        det = f[:, 0] * f[:, 3] - f[:, 1] * f[:, 2]
        disc = np.sqrt(np.maximum(0.25 * tr * tr - det, 0.0))
        return 0.5 * tr - disc
    # d = 3: smallest real root of the characteristic polynomial l^3 - tr l^2 + c1 l - det
    # (A is similar to a symmetric matrix, so its roots are real), trigonometric form. The
    # coefficients are signed sums of products of three entries (a row of ones stands in
    # for the missing factors): one gather, two products and one matrix product for all.
    F = np.empty((10, B))
    F[:9] = A.reshape(B, 9).T
    F[9] = 1.0
    g = F[_CHARPOLY_IDX]  # (3, n_terms, B)
    tr, c1, det = _CHARPOLY_SIGNS @ (g[0] * g[1] * g[2])
    q = tr * (1.0 / 3.0)
    qq = q * q
    p3 = np.maximum(qq - c1 * (1.0 / 3.0), 0.0)  # -p/3 of the depressed cubic t^3 + p t + r
    s = np.sqrt(p3)
    # -r / (2 s p3) with r = q (c1 - 2 q^2) - det; a (numerically) triple root has s ~ 0
    # and any argument gives q
    arg = (det - q * (c1 - 2.0 * qq)) / np.maximum(2.0 * s * p3, 1e-300)
    arg = np.minimum(np.maximum(arg, -1.0), 1.0)
    return q + 2.0 * s * np.cos(np.arccos(arg) * (1.0 / 3.0) + _TWO_PI_3)


def _charpoly_tables() -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    """Index (3, T) and sign (3, T) tables of the trace, the sum of the principal 2x2
    minors and the determinant of a 3x3 matrix as sums of T products of three entries
    (row-major indices 0..8; 9 = a factor one)."""
    one = 9
    terms = (
        # trace
        (0, 0, one, one, 1.0), (0, 4, one, one, 1.0), (0, 8, one, one, 1.0),
        # principal 2x2 minors
        (1, 0, 4, one, 1.0), (1, 0, 8, one, 1.0), (1, 4, 8, one, 1.0),
        (1, 1, 3, one, -1.0), (1, 2, 6, one, -1.0), (1, 5, 7, one, -1.0),
        # determinant
        (2, 0, 4, 8, 1.0), (2, 1, 5, 6, 1.0), (2, 2, 3, 7, 1.0),
        (2, 0, 5, 7, -1.0), (2, 1, 3, 8, -1.0), (2, 2, 4, 6, -1.0),
    )  # fmt: skip
    idx = np.array([t[1:4] for t in terms], dtype=np.intp).T.copy()
    signs = np.zeros((3, len(terms)))
    for i, t in enumerate(terms):
        signs[t[0], i] = t[4]
    idx.setflags(write=False)
    signs.setflags(write=False)
    return idx, signs


_CHARPOLY_IDX, _CHARPOLY_SIGNS = _charpoly_tables()


# --------------------------------------------------------------------------- problem


class _Problem:
    """The LMI least-squares problem in B-coordinates (see the module docstring)."""

    def __init__(self, X, V, G, P, eps, beta, eig=None, rate=0.0):
        N, d = X.shape
        K = G.shape[1]
        self.N, self.d, self.K = N, d, K
        d2 = d * d
        self.n = K * d2
        lam, U = np.linalg.eigh(P) if eig is None else eig
        self.lam = lam
        self.T = np.sqrt(lam)[:, None] * U.T
        self.Ti = U / np.sqrt(lam)[None, :]
        Xt = X @ self.T.T
        Vt = V @ self.T.T
        # posteriors far from a Gaussian are ~1e-300: their products are subnormal, which
        # makes every product below crawl (10x slower Gram matrix) and the factorisations
        # too; they are negligible (objective terms below 1e-100 relative), drop them
        G = np.where(G < _TINY_GAMMA * float(G.max(initial=0.0)), 0.0, G)
        # Zm[i, (k, l)] = gamma_ik (T x_i)_l (einsum: ~2x faster than the broadcast)
        Zm = np.einsum("nk,nl->nkl", G, Xt).reshape(N, K * d)
        M = Zm.T @ Zm
        aM = np.abs(M)
        M[aM < _TINY * float(aM.max(initial=0.0))] = 0.0
        C = (Zm.T @ Vt).reshape(K, d, d)  # C[k, l, b]
        fs = float((V * V).sum())
        if fs <= 0.0:
            fs = 1.0
        self.fs = fs
        w = 2.0 / (lam * fs)
        # H[(k, b, c), (k', b', c')] = w_b M[(k, c), (k', c')] delta_bb' (formed on demand,
        # in place in the solver's stacked array: see hessian_into)
        self._w, self._Mk, self._H = w, M.reshape(K, d, K, d), None
        q = -(C * w[None, None, :]).transpose(0, 2, 1).reshape(self.n)
        aq = np.abs(q)
        q[aq < _TINY * float(aq.max(initial=0.0))] = 0.0
        self.q = q
        self.f0 = 1.0  # sum |xdot|^2 / fs
        e_int = eps * (1.0 + _EPS_INFLATE)
        r_int = rate * (1.0 + _EPS_INFLATE)
        self.C_up = -np.diag((0.5 * e_int) / lam + r_int)
        self.e_b = 0.5 * e_int / lam[0] + r_int
        self.eps = eps
        self.rate = rate
        self.beta = beta

    def hessian_into(self, out: NDArray[np.float64]) -> NDArray[np.float64]:
        """Write the (n, n) Hessian H of the objective into ``out`` and keep it as ``H``."""
        K, d = self.K, self.d
        out.fill(0.0)
        H6 = out.reshape(K, d, d, K, d, d)
        for b in range(d):
            np.multiply(self._w[b], self._Mk, out=H6[:, b, :, :, b, :])
        self._H = out
        return out

    @property
    def H(self) -> NDArray[np.float64]:
        if self._H is None:
            self.hessian_into(np.empty((self.n, self.n)))
        return self._H

    def objective(self, phi):
        return self.f0 + 0.5 * phi @ (self.H @ phi) + self.q @ phi

    def to_A(self, phi):
        B = phi.reshape(self.K, self.d, self.d)
        return self.Ti[None] @ B @ self.T[None]

    def from_A(self, A):
        return (self.T[None] @ A @ self.Ti[None]).reshape(self.n)


def _solve_ipm(
    pb: _Problem, tol: float, phi0: NDArray[np.float64] | None
) -> tuple[NDArray[np.float64], int, float]:
    """Interior-point method on one problem; returns (phi, iterations, normalised objective)."""
    return _solve_ipm_batch([pb], tol, [phi0])[0]


def _solve_ipm_batch(
    pbs: list[_Problem], tol: float, phi0s: list[NDArray[np.float64] | None]
) -> list[tuple[NDArray[np.float64], int, float]]:
    """Primal-dual interior-point method on R independent problems of the same (K, d).

    Constraints: K PSD blocks ``S_k = C_up - sym(B_k) >= 0`` (dual Z_k, HKM direction)
    and K norm bounds ``g_k(phi) = (beta^2 - |vec B_k|^2) / 2 = t_k``, ``t_k >= 0`` (slack
    t_k, dual y_k; the Lagrangian Hessian carries the curvature ``y_k I``). Predictor-
    corrector with Mehrotra's second-order term; the centring parameter follows the previous
    step length. The R problems are iterated in lockstep (stacked arrays: the per-call
    overhead of the many small numpy operations is paid once) with their own step lengths,
    centring and stopping test; a problem that has converged is frozen (zero step). Each
    has its own Schur complement and factorisation. Returns, per problem, (phi,
    iterations, normalised objective).
    """
    R = len(pbs)
    K, d, n = pbs[0].K, pbs[0].d, pbs[0].n
    RK = R * K
    d2 = d * d
    Fs = _symmetriser(d)
    H = np.empty((R, n, n))  # (R, n, n), each problem's H written in place
    for r, pb in enumerate(pbs):
        pb.hessian_into(H[r])
    q = np.stack([pb.q for pb in pbs])  # (R, n)
    C_up = np.empty((R, K, d, d))
    C_up[...] = np.stack([pb.C_up for pb in pbs])[:, None]
    C_up = C_up.reshape(RK, d, d)
    half_b2 = np.empty((R, K))
    half_b2[...] = np.array([0.5 * pb.beta * pb.beta for pb in pbs])[:, None]
    f0 = np.array([pb.f0 for pb in pbs])

    # the iterate (phi, S and Z, t and y) in one buffer, and its step likewise, so that a
    # step is one update (per-problem lengths: alpha gathered by each entry's problem)
    n_sz, n_ty = 2 * RK * d2, 2 * RK
    state = np.empty(R * n + n_sz + n_ty)
    dstate = np.zeros(R * n + n_sz + n_ty)
    state_problem = np.concatenate(
        [
            np.repeat(np.arange(R), n),
            np.tile(np.repeat(np.arange(R), K * d2), 2),
            np.tile(np.repeat(np.arange(R), K), 2),
        ]
    )
    phi = state[: R * n].reshape(R, n)
    eye_flat = np.eye(d).ravel()
    for r, pb in enumerate(pbs):
        tau = math.sqrt(pb.e_b * pb.beta / math.sqrt(d))
        phi[r].reshape(K, d2)[...] = -tau * eye_flat
        center = phi[r].copy()
        start = phi0s[r]
        if start is not None:
            blend = 0.9 * start + 0.1 * center
            if _strictly_feasible(pb, blend):
                phi[r] = blend
    Pk = phi.reshape(RK, d2)  # views of phi (updated in place)
    B = phi.reshape(RK, d, d)
    # S_k and Z_k stacked in one array (one inverse, one step-length evaluation, one
    # update per iteration), and their steps likewise
    SZ = state[R * n : R * n + n_sz].reshape(2 * RK, d, d)
    S, Z = SZ[:RK], SZ[RK:]
    np.subtract(C_up, 0.5 * (B + B.transpose(0, 2, 1)), out=S)
    pp = (Pk * Pk).sum(axis=1).reshape(R, K)
    g = half_b2 - 0.5 * pp
    # the norm slacks t_k and their duals y_k stacked likewise (views, updated in place)
    ty = state[R * n + n_sz :].reshape(2, R, K)
    t, y = ty[0], ty[1]
    t[...] = g
    nu = float(K * d + K)
    # perfectly centred dual start (Z S = mu0 I, y t = mu0) at a duality measure scaled to
    # the objective: starting far above it (Z = I, y = 1) costs ~2-3 extra iterations
    obj0 = np.array([pb.objective(phi[r]) for r, pb in enumerate(pbs)])
    mu0 = _MU0_REL * np.maximum(obj0, 1e-12) / nu  # (R,)
    Z[...] = (mu0[:, None, None, None] * _inv_sym(S).reshape(R, K, d, d)).reshape(RK, d, d)
    np.divide(mu0[:, None], t, out=y)
    dSZ = dstate[R * n : R * n + n_sz].reshape(2 * RK, d, d)
    dS, dZ = dSZ[:RK], dSZ[RK:]
    dty = dstate[R * n + n_sz :].reshape(2, R, K)
    dt, dy = dty[0], dty[1]
    Sch = np.empty((R, n, n))
    # views of the diagonal blocks and of the diagonals of Sch (no fancy indexing)
    it_sz = Sch.itemsize
    Sch_blocks = np.ndarray(
        (R, K, d2, d2),
        buffer=Sch,
        strides=(n * n * it_sz, (n + 1) * d2 * it_sz, n * it_sz, it_sz),
    )
    Sch_diag = np.ndarray(
        (R, K, d2), buffer=Sch, strides=(n * n * it_sz, (n + 1) * d2 * it_sz, (n + 1) * it_sz)
    )
    cfs: list = [None] * R
    dphi = dstate[: R * n].reshape(R, n)
    dP = dphi.reshape(RK, d2)  # views of dphi
    dB = dphi.reshape(RK, d, d)
    Zf = Z.reshape(RK, d2)
    y_col = y.reshape(RK, 1)
    Hext = np.empty((RK, d2 + 1, d2))
    results: list = [None] * R
    active = [True] * R
    a_prev = [1.0] * R
    alpha = [1.0] * R
    qmax = (1.0 + np.abs(q).max(axis=1)).tolist()
    gap_l = [math.inf] * R
    fval_l: list[float] | None = obj0.tolist()
    n_iter = 0
    for it in range(_MAX_ITER):
        n_iter = it
        rg = g - t
        SZi = _inv_sym(SZ)
        Si = SZi[:RK]
        yt_ = y * t
        zs = (Z * S).reshape(R, K * d2).sum(axis=1)
        gap = zs + yt_.sum(axis=1)
        Hphi = (H @ phi[:, :, None])[:, :, 0]
        gq = Hphi + q  # gradient of the objective
        rd = gq + (Zf + y_col * Pk).reshape(R, n)
        rmax = np.abs(rd).max(axis=1).tolist()
        gap_l = gap.tolist()
        # stop at a primal feasible point (S > 0 is kept by the steps; g >= 0 checked) whose
        # Lagrangian gap <Z, S> + y.g bounds the suboptimality (rd ~ 0)
        cand = [r for r in range(R) if active[r] and rmax[r] <= 1e-6 * qmax[r]]
        # the objectives only where a test needs them (at phi of this iteration)
        fval_l = None
        if cand or it == _MAX_ITER - 1:
            fval_l = (f0 + (phi * (0.5 * Hphi + q)).sum(axis=1)).tolist()
        if cand:
            assert fval_l is not None
            gmin = g.min(axis=1).tolist()
            gap_true = (zs + (y * g).sum(axis=1)).tolist()
            for r in cand:
                if gap_true[r] > tol * fval_l[r] + 1e-12:
                    continue
                if gmin[r] >= 0.0:
                    results[r] = (phi[r].copy(), it, fval_l[r])
                    active[r] = False
                    continue
                # the norm constraints are nonlinear: near the optimum the iterate can lie
                # slightly outside a ball (g_k < 0) for several more iterations. The
                # Lagrangian bound f* >= f - <Z, S> - y.g holds for any phi (rd ~ 0), so a
                # feasible point pulled into the balls is accepted when its objective is
                # within the tolerance of that bound.
                ph = _pull_into_balls(pbs[r], phi[r])
                if ph is not None:
                    f2 = pbs[r].objective(ph)
                    if f2 - (fval_l[r] - gap_true[r]) <= tol * f2 + 1e-12:
                        results[r] = (ph, it, f2)
                        active[r] = False
            if not any(active):
                break
        yt = y / t
        # Schur complement: H + block diagonal (HKM term + y I + (y/t) phi_k phi_k^T)
        kr = (Z[:, :, None, :, None] * Si[:, None, :, None, :]).reshape(RK, d2, d2)
        # Hext[:, :d2] = the HKM operator vec(X) -> vec(sym(Z X Si)) (X symmetric), and
        # the last row phi_k^T: one product Hext dphi_k gives sym(Z dS Si) = -HKM dphi_k
        # (dS = -sym(dB)) and phi_k . dphi_k in the steps below
        np.matmul(Fs @ kr, Fs, out=Hext[:, :d2])
        Hext[:, d2] = Pk
        Hb = Hext[:, :d2] + (Pk * yt.reshape(RK, 1))[:, :, None] * Pk[:, None, :]
        np.copyto(Sch, H)  # preallocated buffers (potrf factorises them in place)
        Sch_blocks += Hb.reshape(R, K, d2, d2)
        Sch_diag += y[:, :, None]
        for r in range(R):
            if not active[r]:
                continue
            # Sch[r] is symmetric: its transpose is the same matrix in Fortran order (no copy)
            cf, info = lapack.dpotrf(Sch[r].T, lower=1, clean=0, overwrite_a=1)
            if info != 0:
                # numerically indefinite near the boundary: accept a nearly optimal
                # iterate, or retry with a tiny diagonal regularisation
                if fval_l is None:
                    fval_l = (f0 + (phi * (0.5 * Hphi + q)).sum(axis=1)).tolist()
                if gap_l[r] <= 1e-2 * fval_l[r] + 1e-9 and rmax[r] <= 1e-4 * qmax[r]:
                    results[r] = (phi[r].copy(), it, fval_l[r])
                    active[r] = False
                    continue
                np.copyto(Sch[r], H[r])
                Sch_blocks[r] += Hb.reshape(R, K, d2, d2)[r]
                Sch_diag[r] += y[r][:, None]
                Sch_diag[r] += 1e-12 * float(np.max(np.abs(Sch_diag[r])))
                cf, info = lapack.dpotrf(Sch[r].T, lower=1, clean=0, overwrite_a=1)
                if info != 0:
                    raise OptimizationError(
                        f"LMI interior point: Schur complement not positive definite (info {info})"
                    )
            cfs[r] = cf
        if not any(active):
            break
        act = [r for r in range(R) if active[r]]
        # predictor (affine direction): Zt = -Z, rc = -y t, so wk = (rc - y rg) / t =
        # -(y / t) g and rhs = -rd - (Zt + wk phi_k) = (y / t) rg phi_k - (H phi + q)
        rhs = ((yt * rg).reshape(RK, 1) * Pk).reshape(R, n)
        rhs -= gq
        for r in act:
            dphi[r] = lapack.dpotrs(cfs[r], rhs[r], lower=1)[0]
        np.add(dB, dB.transpose(0, 2, 1), out=dS)
        dS *= -0.5
        hd = Hext @ dP[:, :, None]  # (RK, d2 + 1, 1)
        np.subtract(hd[:, :d2, 0].reshape(RK, d, d), Z, out=dZ)  # Zt - sym(Z dS Si)
        pd = hd[:, d2, 0].reshape(R, K)
        np.subtract(rg, pd, out=dt)
        np.subtract(pd, g, out=dy)
        dy *= yt  # wk + yt pd
        # centring: sigma from the previous step length (instead of Mehrotra's affine
        # step, which costs a step-length evaluation for the same iterations)
        smu = np.array(
            [
                (0.1 if a > 0.5 else 0.3 if a > 0.1 else 0.6) * gap_l[r] / nu
                for r, a in enumerate(a_prev)
            ]
        )[:, None]
        # corrector: Mehrotra's second-order terms
        Cm = dZ @ dS @ Si
        Zt = (smu[:, :, None, None] * Si.reshape(R, K, d, d)).reshape(RK, d, d)
        Zt -= Z
        Cm += Cm.transpose(0, 2, 1)
        Cm *= 0.5
        Zt -= Cm
        rc = smu - yt_ - dy * dt
        # second-order term of the norm constraint: g(phi + dphi) = g - pd - |dphi|^2/2
        rg = rg - 0.5 * (dP * dP).sum(axis=1).reshape(R, K)
        wk = (rc - y * rg) / t
        rhs = -rd
        rhs -= (Zt.reshape(RK, d2) + wk.reshape(RK, 1) * Pk).reshape(R, n)
        for r in act:
            dphi[r] = lapack.dpotrs(cfs[r], rhs[r], lower=1)[0]
        np.add(dB, dB.transpose(0, 2, 1), out=dS)
        dS *= -0.5
        hd = Hext @ dP[:, :, None]
        np.add(hd[:, :d2, 0].reshape(RK, d, d), Zt, out=dZ)
        pd = hd[:, d2, 0].reshape(R, K)
        np.subtract(rg, pd, out=dt)
        np.multiply(yt, pd, out=dy)
        dy += wk
        # largest steps keeping t, y > 0 and S, Z > 0: -1 / min(ratio, eigenvalue)
        ev = _min_gen_eigs(SZi, dSZ).reshape(2, R, K)
        worst = np.minimum(ev, dty / ty).min(axis=(0, 2)).tolist()
        for r in range(R):
            mx = -worst[r]
            alpha[r] = (min(1.0, 0.99 / mx) if mx > 0.0 else 1.0) if active[r] else 0.0
        a_prev = list(alpha)
        # phi, S, Z, t, y (views of state) += their problem's alpha times the step
        state += np.array(alpha)[state_problem] * dstate
        pp = (Pk * Pk).sum(axis=1).reshape(R, K)
        g = half_b2 - 0.5 * pp
        # slack reset: where the norm constraint is looser than its slack, use the true value
        np.maximum(t, g, out=t)
    for r in range(R):
        if not active[r]:
            continue
        assert fval_l is not None  # set in the last iteration
        if not gap_l[r] <= 1e-2 * fval_l[r] + 1e-9:
            raise OptimizationError(
                f"LMI interior point did not converge in {_MAX_ITER} iterations "
                f"(gap {gap_l[r]:.3g})"
            )
        results[r] = (phi[r].copy(), n_iter, fval_l[r])
    return results


def _pull_into_balls(pb: _Problem, phi: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """phi with each B_k outside its norm ball moved towards the centre ``-tau I`` (strictly
    inside both constraint sets) just far enough to lie inside; None if that fails.

    The blend ``B + theta (C - B)`` keeps the LMI strictly (both ends satisfy it strictly,
    the set is convex); theta is the first crossing of the sphere ``|B'|_F = beta
    (1 - 1e-10)``, in closed form.
    """
    K, d = pb.K, pb.d
    Bf = phi.reshape(K, d * d)
    n2 = (Bf * Bf).sum(axis=1)
    target = pb.beta * pb.beta * (1.0 - 2e-10)
    out = np.flatnonzero(n2 >= target)
    tau = math.sqrt(pb.e_b * pb.beta / math.sqrt(d))
    centre = -tau * np.eye(d).ravel()
    res = Bf.copy()
    for k in out.tolist():
        D = centre - Bf[k]
        a = float(D @ D)
        b = 2.0 * float(Bf[k] @ D)
        c0 = float(n2[k]) - target
        disc = b * b - 4.0 * a * c0
        if a <= 0.0 or disc < 0.0:
            return None
        theta = (-b - math.sqrt(disc)) / (2.0 * a)
        if not 0.0 <= theta <= 1.0:
            return None
        res[k] = Bf[k] + theta * D
    ph = res.reshape(pb.n)
    return ph if _strictly_feasible(pb, ph) else None


def _repair(pb: _Problem, phi: NDArray[np.float64]) -> NDArray[np.float64]:
    """Move components that are (by rounding) on or outside the boundary strictly inside.

    Each offending B_k is blended with the interior point ``-tau I`` of its own constraint
    set (convex: the blend is feasible), with the smallest weight 2^-j that works.
    """
    K, d = pb.K, pb.d
    B = phi.reshape(K, d, d).copy()
    tau = math.sqrt(pb.e_b * pb.beta / math.sqrt(d))
    centre = -tau * np.eye(d)

    def bad(Bk):
        Sy = 0.5 * (Bk + Bk.transpose(0, 2, 1))
        lmin = np.linalg.eigvalsh(pb.C_up[None] - Sy)[:, 0]
        fro = np.sqrt((Bk.reshape(Bk.shape[0], -1) ** 2).sum(axis=1))
        return (lmin <= 0.0) | (fro >= pb.beta)

    idx = np.flatnonzero(bad(B))
    theta = 2.0**-30
    while idx.size and theta <= 1.0:
        B[idx] = (1.0 - theta) * B[idx] + theta * centre
        idx = idx[bad(B[idx])]
        theta *= 2.0
    return B.reshape(pb.n)


def _strictly_feasible(pb: _Problem, phi: NDArray[np.float64]) -> bool:
    K, d = pb.K, pb.d
    B = phi.reshape(K, d, d)
    Sy = 0.5 * (B + np.swapaxes(B, 1, 2))
    up = np.linalg.eigvalsh(pb.C_up - Sy)[:, 0]
    fro = np.linalg.norm(phi.reshape(K, d * d), axis=1)
    return bool(np.all(up > 0.0) and np.all(fro < pb.beta))


def fit_lpv_matrices(
    x_rel: npt.ArrayLike,
    xdot: npt.ArrayLike,
    gamma: npt.ArrayLike,
    P: npt.ArrayLike,
    *,
    eps: float = DEFAULT_EPS,
    max_norm: float = DEFAULT_MAX_NORM,
    A0: npt.ArrayLike | None = None,
    tol: float = DEFAULT_TOL,
    rate: float = 0.0,
) -> NDArray[np.float64]:
    """Fit the LPV-DS matrices A_k by constrained least squares (module docstring).

    Parameters
    ----------
    x_rel : array-like, shape (N, d), d in {2, 3}
        Positions relative to the attractor ``x - x*`` (or chart coordinates for the
        orientation DS).
    xdot : array-like, shape (N, d)
        Velocities at those points (unit of x per second).
    gamma : array-like, shape (N, K)
        Scheduling weights (mixture posteriors), non-negative (rows usually sum to 1).
    P : array-like, shape (d, d)
        Symmetric positive definite Lyapunov matrix (``np.eye(d)`` for the orientation DS).
    eps : float
        Stability margin [1/s] of ``A_k^T P + P A_k <= -eps I``, > 0.
    max_norm : float
        Bound [1/s] on ``||T A_k T^{-1}||_F`` (``T^T T = P``; for P = I on ``||A_k||_F``,
        hence on ``||A_k||_2``), > 0; requires ``eps sqrt(d) / (2 lambda_min(P)) < max_norm``.
    A0 : array-like, shape (K, d, d), optional
        Previous solution (warm start for the real-time loop); used as the starting point
        (blended with the interior centre) when it is strictly feasible for this P.
    tol : float
        Stop when the duality gap is below ``tol`` times the objective, i.e. the objective
        is within a factor ``1 + tol`` of the optimum (default 1e-3).
    rate : float
        Certified exponential rate [1/s], >= 0: ``A_k^T P + P A_k <= -eps I - 2 rate P``
        (default 0); requires ``(eps / (2 lambda_min(P)) + rate) sqrt(d) < max_norm``.

    Returns
    -------
    NDArray, shape (K, d, d)
        The A_k; ``A_k^T P + P A_k <= -eps I - 2 rate P`` and the norm bound hold (checked).

    Raises
    ------
    InvalidInputError
        Bad shapes, non-finite values, negative gamma, P not SPD, infeasible bounds.
    OptimizationError
        The solver failed, or the result fails the LMI check.
    """
    t = _check_tol(tol)
    pb, phi0, Pm = _prepare(x_rel, xdot, gamma, P, eps, max_norm, A0, rate)
    phi, _, _ = _solve_ipm(pb, t, phi0)
    return _finish(pb, phi, Pm)[0]


def fit_lpv_matrices_batch(
    problems: Sequence[Mapping[str, Any]], *, tol: float = DEFAULT_TOL
) -> list[NDArray[np.float64]]:
    """Several independent :func:`fit_lpv_matrices` problems solved together.

    The same results as one :func:`fit_lpv_matrices` call per problem (to the last bit),
    faster: problems with the same (K, d) are iterated in lockstep, so the per-call
    overhead of the interior point's many small array operations is paid once per group
    (the position and orientation fits of an elastic update: ~30 % less time).

    Parameters
    ----------
    problems : sequence of mappings
        The keyword arguments of :func:`fit_lpv_matrices` per problem: ``x_rel``,
        ``xdot``, ``gamma``, ``P`` (required) and ``eps``, ``max_norm``, ``A0``, ``rate`` (optional,
        same defaults).
    tol : float
        Relative duality-gap tolerance, shared (see :func:`fit_lpv_matrices`).

    Returns
    -------
    list of NDArray, shapes (K_i, d_i, d_i)
        The A_k of each problem, in order, each checked like :func:`fit_lpv_matrices`'s.

    Raises
    ------
    InvalidInputError
        A problem lacks a required argument, has an unknown one, or fails the checks of
        :func:`fit_lpv_matrices`.
    OptimizationError
        A solve failed or a result fails its LMI check.
    """
    return _fit_batch(problems, tol)[0]


def _fit_batch(
    problems: Sequence[Mapping[str, Any]], tol: float = DEFAULT_TOL
) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]]]:
    """:func:`fit_lpv_matrices_batch`, also returning per problem the (K,) max eigenvalues
    of ``A_k^T P + P A_k`` of its final check (computed from exactly the returned A; for
    ``P = I`` they are those of ``A_k + A_k^T``, bit for bit)."""
    t = _check_tol(tol)
    prepared = []
    for i, kw in enumerate(problems):
        unknown = set(kw) - _BATCH_KEYS
        missing = {"x_rel", "xdot", "gamma", "P"} - set(kw)
        if unknown or missing:
            raise InvalidInputError(
                f"Problem {i}: unknown arguments {sorted(unknown)}, missing {sorted(missing)}"
            )
        prepared.append(
            _prepare(
                kw["x_rel"],
                kw["xdot"],
                kw["gamma"],
                kw["P"],
                kw.get("eps", DEFAULT_EPS),
                kw.get("max_norm", DEFAULT_MAX_NORM),
                kw.get("A0"),
                kw.get("rate", 0.0),
            )
        )
    groups: dict[tuple[int, int], list[int]] = {}
    for i, (pb, _, _) in enumerate(prepared):
        groups.setdefault((pb.K, pb.d), []).append(i)
    out: list[NDArray[np.float64]] = [np.empty(0)] * len(prepared)
    lmis: list[NDArray[np.float64]] = [np.empty(0)] * len(prepared)
    for idx in groups.values():
        pbs = [prepared[i][0] for i in idx]
        sols = _solve_ipm_batch(pbs, t, [prepared[i][1] for i in idx])
        As, ls = _finish_batch(pbs, [phi for phi, _, _ in sols], [prepared[i][2] for i in idx])
        for i, A, lm in zip(idx, As, ls, strict=True):
            out[i] = A
            lmis[i] = lm
    return out, lmis


_BATCH_KEYS = frozenset({"x_rel", "xdot", "gamma", "P", "eps", "max_norm", "A0", "rate"})


def _check_tol(tol: float) -> float:
    t = float(tol)
    if not (0.0 < t < 1e-2):
        raise InvalidInputError(f"Expected 0 < tol < 1e-2, got {tol}")
    return t


def _prepare(x_rel, xdot, gamma, P, eps, max_norm, A0, rate=0.0):
    """Checked inputs -> (problem, warm start phi0 or None, P)."""
    X, V, G, Pm, eig = _check_inputs(x_rel, xdot, gamma, P)
    e, b, r = _check_bounds(eps, max_norm, float(eig[0][0]), X.shape[1], rate)
    K, d = G.shape[1], X.shape[1]
    A0m = None
    if A0 is not None:
        A0m = np.asarray(A0, dtype=float)
        if A0m.shape != (K, d, d) or not np.all(np.isfinite(A0m)):
            raise InvalidInputError(
                f"Expected finite A0 with shape ({K}, {d}, {d}), got {A0m.shape}"
            )
    pb = _Problem(X, V, G, Pm, e, b, eig, r)
    phi0 = None if A0m is None else pb.from_A(A0m)
    return pb, phi0, Pm


def _finish(pb: _Problem, phi: NDArray[np.float64], Pm: NDArray[np.float64]):
    """Interior-point solution -> (verified A_k (K, d, d), their (K,) LMI eigenvalues)."""
    A = pb.to_A(_repair(pb, phi))
    return A, _verify(A, Pm, pb.eps, pb.beta, pb, pb.rate)


def _finish_batch(
    pbs: list[_Problem], phis: list[NDArray[np.float64]], Pms: list[NDArray[np.float64]]
) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]]]:
    """:func:`_finish` of problems of the same (K, d), the same results (bit for bit) with
    one eigenvalue call for all of their boundary tests and one for all of their LMIs."""
    if len(pbs) == 1:
        A, lm = _finish(pbs[0], phis[0], Pms[0])
        return [A], [lm]
    K, d = pbs[0].K, pbs[0].d
    R = len(pbs)
    B = np.stack(phis).reshape(R * K, d, d)
    # _repair's test (rounding left a component on or outside the boundary: rare)
    C_up = np.stack([pb.C_up for pb in pbs])
    Sy = 0.5 * (B + B.transpose(0, 2, 1))
    lmin = np.linalg.eigvalsh((C_up[:, None] - Sy.reshape(R, K, d, d)).reshape(R * K, d, d))
    fro = np.sqrt((B.reshape(R * K, -1) ** 2).sum(axis=1))
    beta = np.repeat([pb.beta for pb in pbs], K)
    bad = ((lmin[:, 0] <= 0.0) | (fro >= beta)).reshape(R, K).any(axis=1).tolist()
    Bs = [_repair(pb, phi) if b else phi for pb, phi, b in zip(pbs, phis, bad, strict=True)]
    T = np.stack([pb.T for pb in pbs])[:, None]
    Ti = np.stack([pb.Ti for pb in pbs])[:, None]
    A = Ti @ np.stack(Bs).reshape(R, K, d, d) @ T  # (R, K, d, d)
    # _verify's tests, all problems at once (the first failing one raises)
    P = np.stack(Pms)[:, None]
    Q = A.transpose(0, 1, 3, 2) @ P + P @ A
    Qs = 0.5 * (Q + Q.transpose(0, 1, 3, 2))
    rates = np.array([pb.rate for pb in pbs])
    if (rates > 0.0).any():
        # the LMIs with their rates (-eps I - 2 rate P), in the same eigenvalue call
        Qr = Qs + (2.0 * rates)[:, None, None, None] * P
        ev = np.linalg.eigvalsh(np.concatenate([Qs, Qr]))[..., -1]
        lmi, lmi_r = ev[:R], ev[R:]
    else:
        lmi = lmi_r = np.linalg.eigvalsh(Qs)[..., -1]  # (R, K)
    Bm = (T @ A @ Ti).reshape(R, K, -1)
    nrm = np.sqrt((Bm * Bm).sum(axis=2))
    for r, pb in enumerate(pbs):
        _check_verified(lmi_r[r], nrm[r], pb.eps, pb.beta)
    return list(A), list(lmi)


def _verify(
    A: NDArray[np.float64],
    P: NDArray[np.float64],
    eps: float,
    beta: float,
    pb: _Problem | None = None,
    rate: float = 0.0,
) -> NDArray[np.float64]:
    """LMI (with ``rate``: of ``A_k^T P + P A_k + 2 rate P``) and norm bound of A (K, d, d),
    recomputed from A (the norms with the problem's ``T`` when given: the factor of the
    same eigendecomposition of P); returns the (K,) max eigenvalues of ``A_k^T P + P A_k``."""
    lmi = lmi_max_eigenvalues(A, P)
    lmi_r = lmi if rate == 0.0 else _shifted_lmi_max_eigenvalues(A, P, rate)
    if pb is None:
        nrm = lpv_norms(A, P)
    else:
        Bm = (pb.T @ A @ pb.Ti).reshape(A.shape[0], -1)
        nrm = np.sqrt((Bm * Bm).sum(axis=1))
    _check_verified(lmi_r, nrm, eps, beta)
    return lmi


def _shifted_lmi_max_eigenvalues(A, P, rate: float) -> NDArray[np.float64]:
    """(K,) largest eigenvalue of ``A_k^T P + P A_k + 2 rate P``."""
    Q = np.swapaxes(A, 1, 2) @ P + P @ A
    return np.linalg.eigvalsh(0.5 * (Q + np.swapaxes(Q, 1, 2)) + 2.0 * rate * P)[:, -1]


def _check_verified(
    lmi: NDArray[np.float64], nrm: NDArray[np.float64], eps: float, beta: float
) -> None:
    """Raise OptimizationError unless the (K,) LMI eigenvalues and norms satisfy the bounds."""
    if not (lmi <= -eps * (1.0 - 1e-9)).all():
        k = int(np.argmax(lmi))
        raise OptimizationError(
            f"A_{k} fails its LMI: max eig(A^T P + P A) = {lmi[k]:.6g} > -{eps:.6g}"
        )
    if not (nrm <= beta * (1.0 + 1e-6)).all():
        k = int(np.argmax(nrm))
        raise OptimizationError(f"A_{k} exceeds the norm bound: {nrm[k]:.6g} > {beta:.6g}")


def fit_lpv_matrices_cvxpy(
    x_rel: npt.ArrayLike,
    xdot: npt.ArrayLike,
    gamma: npt.ArrayLike,
    P: npt.ArrayLike,
    *,
    eps: float = DEFAULT_EPS,
    max_norm: float = DEFAULT_MAX_NORM,
    rate: float = 0.0,
) -> NDArray[np.float64]:
    """Reference: the problem of :func:`fit_lpv_matrices` in cvxpy, solved by Clarabel.

    Written directly in A_k: ``A_k^T P + P A_k << -eps I - 2 rate P`` and
    ``norm(T A_k T^-1, "fro") <= max_norm``. The result is only as exactly feasible as
    Clarabel's tolerances (not re-checked).
    """
    import cvxpy as cp

    X, V, G, Pm, (lam, U) = _check_inputs(x_rel, xdot, gamma, P)
    e, b, r = _check_bounds(eps, max_norm, float(lam[0]), X.shape[1], rate)
    T = np.sqrt(lam)[:, None] * U.T
    Ti = U / np.sqrt(lam)[None, :]
    N, d = X.shape
    K = G.shape[1]
    As = [cp.Variable((d, d)) for _ in range(K)]
    pred = sum(cp.multiply(G[:, [k]], X @ As[k].T) for k in range(K))
    cons = []
    for Ak in As:
        Lk = Ak.T @ Pm + Pm @ Ak
        cons.append(0.5 * (Lk + Lk.T) << -e * np.eye(d) - 2.0 * r * Pm)
        cons.append(cp.norm(T @ Ak @ Ti, "fro") <= b)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(V - pred)), cons)
    try:
        prob.solve(solver=cp.CLARABEL)
    except cp.SolverError as exc:
        raise OptimizationError(f"cvxpy LMI fit failed: {exc}") from exc
    if prob.status not in ("optimal", "optimal_inaccurate") or any(Ak.value is None for Ak in As):
        raise OptimizationError(f"cvxpy LMI fit failed (status {prob.status})")
    return np.stack([np.asarray(Ak.value) for Ak in As])


# --------------------------------------------------------------------------- rate prior


def rate_prior_samples(
    gamma: npt.ArrayLike, rate: float, scale: float, dim: int = 3
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Pseudo-samples of a ridge towards ``xdot = -rate x`` for :func:`fit_lpv_matrices`.

    Per component k with ``N_k = sum_n gamma_nk > 0``: ``dim`` samples ``x = a_k e_i``
    (``a_k^2 = scale^2 N_k``) with one-hot scheduling on k and ``xdot = -rate x``. Stacked
    under the real ``(x_rel, xdot, gamma)`` they add ``a_k^2 ||A_k + rate I||_F^2`` to the
    objective: N_k samples' worth of an isotropic DS spread over ``scale`` (units of x).
    Where the data of a component span much more than ``scale`` they decide; where they
    hardly move (the end of a demonstration, a hand held still) the component converges at
    ``rate`` instead of fitting the noise (spirals near the norm bound). Used by
    :func:`emp_core.ds.lpvds.fit_lpvds`, :func:`emp_core.ds.quaternion_ds.fit_quaternion_ds` and
    the elastic re-learning.

    Returns ``(X (dim K', dim), Xdot (dim K', dim), G (dim K', K))``, empty when
    ``scale == 0``.
    """
    G0 = np.asarray(gamma, dtype=float)
    if G0.ndim != 2 or not np.all(np.isfinite(G0)):
        raise InvalidInputError(f"Expected finite gamma with shape (N, K), got shape {G0.shape}")
    if not np.isfinite(float(rate)) or float(rate) <= 0.0:
        raise InvalidInputError(f"Expected prior_rate > 0 [1/s], got {rate}")
    if not np.isfinite(float(scale)) or float(scale) < 0.0:
        raise InvalidInputError(f"Expected prior_scale >= 0, got {scale}")
    return _rate_prior_samples_impl(G0, float(rate), float(scale), dim)


def _rate_prior_samples_impl(
    gamma: NDArray[np.float64], rate: float, scale: float, dim: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Unchecked :func:`rate_prior_samples` (gamma finite (N, K), rate > 0, scale >= 0)."""
    K = gamma.shape[1]
    nk = gamma.sum(axis=0)
    if scale > 0.0 and (nk > 0.0).all():  # every component (posteriors are > 0)
        X = ((scale * np.sqrt(nk))[:, None, None] * np.eye(dim)[None]).reshape(-1, dim)
        return X, -rate * X, np.repeat(np.eye(K), dim, axis=0)
    ks = np.flatnonzero(nk > 0.0) if scale > 0.0 else np.empty(0, dtype=int)
    a = scale * np.sqrt(nk[ks])
    X = (a[:, None, None] * np.eye(dim)[None]).reshape(-1, dim)
    G = np.zeros((dim * ks.size, K))
    G[np.arange(dim * ks.size), np.repeat(ks, dim)] = 1.0
    return X, -rate * X, G

"""Compiled kernels of the interior-point methods (optional: numba).

The LMI interior point of :mod:`emp_core.ds.lmi_ipm` works on K blocks of d x d matrices
(d in {2, 3}, K up to ~20) and one (K d^2) x (K d^2) Newton system per iteration. Written
with numpy array operations (:func:`emp_core.ds.lmi_ipm.solve_ipm_batch`, the reference
implementation) an elastic update spends most of its time in the per-call overhead of
~5000 small numpy calls, not in arithmetic. :func:`lmi_ipm_kernel` is the same method, the
same iterates (equal up to rounding: sums are taken in another order), as one compiled
loop written out on scalars, the Cholesky factorisation of the Newton matrix included
(:func:`~emp_core.ds.kernel_blocks.cholesky_lower`, in place: faster than LAPACK's
``potrf`` at these sizes). :func:`lmi_setup_kernel` and :func:`lmi_finish_kernel` are the problem's set-up
(Hessian, linear term, start) and its conversion back to A_k with the norm and boundary
tests, compiled likewise (bodies in :mod:`emp_core.ds.lmi_blocks`;
:func:`emp_core.ds.lmi_ipm.solve_compiled` chains the three). :func:`lmi_solve_kernel` is
the whole fit of one problem in three calls: the input checks, the eigendecomposition of P
and the set-up, the interior point, the finish with the norm test and the LMI eigenvalues
(the same compiled functions; ~0.1 ms of numpy and call overhead less per problem), falling
back to the checked path on anything unusual.
:func:`hinge_ipm_kernel` does the same for the P-QLF interior point of
:mod:`emp_core.ds.lyapunov_ipm` (:func:`~emp_core.ds.lyapunov_ipm.solve_hinge`; its body is
in :mod:`emp_core.ds.hinge_kernel`). The small
d x d blocks both use are in :mod:`emp_core.ds.kernel_blocks`.

numba is an optional dependency (the ``fast`` extra): when it cannot be imported,
:data:`AVAILABLE` is False and the solvers use their numpy implementations. Compilation
is eager (explicit signatures, at the import of this module) and cached on disk
(``cache=True``), so no real-time call pays for the JIT. Setting the environment variable
``EMP_NUMBA=0`` before the import disables the kernels (the numpy paths run).

Status codes of :func:`lmi_ipm_kernel`: :data:`CONVERGED`, :data:`NOT_CONVERGED` (the
iteration limit with a duality gap above 1 % of the objective) and :data:`SCHUR_FAILED`
(the Newton matrix was not positive definite, even regularised).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from emp_core.exceptions import InvalidInputError

from .hinge_kernel import CONVERGED, NOT_CONVERGED, hinge_ipm
from .kernel_blocks import (
    JIT_OPTIONS,
    NUMBA,
    cho_solve,
    cholesky_lower,
    hinge_gmm_data,
    matvec,
    min_gen_eig,
    objective,
    pull_into_balls,
    spd_inverse,
)
from .kernel_support import compile_or_fall_back
from .lmi_blocks import (
    LMI_FAILS,
    NEEDS_REPAIR,
    lmi_finish,
    lmi_input_flags,
    lmi_setup,
    lmi_top_eigs,
)

__all__ = [
    "AVAILABLE",
    "CONVERGED",
    "NOT_CONVERGED",
    "SCHUR_FAILED",
    "hinge_gmm_data_kernel",
    "hinge_ipm_kernel",
    "lmi_finish_kernel",
    "lmi_input_flags_kernel",
    "lmi_ipm_kernel",
    "lmi_setup_kernel",
    "lmi_solve_kernel",
    "lmi_top_eigs_kernel",
    "numpy_only",
    "use_kernel",
]

SCHUR_FAILED = 2


def _lmi_ipm(H, q, Cup, half_b2, f0, phi0, tol, qmax, K, d, tau, beta, max_iter, mu0_rel, out):
    """The interior-point method of :func:`emp_core.ds.lmi_ipm.solve_ipm_batch` on one
    problem (see there; the same steps in the same order). ``H`` (n, n) the Hessian,
    ``q`` (n,), ``Cup`` (d, d) the LMI bound, ``half_b2`` = beta^2 / 2, ``phi0`` (n,) the
    strictly feasible start; the solution goes into ``out`` (n,). Returns (status,
    iterations, normalised objective, LAPACK-style failure flag)."""
    d2 = d * d
    n = K * d2
    phi = phi0.copy()
    S = np.empty((K, d, d))
    Z = np.empty((K, d, d))
    Si = np.empty((K, d, d))
    Zi = np.empty((K, d, d))
    dS = np.empty((K, d, d))
    dZ = np.empty((K, d, d))
    Zt = np.empty((K, d, d))
    W1 = np.empty((d, d))
    W2 = np.empty((d, d))
    g = np.empty(K)
    t = np.empty(K)
    y = np.empty(K)
    rg = np.empty(K)
    rg2 = np.empty(K)
    yt = np.empty(K)
    yt_ = np.empty(K)
    pd = np.empty(K)
    dt = np.empty(K)
    dy = np.empty(K)
    wk = np.empty(K)
    Hphi = np.empty(n)
    gq = np.empty(n)
    rd = np.empty(n)
    rhs = np.empty(n)
    dphi = np.empty(n)
    HKM = np.empty((K, d2, d2))
    Sch = np.empty((n, n))
    for k in range(K):
        o = k * d2
        nn = 0.0
        for a in range(d):
            for b in range(d):
                S[k, a, b] = Cup[a, b] - 0.5 * (phi[o + a * d + b] + phi[o + b * d + a])
        for j in range(d2):
            nn += phi[o + j] * phi[o + j]
        g[k] = half_b2 - 0.5 * nn
        t[k] = g[k]
    nu = float(K * d + K)
    obj0 = objective(H, q, f0, phi)
    mu0 = mu0_rel * max(obj0, 1e-12) / nu
    for k in range(K):
        spd_inverse(S[k], Si[k])
        for a in range(d):
            for b in range(d):
                Z[k, a, b] = mu0 * Si[k, a, b]
        y[k] = mu0 / t[k]
    a_prev = 1.0
    gap = math.inf
    fval = math.nan
    for it in range(max_iter):
        for k in range(K):
            rg[k] = g[k] - t[k]
            spd_inverse(S[k], Si[k])
            spd_inverse(Z[k], Zi[k])
            yt_[k] = y[k] * t[k]
        zs = 0.0
        for k in range(K):
            for a in range(d):
                for b in range(d):
                    zs += Z[k, a, b] * S[k, a, b]
        sy = 0.0
        for k in range(K):
            sy += yt_[k]
        gap = zs + sy
        rmax = 0.0
        matvec(H, phi, Hphi)
        for i in range(n):
            gq[i] = Hphi[i] + q[i]
        for k in range(K):
            o = k * d2
            for a in range(d):
                for b in range(d):
                    j = o + a * d + b
                    rd[j] = gq[j] + (Z[k, a, b] + y[k] * phi[j])
                    rmax = max(rmax, abs(rd[j]))
        have_f = False
        if rmax <= 1e-6 * qmax:
            fval = 0.0
            for i in range(n):
                fval += phi[i] * (0.5 * Hphi[i] + q[i])
            fval += f0
            have_f = True
            gmin = math.inf
            gap_true = zs
            for k in range(K):
                gmin = min(gmin, g[k])
                gap_true += y[k] * g[k]
            if gap_true <= tol * fval + 1e-12:
                if gmin >= 0.0:
                    out[:] = phi
                    return CONVERGED, it, fval, 0
                if pull_into_balls(Cup, beta, tau, phi, K, d, rhs):
                    f2 = objective(H, q, f0, rhs)
                    if f2 - (fval - gap_true) <= tol * f2 + 1e-12:
                        out[:] = rhs
                        return CONVERGED, it, f2, 0
        if it == max_iter - 1 and not have_f:
            fval = 0.0
            for i in range(n):
                fval += phi[i] * (0.5 * Hphi[i] + q[i])
            fval += f0
            have_f = True
        for k in range(K):
            yt[k] = y[k] / t[k]
        # the HKM operator per block: vec(X) -> vec(sym(Z X Si)) on symmetric X, i.e.
        # Fs (Z kron Si) Fs with Fs = vec(B) -> vec(sym B)
        for k in range(K):
            for a in range(d):
                for b in range(d):
                    r = a * d + b
                    for c in range(d):
                        for e in range(d):
                            HKM[k, r, c * d + e] = 0.25 * (
                                Z[k, a, c] * Si[k, b, e] + Z[k, b, c] * Si[k, a, e]
                                + Z[k, a, e] * Si[k, b, c] + Z[k, b, e] * Si[k, a, c]
                            )  # fmt: skip
        _schur_into(H, HKM, phi, yt, y, K, d, Sch)
        # factorised in place: Sch's lower triangle becomes L
        if not cholesky_lower(Sch):
            if not have_f:
                fval = 0.0
                for i in range(n):
                    fval += phi[i] * (0.5 * Hphi[i] + q[i])
                fval += f0
                have_f = True
            if gap <= 1e-2 * fval + 1e-9 and rmax <= 1e-4 * qmax:
                out[:] = phi
                return CONVERGED, it, fval, 0
            _schur_into(H, HKM, phi, yt, y, K, d, Sch)  # (the failed attempt overwrote it)
            dmax = 0.0
            for i in range(n):
                dmax = max(dmax, abs(Sch[i, i]))
            for i in range(n):
                Sch[i, i] += 1e-12 * dmax
            if not cholesky_lower(Sch):
                out[:] = phi
                return SCHUR_FAILED, it, fval, 1
        L = Sch
        # predictor (affine direction)
        for k in range(K):
            o = k * d2
            c = yt[k] * rg[k]
            for j in range(d2):
                rhs[o + j] = c * phi[o + j] - gq[o + j]
        cho_solve(L, rhs, dphi)
        for k in range(K):
            o = k * d2
            for a in range(d):
                for b in range(d):
                    dS[k, a, b] = -0.5 * (dphi[o + a * d + b] + dphi[o + b * d + a])
            s = 0.0
            for j in range(d2):
                s += phi[o + j] * dphi[o + j]
            pd[k] = s
            for r in range(d2):
                s = 0.0
                for c in range(d2):
                    s += HKM[k, r, c] * dphi[o + c]
                dZ[k, r // d, r % d] = s - Z[k, r // d, r % d]
            dt[k] = rg[k] - pd[k]
            dy[k] = (pd[k] - g[k]) * yt[k]
        coef = 0.1 if a_prev > 0.5 else (0.3 if a_prev > 0.1 else 0.6)
        smu = coef * gap / nu
        # corrector: Mehrotra's second-order terms
        for k in range(K):
            for a in range(d):
                for b in range(d):
                    s = 0.0
                    for j in range(d):
                        s += dZ[k, a, j] * dS[k, j, b]
                    W1[a, b] = s
            for a in range(d):
                for b in range(d):
                    s = 0.0
                    for j in range(d):
                        s += W1[a, j] * Si[k, j, b]
                    W2[a, b] = s
            for a in range(d):
                for b in range(d):
                    Zt[k, a, b] = smu * Si[k, a, b] - Z[k, a, b] - 0.5 * (W2[a, b] + W2[b, a])
            o = k * d2
            s = 0.0
            for j in range(d2):
                s += dphi[o + j] * dphi[o + j]
            rg2[k] = rg[k] - 0.5 * s
            rc = smu - yt_[k] - dy[k] * dt[k]
            wk[k] = (rc - y[k] * rg2[k]) / t[k]
            for a in range(d):
                for b in range(d):
                    j = o + a * d + b
                    rhs[j] = -rd[j] - (Zt[k, a, b] + wk[k] * phi[j])
        cho_solve(L, rhs, dphi)
        worst = math.inf
        for k in range(K):
            o = k * d2
            for a in range(d):
                for b in range(d):
                    dS[k, a, b] = -0.5 * (dphi[o + a * d + b] + dphi[o + b * d + a])
            s = 0.0
            for j in range(d2):
                s += phi[o + j] * dphi[o + j]
            pd[k] = s
            for r in range(d2):
                s = 0.0
                for c in range(d2):
                    s += HKM[k, r, c] * dphi[o + c]
                dZ[k, r // d, r % d] = s + Zt[k, r // d, r % d]
            dt[k] = rg2[k] - pd[k]
            dy[k] = yt[k] * pd[k] + wk[k]
            # largest step keeping t, y > 0 and S, Z > 0
            worst = min(worst, min_gen_eig(Si[k], dS[k], W1))
            worst = min(worst, min_gen_eig(Zi[k], dZ[k], W1))
            worst = min(worst, dt[k] / t[k])
            worst = min(worst, dy[k] / y[k])
        mx = -worst
        alpha = min(1.0, 0.99 / mx) if mx > 0.0 else 1.0
        a_prev = alpha
        for i in range(n):
            phi[i] += alpha * dphi[i]
        for k in range(K):
            for a in range(d):
                for b in range(d):
                    S[k, a, b] += alpha * dS[k, a, b]
                    Z[k, a, b] += alpha * dZ[k, a, b]
            t[k] += alpha * dt[k]
            y[k] += alpha * dy[k]
            o = k * d2
            s = 0.0
            for j in range(d2):
                s += phi[o + j] * phi[o + j]
            g[k] = half_b2 - 0.5 * s
            t[k] = max(t[k], g[k])
    out[:] = phi
    if not gap <= 1e-2 * fval + 1e-9:
        return NOT_CONVERGED, max_iter - 1, gap, 0
    return CONVERGED, max_iter - 1, fval, 0


def _schur_into(H, HKM, phi, yt, y, K, d, Sch):
    """The Newton (Schur complement) matrix of :func:`_lmi_ipm` into the lower triangle
    (with the diagonal) of ``Sch`` (n, n), the part its factorisation reads: ``H`` plus per
    block k the HKM operator, ``y_k I`` and ``(y_k / t_k) phi_k phi_k^T``."""
    n = H.shape[0]
    d2 = d * d
    for i in range(n):
        for j in range(i + 1):
            Sch[i, j] = H[i, j]
    for k in range(K):
        o = k * d2
        for r in range(d2):
            for c in range(r + 1):
                Sch[o + r, o + c] += HKM[k, r, c] + (phi[o + r] * yt[k]) * phi[o + c]
            Sch[o + r, o + r] += y[k]


if NUMBA is not None:
    _schur_into = NUMBA.njit(**JIT_OPTIONS)(_schur_into)


def _compile() -> tuple[Callable[..., Any], ...] | None:
    """The two solvers, the LMI problem's input test, set-up, finish and LMI eigenvalues
    and the P-QLF's hinge data compiled for their signatures (at import; loaded from numba's cache after the
    first time), or None without numba."""
    if NUMBA is None:
        return None
    f8, i8, b1 = NUMBA.float64, NUMBA.int64, NUMBA.boolean
    v, m, m3 = f8[::1], f8[:, ::1], f8[:, :, ::1]
    lmi_sig = NUMBA.types.Tuple((i8, i8, f8, i8))(
        m, v, m, f8, f8, v, f8, f8, i8, i8, f8, f8, i8, f8, v
    )
    hinge_sig = NUMBA.types.Tuple((i8, f8, i8, f8))(m, v, m3, f8, f8, i8, m)
    setup_sig = NUMBA.types.UniTuple(f8, 2)(
        m, m, m, m, m, v, f8, f8, f8, m3, b1, v, m, v, m, v
    )
    finish_sig = i8(v, m, f8, m, m, m, f8, f8, i8, i8, m3, v)
    global _C_IPM, _C_SETUP, _C_FINISH, _C_FLAGS, _C_EIGS
    _C_IPM = NUMBA.njit(lmi_sig, **JIT_OPTIONS)(_lmi_ipm)
    _C_SETUP = NUMBA.njit(setup_sig, **JIT_OPTIONS)(lmi_setup)
    _C_FINISH = NUMBA.njit(finish_sig, **JIT_OPTIONS)(lmi_finish)
    _C_FLAGS = NUMBA.njit(i8(m, m, m, m), **JIT_OPTIONS)(lmi_input_flags)
    _C_EIGS = NUMBA.njit(NUMBA.types.none(m3, m, v), **JIT_OPTIONS)(lmi_top_eigs)
    # (the two halves of lmi_solve_kernel call the kernels above, compiled after them with
    # their code linked in; the interior point between them is called on its own: linked
    # into a caller, its code would be optimised again, ~13 s of compilation)
    prepare_sig = i8(m, m, m, m, f8, f8, f8, m3, b1, v, m, m, m, v, m, v, m, v, v)
    conclude_sig = i8(v, m, f8, m, m, m, f8, f8, m3, v, v)
    return (
        _C_IPM,
        NUMBA.njit(hinge_sig, **JIT_OPTIONS)(hinge_ipm),
        _C_SETUP,
        _C_FINISH,
        _C_FLAGS,
        NUMBA.njit(i8(m, m, v, f8, f8, m3, m, v), **JIT_OPTIONS)(hinge_gmm_data),
        _C_EIGS,
        NUMBA.njit(prepare_sig, **JIT_OPTIONS)(_lmi_prepare),
        NUMBA.njit(conclude_sig, **JIT_OPTIONS)(_lmi_conclude),
    )


# the compiled parts of _lmi_prepare / _lmi_conclude (set by _compile before it compiles them)
_C_IPM: Any = None
_C_SETUP: Any = None
_C_FINISH: Any = None
_C_FLAGS: Any = None
_C_EIGS: Any = None

#: Codes of :func:`lmi_solve_kernel`: solved and every check passed (0), or the first check
#: that did not pass (the caller then runs the checked path, which raises or repairs).
SOLVED, REFUSED_INPUT, NOT_POSITIVE_DEFINITE, BAD_BOUNDS, SOLVE_FAILED, NEEDS_CHECKED_FINISH = (
    0, 1, 2, 3, 4, 5,
)  # fmt: skip


def _lmi_prepare(X, V, G, P, eps, beta, rate, A0, warm, consts, Pm, T, Ti, lam, H, q, Cup,
                 phi0, scal):  # fmt: skip
    """The first half of :func:`lmi_solve_kernel`: the checks of
    :func:`emp_core.ds.lmi._check_inputs` (:func:`lmi_input_flags`, P symmetrised into
    ``Pm`` (d, d), its eigendecomposition by LAPACK's syevd, positive definite) and of
    ``_check_bounds``, then :func:`emp_core.ds.lmi_ipm.solve_compiled`'s ``T``, ``Ti`` (d,
    d), ``lam`` (d,) and set-up (``H``, ``q``, ``Cup``, ``phi0``; ``scal`` (2,) = qmax,
    tau): the same functions and formulas. Returns :data:`SOLVED` or the first test's code
    that did not pass."""
    if _C_FLAGS(X, V, G, P) != 0:
        return REFUSED_INPUT
    d = X.shape[1]
    for a in range(d):
        for b in range(d):
            Pm[a, b] = 0.5 * (P[a, b] + P[b, a])
    w, U = np.linalg.eigh(Pm)
    if not w[0] > 0.0:
        return NOT_POSITIVE_DEFINITE
    if not (eps > 0.0 and math.isfinite(eps) and beta > 0.0 and math.isfinite(beta)):
        return BAD_BOUNDS
    if not (rate >= 0.0 and math.isfinite(rate)):
        return BAD_BOUNDS
    if (eps / (2.0 * w[0]) + rate) * math.sqrt(d) >= beta:
        return BAD_BOUNDS
    # T = diag(sqrt(lam)) U^T, Ti = U diag(1 / sqrt(lam)) (solve_compiled's products)
    for a in range(d):
        lam[a] = w[a]
        sa = math.sqrt(w[a])
        for b in range(d):
            T[a, b] = sa * U[b, a]
            Ti[b, a] = U[b, a] / sa
    qmax, tau = _C_SETUP(X, V, G, T, Ti, lam, eps, beta, rate, A0, warm, consts, H, q, Cup, phi0)
    scal[0] = qmax
    scal[1] = tau
    return SOLVED


def _lmi_conclude(phi, Cup, beta, T, Ti, Pm, rate, bound, A, lmi, nrm):
    """The second half of :func:`lmi_solve_kernel`: :func:`lmi_finish` (A_k, their norms
    and the boundary and LMI tests), the norm test of ``_check_norms`` and the LMI
    eigenvalues of :func:`lmi_top_eigs` into ``A`` (K, d, d), ``nrm``, ``lmi`` (K,).
    Returns :data:`SOLVED` or :data:`NEEDS_CHECKED_FINISH`."""
    K, d = A.shape[0], A.shape[1]
    if _C_FINISH(phi, Cup, beta, T, Ti, Pm, 2.0 * rate, bound, K, d, A, nrm) != 0:
        return NEEDS_CHECKED_FINISH
    for k in range(K):
        if not nrm[k] <= beta * (1.0 + 1e-6):
            return NEEDS_CHECKED_FINISH
    _C_EIGS(A, Pm, lmi)
    return SOLVED


def _compile_or_fall_back() -> tuple[Callable[..., Any], ...] | None:
    """:func:`_compile`, or None (the numpy solvers) with a warning when this numba cannot
    compile the kernels (e.g. a release that changed an internal the kernels use)."""
    # (a lambda: _compile is looked up when called, so a test can replace it)
    return compile_or_fall_back(
        lambda: _compile(), "the compiled interior points", "the numpy solvers are used"
    )


_KERNELS = _compile_or_fall_back()
#: True when the compiled kernels are in use (numba importable and not disabled).
AVAILABLE = _KERNELS is not None


def lmi_ipm_kernel(
    H: np.ndarray,
    q: np.ndarray,
    Cup: np.ndarray,
    half_b2: float,
    f0: float,
    phi0: np.ndarray,
    tol: float,
    qmax: float,
    K: int,
    d: int,
    tau: float,
    beta: float,
    max_iter: int,
    mu0_rel: float,
    out: np.ndarray,
) -> tuple[int, int, float, int]:
    """The compiled LMI interior point on one problem (see :func:`_lmi_ipm`); requires
    :data:`AVAILABLE`. Arrays float64 C-contiguous: ``H`` (n, n), ``q`` (n,), ``Cup``
    (d, d), ``phi0`` (n,), ``out`` (n,) (written), n = K d^2."""
    if _KERNELS is None:
        raise RuntimeError(_MISSING)
    return _KERNELS[0](
        _arg(H), _arg(q), _arg(Cup), half_b2, f0, _arg(phi0), tol, qmax, K, d, tau, beta,
        max_iter, mu0_rel, out,
    )  # fmt: skip


def lmi_solve_kernel(
    X: np.ndarray,
    V: np.ndarray,
    G: np.ndarray,
    P: np.ndarray,
    eps: float,
    beta: float,
    rate: float,
    A0: np.ndarray | None,
    tol: float,
    bound: float,
    consts: np.ndarray,
    max_iter: int,
    mu0_rel: float,
) -> tuple[int, np.ndarray, np.ndarray]:
    """The whole compiled LMI fit of one problem in three compiled calls: the checks of
    :func:`emp_core.ds.lmi._check_inputs` and ``_check_bounds`` with the set-up
    (:func:`_lmi_prepare`), the interior point, its finish with the norm test and the LMI
    eigenvalues (:func:`_lmi_conclude`): the same functions as the checked path
    (:func:`emp_core.ds.lmi_ipm.solve_compiled`, ...), the same values. Requires
    :data:`AVAILABLE`. ``X``, ``V`` (N, d), ``G`` (N, K), ``P`` (d, d) float64 C-contiguous
    writeable (as :func:`lmi_input_flags_kernel` takes them, else the caller's checked path),
    ``A0`` (K, d, d) the warm start or None, ``bound`` the final LMI test's
    ``lambda_max <= -bound``, ``consts`` the set-up's constants. Returns ``(code, A (K, d,
    d), lmi (K,))``: :data:`SOLVED` (A and lmi verified), or the first test that did not
    pass (the caller then takes the checked path, which raises its error or repairs)."""
    if _KERNELS is None:
        raise RuntimeError(_MISSING)
    d = X.shape[1]
    K = G.shape[1]
    n = K * d * d
    Pm, T, Ti, Cup = np.empty((d, d)), np.empty((d, d)), np.empty((d, d)), np.empty((d, d))
    lam, scal = np.empty(d), np.empty(2)
    H, q, phi0, phi = np.empty((n, n)), np.empty(n), np.empty(n), np.empty(n)
    A, lmi, nrm = np.empty((K, d, d)), np.empty(K), np.empty(K)
    warm = A0 is not None
    code = _KERNELS[7](
        X, V, G, P, eps, beta, rate, _NO_A0 if A0 is None else _arg(A0), warm, consts,
        Pm, T, Ti, lam, H, q, Cup, phi0, scal,
    )  # fmt: skip
    if code != SOLVED:
        return int(code), A, lmi
    status, _, _, _ = _KERNELS[0](
        H, q, Cup, 0.5 * beta * beta, 1.0, phi0, tol, scal[0], K, d, scal[1], beta, max_iter,
        mu0_rel, phi,
    )  # fmt: skip
    if status != CONVERGED:
        return SOLVE_FAILED, A, lmi
    code = _KERNELS[8](phi, Cup, beta, T, Ti, Pm, rate, bound, A, lmi, nrm)
    return int(code), A, lmi

def lmi_setup_kernel(
    X: np.ndarray,
    V: np.ndarray,
    G: np.ndarray,
    T: np.ndarray,
    Ti: np.ndarray,
    lam: np.ndarray,
    eps: float,
    beta: float,
    rate: float,
    A0: np.ndarray | None,
    consts: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, float]:
    """The compiled set-up of an LMI problem (see :func:`emp_core.ds.lmi_blocks.lmi_setup`);
    requires :data:`AVAILABLE`. Arrays float64: ``X``, ``V`` (N, d), ``G`` (N, K), ``T``,
    ``Ti`` (d, d), ``lam`` (d,), ``A0`` (K, d, d) or None, ``consts`` (3,). Returns
    ``(H (n, n), q (n,), Cup (d, d), phi_start (n,), qmax, tau)``."""
    if _KERNELS is None:
        raise RuntimeError(_MISSING)
    d = X.shape[1]
    K = G.shape[1]
    n = K * d * d
    H = np.empty((n, n))
    q = np.empty(n)
    Cup = np.empty((d, d))
    phi = np.empty(n)
    warm = A0 is not None
    A0a = _NO_A0 if A0 is None else _arg(A0)
    qmax, tau = _KERNELS[2](
        _arg(X), _arg(V), _arg(G), _arg(T), _arg(Ti), _arg(lam), eps, beta, rate,
        A0a, warm, consts, H, q, Cup, phi,
    )  # fmt: skip
    return H, q, Cup, phi, qmax, tau


_NO_A0 = np.zeros((0, 0, 0))


def lmi_finish_kernel(
    phi: np.ndarray,
    Cup: np.ndarray,
    beta: float,
    T: np.ndarray,
    Ti: np.ndarray,
    P: np.ndarray,
    rate: float,
    eps: float,
    K: int,
    d: int,
) -> tuple[np.ndarray, np.ndarray, bool, bool]:
    """The compiled finish of an LMI solve (see :func:`emp_core.ds.lmi_blocks.lmi_finish`
    with ``shift = 2 rate``, ``bound = eps``); requires :data:`AVAILABLE`. Returns ``(A (K,
    d, d), norms (K,), needs_repair, lmi_ok)``, ``lmi_ok``: every
    ``lambda_max(A_k^T P + P A_k + 2 rate P) < -eps``."""
    if _KERNELS is None:
        raise RuntimeError(_MISSING)
    A = np.empty((K, d, d))
    nrm = np.empty(K)
    flags = _KERNELS[3](
        _arg(phi), _arg(Cup), beta, _arg(T), _arg(Ti), _arg(P), 2.0 * rate, eps, K, d, A, nrm
    )
    return A, nrm, bool(flags & NEEDS_REPAIR), not flags & LMI_FAILS


def hinge_ipm_kernel(
    G: np.ndarray,
    c: np.ndarray,
    E: np.ndarray,
    eps: float,
    tol: float,
    max_iter: int,
    P_out: np.ndarray,
) -> tuple[int, float, int, float]:
    """The compiled P-QLF hinge interior point (see
    :func:`emp_core.ds.hinge_kernel.hinge_ipm`); requires
    :data:`AVAILABLE`. Arrays float64 C-contiguous: ``G`` (N, m), ``c`` (N,), ``E``
    (m, d, d), ``P_out`` (d, d) (written). Returns (status, objective, iterations, gap)."""
    if _KERNELS is None:
        raise RuntimeError(_MISSING)
    return _KERNELS[1](
        _arg(G), _arg(c), _arg(E), eps, tol, max_iter, P_out
    )


def lmi_input_flags_kernel(
    X: np.ndarray, V: np.ndarray, G: np.ndarray, P: np.ndarray
) -> int | None:
    """The compiled input test of an LMI problem (see
    :func:`emp_core.ds.lmi_blocks.lmi_input_flags`), or None when an array is not as the
    kernel takes it (float64, 2-D, C-contiguous, writeable) or the kernels are off: the
    caller then runs its numpy checks."""
    if _KERNELS is None or _DISABLED[0]:
        return None
    for a in (X, V, G, P):
        if not (type(a) is np.ndarray and a.dtype == _F8 and a.ndim == 2):
            return None
        fl = a.flags
        if not (fl.c_contiguous and fl.writeable):
            return None
    return int(_KERNELS[4](X, V, G, P))


def hinge_gmm_data_kernel(
    X: np.ndarray, V: np.ndarray, w: np.ndarray, margin: float, zero_rel: float, E: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The compiled hinge data of the GMM-informed P-QLF (see
    :func:`emp_core.ds.kernel_blocks.hinge_gmm_data`); requires :data:`AVAILABLE`. ``X``,
    ``V`` (N, d), ``w`` (N,), ``E`` (m, d, d). Returns ``G`` (n, m), ``c`` (n,) of the n
    informative points (n = 0: none)."""
    if _KERNELS is None:
        raise RuntimeError(_MISSING)
    N = X.shape[0]
    G = np.empty((N, E.shape[0]))
    c = np.empty(N)
    r = _KERNELS[5](_arg(X), _arg(V), _arg(w), margin, zero_rel, _arg(E), G, c)
    return G[:r], c[:r]


def lmi_top_eigs_kernel(A: np.ndarray, P: np.ndarray) -> np.ndarray:
    """The compiled (K,) largest eigenvalues of ``P A_k + A_k^T P`` (see
    :func:`emp_core.ds.lmi_blocks.lmi_top_eigs`); requires :data:`AVAILABLE`. ``A``
    (K, d, d), ``P`` (d, d) symmetric."""
    if _KERNELS is None:
        raise RuntimeError(_MISSING)
    out = np.empty(A.shape[0])
    _KERNELS[6](_arg(A), _arg(P), out)
    return out


def _arg(a: np.ndarray) -> np.ndarray:
    """``a`` as the kernels' signatures take it: float64, C-contiguous, writeable (numba
    types read-only arrays apart; a copy only when needed). The usual case (already so) is
    tested first: ``np.require`` alone costs ~20x that test."""
    if type(a) is np.ndarray and a.dtype == _F8:
        fl = a.flags
        if fl.c_contiguous and fl.writeable:
            return a
    return np.require(a, dtype=np.float64, requirements=("C", "W"))


_F8 = np.dtype(np.float64)


_DISABLED = [0]  # depth of nested numpy_only() blocks


@contextlib.contextmanager
def numpy_only() -> Iterator[None]:
    """Within the block the solvers' default backend is numpy, and so is every other compiled
    kernel's caller (:mod:`emp_core.ds.mixture_kernels`, :mod:`emp_core.adapt.edit_kernels`):
    process-wide, for same-run comparisons in benchmarks and tests; not thread-safe against
    concurrent solves."""
    _DISABLED[0] += 1
    try:
        yield
    finally:
        _DISABLED[0] -= 1


def use_kernel(backend: str | None) -> bool:
    """Whether a solver runs its compiled kernel: ``backend`` None (the default: the kernel
    when :data:`AVAILABLE` and not inside :func:`numpy_only`), ``"numba"`` (required:
    InvalidInputError without numba) or ``"numpy"`` (the numpy implementation)."""
    if backend is None:
        return AVAILABLE and not _DISABLED[0]
    if backend == "numpy":
        return False
    if backend == "numba":
        if not AVAILABLE:
            raise InvalidInputError("backend 'numba' requested, but numba is not available")
        return True
    raise InvalidInputError(f"Expected backend None, 'numba' or 'numpy', got {backend!r}")


_MISSING = "the compiled kernels are not available (numba missing or EMP_NUMBA=0)"

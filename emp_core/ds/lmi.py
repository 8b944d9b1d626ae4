"""Certified least-squares fit of the LPV-DS system matrices A_k (the LMI problem).

Given demonstrated positions relative to the attractor ``x_i`` (N, d), velocities
``xdot_i`` (N, d), scheduling weights ``gamma_ik`` (N, K) and a Lyapunov matrix P (d, d),
:func:`fit_lpv_matrices` solves

    minimise    sum_i || xdot_i - sum_k gamma_ik A_k x_i ||^2
    subject to  A_k^T P + P A_k <= -eps I - 2 rate P   (stability LMI, exact)
                || T A_k T^{-1} ||_F <= max_norm     (norm bound; T^T T = P)

for k = 1..K. It is used for the position DS (P from :mod:`emp_core.ds.lyapunov`) and for the
orientation DS (its chart P-QLF, or ``P = I``: ``A_k + A_k^T <= -eps I`` and
``||A_k||_F <= max_norm``).

Change of variables
-------------------
With ``P = U diag(lam) U^T`` let ``T = diag(sqrt(lam)) U^T`` (so ``T^T T = P``) and
``B_k = T A_k T^{-1}``. Then ``A_k^T P + P A_k = T^T (B_k + B_k^T) T``, so the LMI is
exactly ``sym(B_k) <= -(eps/2) diag(1/lam) - rate I`` with ``sym(B) = (B + B^T)/2`` -- no
conservatism. ``rate`` >= 0 [1/s] is a certified exponential rate: ``Vdot <= -2 rate V``
for ``V = x^T P x``, so ``|x|_P`` decays at least as ``exp(-rate t)`` in every direction
(default 0: the margin ``eps`` alone). The norm bound ``||B_k||_F <= max_norm`` is
invariant under rotations of the data and implies ``||A_k||_P <= max_norm`` (the operator
norm induced by ``|x|_P = sqrt(x^T P x)``), ``||A_k||_2 <= sqrt(cond P) max_norm``, and for
``P = I`` ``||A_k||_2 <= ||A_k||_F <= max_norm`` [1/s] (the published fit has no bound: its
large ``||A_k||_F`` make explicit integration overshoot near the attractor). In
B-coordinates the objective is ``sum_b (1/lam_b) || (T xdot)_b - Zeta phi_b ||^2``
(``Zeta`` the (N, K d) matrix of ``gamma_ik (T x_i)``): a quadratic whose
(K d^2) x (K d^2) Hessian is formed once per call.

Solver
------
A dense primal-dual interior-point method (:mod:`emp_core.ds.lmi_ipm`) that starts from the
strictly feasible ``B_k = -tau I`` (or from the warm start ``A0`` blended with it) and stops
at a feasible point whose objective is within ``1 + tol`` of the optimum (default
``tol`` 1e-3). :func:`fit_lpv_matrices_batch` iterates several problems of the same size in
lockstep. The returned A_k satisfy the constraints exactly; they are re-checked with
eigenvalues (:func:`emp_core.ds.linalg.lmi_max_eigenvalues`) before returning
(:class:`~emp_core.exceptions.OptimizationError` otherwise). With the compiled kernels
(:mod:`emp_core.ds.ipm_kernels`) each problem's set-up, solve and conversion back to A_k
run compiled (:func:`emp_core.ds.lmi_ipm.solve_compiled`: the same formulas, equal to the
numpy path up to rounding) and only the input checks and that final eigenvalue check run in
numpy: the checks are the same on both paths. A problem of float64 C-contiguous arrays
first goes through all of that in three compiled calls
(:func:`emp_core.ds.lmi_ipm.solve_compiled_in_one`: the same checks and functions, the same
values); anything it does not accept (a refused input, a boundary repair, a failed solve)
takes the checked path, which raises its error or repairs.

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

from . import ipm_kernels
from .linalg import lmi_max_eigenvalues
from .lmi_ipm import (
    LmiProblem,
    repair,
    solve_compiled,
    solve_compiled_in_one,
    solve_ipm,
    solve_ipm_batch,
)

__all__ = [
    "DEFAULT_EPS",
    "DEFAULT_MAX_NORM",
    "fit_lpv_matrices",
    "fit_lpv_matrices_batch",
    "fit_lpv_matrices_batch_with_lmi",
    "fit_lpv_matrices_cvxpy",
    "rate_prior_samples",
    "rate_prior_samples_impl",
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
    # the compiled one-pass test first: 0 = all accepted; a finding, or None (no kernels, or
    # arrays it does not take), -> the numpy tests, which raise with their messages
    if ipm_kernels.lmi_input_flags_kernel(X, V, G, Pm) != 0:
        for nm, a in (("x_rel", X), ("xdot", V), ("gamma", G), ("P", Pm)):
            if not _all_finite(a):
                raise InvalidInputError(f"Expected finite {nm}")
        if G.min() < 0.0:  # (finite: the same test as (G < 0).any())
            raise InvalidInputError("Expected non-negative gamma")
        PmT = Pm.T
        if not (Pm == PmT).all():  # (exactly symmetric: nothing to test or symmetrise)
            asym = np.abs(Pm - PmT)
            tol = 1e-12 * max(1.0, float(np.abs(Pm).max())) + 1e-9 * np.abs(PmT)
            if not (asym <= tol).all():
                raise InvalidInputError("Expected a symmetric P")
    Pm = 0.5 * (Pm + Pm.T)
    # LAPACK syevd (np.linalg.eigh's driver) called directly: numpy's wrapper costs ~3x the
    # decomposition of a 3x3 matrix
    lam, U, info = lapack.dsyevd(Pm, compute_v=1, lower=1)
    if info != 0:
        raise InvalidInputError("Eigendecomposition of P failed")
    if lam[0] <= 0.0:
        raise InvalidInputError(f"Expected a positive definite P, smallest eigenvalue {lam[0]:.3g}")
    return X, V, G, Pm, (lam, U)


def _all_finite(a: NDArray[np.float64]) -> bool:
    """``np.isfinite(a).all()``: a finite sum has no inf or nan terms (one reduction); only
    a sum that is not finite (a non-finite entry, or an overflow) needs the entry test."""
    return math.isfinite(float(a.sum())) or bool(np.isfinite(a).all())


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


# --------------------------------------------------------------------------- metrics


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
    if ipm_kernels.use_kernel(None):
        kw = {"x_rel": x_rel, "xdot": xdot, "gamma": gamma, "P": P, "eps": eps,
              "max_norm": max_norm, "A0": A0, "rate": rate}  # fmt: skip
        return _fit_compiled([kw], t)[0][0]
    pb, phi0, Pm = _prepare(x_rel, xdot, gamma, P, eps, max_norm, A0, rate)
    phi, _, _ = solve_ipm(pb, t, phi0)
    return _finish(pb, phi, Pm)[0]


def fit_lpv_matrices_batch(
    problems: Sequence[Mapping[str, Any]], *, tol: float = DEFAULT_TOL
) -> list[NDArray[np.float64]]:
    """Several independent :func:`fit_lpv_matrices` problems solved together.

    The same results as one :func:`fit_lpv_matrices` call per problem (to the last bit),
    faster: problems with the same (K, d) are iterated in lockstep, so the per-call
    overhead of the interior point's many small array operations is paid once per group.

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
    return fit_lpv_matrices_batch_with_lmi(problems, tol=tol)[0]


def fit_lpv_matrices_batch_with_lmi(
    problems: Sequence[Mapping[str, Any]], *, tol: float = DEFAULT_TOL
) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]]]:
    """:func:`fit_lpv_matrices_batch`, also returning the LMI eigenvalues of its final check.

    Returns ``(A, lmi)``: per problem the A_k (K, d, d) and the (K,) max eigenvalues of
    ``A_k^T P + P A_k`` computed from exactly the returned A_k (for ``P = I`` those of
    ``A_k + A_k^T``, bit for bit), so that a caller building a DS from them need not
    recompute them (:meth:`emp_core.ds.quaternion_ds.QuaternionDs._trusted`).
    """
    t = _check_tol(tol)
    for i, kw in enumerate(problems):
        unknown = set(kw) - _BATCH_KEYS
        missing = {"x_rel", "xdot", "gamma", "P"} - set(kw)
        if unknown or missing:
            raise InvalidInputError(
                f"Problem {i}: unknown arguments {sorted(unknown)}, missing {sorted(missing)}"
            )
    if ipm_kernels.use_kernel(None):
        return _fit_compiled(problems, t)
    prepared = []
    for kw in problems:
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
        sols = solve_ipm_batch(pbs, t, [prepared[i][1] for i in idx])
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
    A0m = _check_warm_start(A0, K, d)
    pb = LmiProblem(X, V, G, Pm, e, b, eig, r)
    phi0 = None if A0m is None else pb.from_A(A0m)
    return pb, phi0, Pm


def _finish(
    pb: LmiProblem, phi: NDArray[np.float64], Pm: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Interior-point solution -> (verified A_k (K, d, d), their (K,) LMI eigenvalues)."""
    A = pb.to_A(repair(pb, phi))
    return A, _verify(A, Pm, pb.eps, pb.beta, pb, pb.rate)


def _finish_batch(
    pbs: list[LmiProblem], phis: list[NDArray[np.float64]], Pms: list[NDArray[np.float64]]
) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]]]:
    """:func:`_finish` of problems of the same (K, d), the same results (bit for bit) with
    one eigenvalue call for all of their boundary tests and one for all of their LMIs."""
    if len(pbs) == 1:
        A, lm = _finish(pbs[0], phis[0], Pms[0])
        return [A], [lm]
    K, d = pbs[0].K, pbs[0].d
    R = len(pbs)
    B = np.stack(phis).reshape(R * K, d, d)
    # repair's test (rounding left a component on or outside the boundary: rare)
    C_up = np.stack([pb.C_up for pb in pbs])
    Sy = 0.5 * (B + B.transpose(0, 2, 1))
    lmin = np.linalg.eigvalsh((C_up[:, None] - Sy.reshape(R, K, d, d)).reshape(R * K, d, d))
    fro = np.sqrt((B.reshape(R * K, -1) ** 2).sum(axis=1))
    beta = np.repeat([pb.beta for pb in pbs], K)
    bad = ((lmin[:, 0] <= 0.0) | (fro >= beta)).reshape(R, K).any(axis=1).tolist()
    Bs = [repair(pb, phi) if b else phi for pb, phi, b in zip(pbs, phis, bad, strict=True)]
    T = np.stack([pb.T for pb in pbs])[:, None]
    Ti = np.stack([pb.Ti for pb in pbs])[:, None]
    A = Ti @ np.stack(Bs).reshape(R, K, d, d) @ T  # (R, K, d, d)
    Bm = (T @ A @ Ti).reshape(R, K, -1)
    nrm = np.sqrt((Bm * Bm).sum(axis=2))
    lmi = _verify_stacked(A, Pms, [(pb.eps, pb.beta, pb.rate) for pb in pbs], nrm)
    return list(A), lmi


def _verify_stacked(
    A: NDArray[np.float64],
    Pms: list[NDArray[np.float64]],
    bounds: list[tuple[float, float, float]],
    nrm: NDArray[np.float64],
) -> list[NDArray[np.float64]]:
    """:func:`_verify`'s tests of R problems of the same (K, d) at once (the first failing
    one raises): ``A`` (R, K, d, d), ``Pms`` their P, ``bounds`` their (eps, beta, rate),
    ``nrm`` (R, K) the norms ``||T A_k T^-1||_F`` recomputed from A. Returns the (K,) max
    eigenvalues of ``A_k^T P + P A_k`` per problem (one eigenvalue call for all)."""
    R = A.shape[0]
    P = np.stack(Pms)[:, None]
    Q = A.transpose(0, 1, 3, 2) @ P + P @ A
    Qs = 0.5 * (Q + Q.transpose(0, 1, 3, 2))
    rates = np.array([b[2] for b in bounds])
    if (rates > 0.0).any():
        # the LMIs with their rates (-eps I - 2 rate P), in the same eigenvalue call
        Qr = Qs + (2.0 * rates)[:, None, None, None] * P
        ev = np.linalg.eigvalsh(np.concatenate([Qs, Qr]))[..., -1]
        lmi, lmi_r = ev[:R], ev[R:]
    else:
        lmi = lmi_r = np.linalg.eigvalsh(Qs)[..., -1]  # (R, K)
    for r, (e, b, _) in enumerate(bounds):
        _check_verified(lmi_r[r], nrm[r], e, b)
    return list(lmi)


def _fit_compiled(
    problems: Sequence[Mapping[str, Any]], tol: float
) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]]]:
    """:func:`fit_lpv_matrices_batch_with_lmi` by the compiled kernels
    (:func:`emp_core.ds.lmi_ipm.solve_compiled`: set-up, solve, repair, and the final
    checks' norms and LMIs with their rates recomputed from the returned A_k), verified by
    :func:`_check_compiled`; the returned LMI eigenvalues (of ``P A_k + A_k^T P``) by the
    compiled Jacobi kernel (:func:`emp_core.ds.ipm_kernels.lmi_top_eigs_kernel`: equal to
    numpy's ``eigvalsh`` up to rounding, ~1e-15 of their magnitude)."""
    out: list[NDArray[np.float64]] = []
    lmis: list[NDArray[np.float64]] = []
    for kw in problems:
        fast = _fit_one_compiled(kw, tol)
        if fast is not None:
            out.append(fast[0])
            lmis.append(fast[1])
            continue
        X, V, G, Pm, eig = _check_inputs(kw["x_rel"], kw["xdot"], kw["gamma"], kw["P"])
        K, d = G.shape[1], X.shape[1]
        e, b, r = _check_bounds(
            kw.get("eps", DEFAULT_EPS), kw.get("max_norm", DEFAULT_MAX_NORM),
            float(eig[0][0]), d, kw.get("rate", 0.0),
        )  # fmt: skip
        A0m = _check_warm_start(kw.get("A0"), K, d)
        A, nrm, ok, _ = solve_compiled(X, V, G, Pm, eig, e, b, r, A0m, tol, _lmi_bound(e))
        _check_compiled(A, nrm, ok, Pm, e, b, r)
        out.append(A)
        lmis.append(ipm_kernels.lmi_top_eigs_kernel(A, Pm))
    return out, lmis


def _fit_one_compiled(
    kw: Mapping[str, Any], tol: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """One problem of :func:`_fit_compiled` in three compiled calls
    (:func:`emp_core.ds.lmi_ipm.solve_compiled_in_one`: this module's checks, the set-up,
    solve and finish of :func:`emp_core.ds.lmi_ipm.solve_compiled`, the norm test and the
    LMI eigenvalues; the same functions, the same values) -> ``(A, lmi)``; None when an
    argument is not as the kernel takes it (not a float64 C-contiguous writeable array of
    consistent shape, a warm start that is not a finite float64 (K, d, d) array, a bound that
    is not a number) or a test did not pass:
    the caller then runs the checked path, which raises its error (or repairs a boundary
    point) as without this shortcut."""
    X, V, G, P = kw["x_rel"], kw["xdot"], kw["gamma"], kw["P"]
    for a in (X, V, G, P):
        if not (type(a) is np.ndarray and a.dtype == _F8 and a.ndim == 2):
            return None
        fl = a.flags
        if not (fl.c_contiguous and fl.writeable):
            return None
    N, d = X.shape
    if d not in (2, 3) or N < 1 or V.shape != X.shape or G.shape[0] != N or G.shape[1] < 1:
        return None
    if P.shape != (d, d):
        return None
    A0 = kw.get("A0")
    if A0 is not None:  # a warm start as _check_warm_start accepts it
        K = G.shape[1]
        if not (type(A0) is np.ndarray and A0.dtype == _F8 and A0.shape == (K, d, d)):
            return None
        if not _all_finite(A0):
            return None
    try:
        e = float(kw.get("eps", DEFAULT_EPS))
        b = float(kw.get("max_norm", DEFAULT_MAX_NORM))
        r = float(kw.get("rate", 0.0))
    except (TypeError, ValueError):
        return None
    return solve_compiled_in_one(X, V, G, P, e, b, r, tol, _lmi_bound(e), A0)


_F8 = np.dtype(np.float64)


def _check_compiled(
    A: NDArray[np.float64],
    nrm: NDArray[np.float64],
    lmi_ok: bool,
    P: NDArray[np.float64],
    eps: float,
    beta: float,
    rate: float,
) -> None:
    """:func:`_verify`'s tests on the results of :func:`emp_core.ds.lmi_ipm.solve_compiled`:
    the norms (K,) and the rate LMIs recomputed from A by the kernel (``lmi_ok``: every
    ``-(A_k^T P + P A_k + 2 rate P) - eps (1 - 1e-9) I`` positive definite, the eigenvalue
    test of :func:`_check_verified` as a factorisation). A failing LMI raises with its
    eigenvalue (computed in numpy, as :func:`_verify` would)."""
    if not lmi_ok:
        lmi_r = lmi_max_eigenvalues(A, P, rate)
        _check_verified(lmi_r, nrm, eps, beta)
        k = int(np.argmax(lmi_r))  # (the eigenvalue test passed on the boundary)
        raise OptimizationError(
            f"A_{k} fails its LMI: max eig(A^T P + P A) = {lmi_r[k]:.6g}, not < -{eps:.6g}"
        )
    _check_norms(nrm, beta)


def _lmi_bound(eps: float) -> float:
    """The bound of the final LMI check: ``lambda_max <= -eps (1 - _LMI_RTOL)``."""
    return eps * (1.0 - _LMI_RTOL)


#: Relative slack of the final LMI check on the margin eps (the solver works with eps
#: inflated by 1e-8, so rounding never reaches it).
_LMI_RTOL = 1e-9


def _check_warm_start(A0: Any, K: int, d: int) -> NDArray[np.float64] | None:
    if A0 is None:
        return None
    A0m = np.asarray(A0, dtype=float)
    if A0m.shape != (K, d, d) or not np.all(np.isfinite(A0m)):
        raise InvalidInputError(f"Expected finite A0 with shape ({K}, {d}, {d}), got {A0m.shape}")
    return A0m


def _verify(
    A: NDArray[np.float64],
    P: NDArray[np.float64],
    eps: float,
    beta: float,
    pb: LmiProblem | None = None,
    rate: float = 0.0,
) -> NDArray[np.float64]:
    """LMI (with ``rate``: of ``A_k^T P + P A_k + 2 rate P``) and norm bound of A (K, d, d),
    recomputed from A (the norms with the problem's ``T`` when given: the factor of the
    same eigendecomposition of P); returns the (K,) max eigenvalues of ``A_k^T P + P A_k``."""
    lmi = lmi_max_eigenvalues(A, P)
    lmi_r = lmi if rate == 0.0 else lmi_max_eigenvalues(A, P, rate)
    if pb is None:
        nrm = lpv_norms(A, P)
    else:
        Bm = (pb.T @ A @ pb.Ti).reshape(A.shape[0], -1)
        nrm = np.sqrt((Bm * Bm).sum(axis=1))
    _check_verified(lmi_r, nrm, eps, beta)
    return lmi


def _check_verified(
    lmi: NDArray[np.float64], nrm: NDArray[np.float64], eps: float, beta: float
) -> None:
    """Raise OptimizationError unless the (K,) LMI eigenvalues and norms satisfy the bounds."""
    if not (lmi <= -_lmi_bound(eps)).all():
        k = int(np.argmax(lmi))
        raise OptimizationError(
            f"A_{k} fails its LMI: max eig(A^T P + P A) = {lmi[k]:.6g} > -{eps:.6g}"
        )
    _check_norms(nrm, beta)


def _check_norms(nrm: NDArray[np.float64], beta: float) -> None:
    """Raise OptimizationError unless the (K,) norms ``||T A_k T^-1||_F`` are within beta."""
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
    return rate_prior_samples_impl(G0, float(rate), float(scale), dim)


def rate_prior_samples_impl(
    gamma: NDArray[np.float64], rate: float, scale: float, dim: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Unchecked :func:`rate_prior_samples` (gamma finite (N, K), rate > 0, scale >= 0)."""
    K = gamma.shape[1]
    nk = gamma.sum(axis=0)
    if scale > 0.0 and nk.min() > 0.0:  # every component (posteriors are > 0)
        X = ((scale * np.sqrt(nk))[:, None, None] * _eye(dim)[None]).reshape(-1, dim)
        return X, -rate * X, _one_hot_rows(K, dim).copy()
    ks = np.flatnonzero(nk > 0.0) if scale > 0.0 else np.empty(0, dtype=int)
    a = scale * np.sqrt(nk[ks])
    X = (a[:, None, None] * np.eye(dim)[None]).reshape(-1, dim)
    G = np.zeros((dim * ks.size, K))
    G[np.arange(dim * ks.size), np.repeat(ks, dim)] = 1.0
    return X, -rate * X, G


@lru_cache(maxsize=8)
def _eye(d: int) -> NDArray[np.float64]:
    """Read-only identity (d, d)."""
    out = np.eye(d)
    out.setflags(write=False)
    return out


@lru_cache(maxsize=32)
def _one_hot_rows(K: int, dim: int) -> NDArray[np.float64]:
    """Read-only (dim K, K) one-hot scheduling rows of the rate prior: ``dim`` rows per k."""
    out = np.repeat(np.eye(K), dim, axis=0)
    out.setflags(write=False)
    return out

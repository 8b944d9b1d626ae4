"""Compiled evaluations of a Gaussian mixture and an LPV-DS on many points (optional: numba).

Two computations of every elastic update run on hundreds of points: the scheduling weights
of the re-learning (the posteriors of both moved mixtures on their moved samples) and the
certificate's sampled Lyapunov derivatives (:func:`emp_core.ds.certificate.certify`: 400
points per DS). Written with numpy they cost ~25 array calls each, most of the time in the
calls' overhead; here each is one compiled loop over the points:

- :func:`posteriors` -- ``gamma_nk = pi_k N(x_n | mu_k, Sigma_k) / sum_j (...)`` (N, K), the
  responsibilities of :meth:`emp_core.ds.mixture.GaussianMixture.posterior` from the
  mixture's own tables (``L_k^-1``, the log normalisers), with the same floor on the log
  ratios (``exp(-_LOG_FLOOR)``) and the same row normalisation.
- :func:`sampled_vdot_max` -- the certificate's sample points (around the Gaussians, within
  3 sigma, and a quarter around the attractor; the orientation chart's points pulled inside
  the radius ``clip``) from the certificate's draws, the DS at each
  (``f(x) = sum_k gamma_k(x) A_k (x - x*)``) and ``max_n 2 e_n^T P f(x_n) / |e_n|^2`` over
  the points with ``|e_n|^2 > 1e-12``.

Equal to the numpy formulas up to rounding (sums in another order; the differences
``x - mu_k`` are formed before the whitening). numba as in
:mod:`emp_core.ds.ipm_kernels`: compiled eagerly at import for explicit signatures, cached
on disk, off with ``EMP_NUMBA=0`` or inside :func:`emp_core.ds.ipm_kernels.numpy_only`;
:func:`use_kernels` says whether the callers (:mod:`emp_core.ds.certificate`,
:mod:`emp_core.adapt.elastic`) take the compiled path, and a numba that cannot compile them
leaves the numpy code in use with a warning.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import ipm_kernels
from .kernel_blocks import JIT_OPTIONS, NUMBA, sym_max_eig
from .kernel_support import compile_or_fall_back
from .kernel_support import contiguous as _c
from .mixture import GaussianMixture

__all__ = [
    "AVAILABLE",
    "LOG_FLOOR",
    "certificate_eigenvalues",
    "posteriors",
    "sampled_vdot_max",
    "use_kernels",
]


def _weights3(x0, x1, x2, means, Linv, log_norm, floor, w):
    """The responsibilities (K,) of the 3-D point (x0, x1, x2) into ``w``: ``means`` (K, 3),
    ``Linv`` (K, 3, 3) the (lower triangular) inverse Cholesky factors, ``log_norm`` (K,)
    ``log pi_k - log det(L_k) - 3/2 log(2 pi)``, ``floor`` the lower bound of the log
    ratios to the largest."""
    K = means.shape[0]
    m = -math.inf
    for k in range(K):
        z0 = x0 - means[k, 0]
        z1 = x1 - means[k, 1]
        z2 = x2 - means[k, 2]
        t0 = Linv[k, 0, 0] * z0
        t1 = Linv[k, 1, 0] * z0 + Linv[k, 1, 1] * z1
        t2 = Linv[k, 2, 0] * z0 + Linv[k, 2, 1] * z1 + Linv[k, 2, 2] * z2
        lj = log_norm[k] - 0.5 * (t0 * t0 + t1 * t1 + t2 * t2)
        w[k] = lj
        if lj > m:
            m = lj
    tot = 0.0
    for k in range(K):
        v = w[k] - m
        # exp(max(v, -floor)); at the floor its value without calling exp (the costly
        # part: a point is far from most Gaussians)
        v = math.exp(v) if v > -floor else math.exp(-floor)
        w[k] = v
        tot += v
    for k in range(K):
        w[k] /= tot


if NUMBA is not None:
    _weights3 = NUMBA.njit(**JIT_OPTIONS)(_weights3)


def _posteriors(X, Linv, mu, log_norm, floor, out):
    """Responsibilities of the 3-D points ``X`` (N, 3) into ``out`` (N, K) (the tables as
    in :func:`_weights3`)."""
    for i in range(X.shape[0]):
        _weights3(X[i, 0], X[i, 1], X[i, 2], mu, Linv, log_norm, floor, out[i])


def _sampled_vdot_max(means, chol, Linv, log_norm, A, P, center, ks, zs, g, clip, floor):
    """Max over the certificate's sample points of ``2 e^T P f / |e|^2`` (see the module
    docstring) of a 3-D DS: ``means`` (K, 3), ``chol`` / ``Linv`` (K, 3, 3) the Cholesky
    factors and their inverses, ``log_norm`` (K,), ``A`` (K, 3, 3), ``P`` (3, 3),
    ``center`` (3,) the attractor (``e = x - center``), the draws ``ks`` (n,), ``zs``
    (n, 3), ``g`` (n // 4, 3), ``clip`` > 0 the chart radius the points are pulled into
    (0: none). -inf when no point is off the attractor, nan when any ratio is nan."""
    n = zs.shape[0]
    K = means.shape[0]
    n4 = g.shape[0]
    # scale of the points around the attractor: the largest per-axis peak-to-peak of the
    # means and the centre (+ 1 mm)
    scale = 0.0
    for a in range(3):
        lo = center[a]
        hi = center[a]
        for k in range(K):
            v = means[k, a]
            if v > hi:
                hi = v
            if v < lo:
                lo = v
        if hi - lo > scale:
            scale = hi - lo
    scale += 1e-3
    x = np.empty(3)
    gam = np.empty(K)
    M = np.empty(9)
    best = -math.inf
    for i in range(n):
        if i < n4:
            for a in range(3):
                x[a] = center[a] + scale * g[i, a]
        else:
            k = ks[i]
            for a in range(3):
                s = means[k, a]
                for b in range(a + 1):  # L is lower triangular
                    s += chol[k, a, b] * zs[i, b]
                x[a] = s
        if clip > 0.0:
            nz = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
            if nz > clip:
                f = clip / max(nz, 1e-12)
                for a in range(3):
                    x[a] *= f
        _weights3(x[0], x[1], x[2], means, Linv, log_norm, floor, gam)
        e0 = x[0] - center[0]
        e1 = x[1] - center[1]
        e2 = x[2] - center[2]
        ee = e0 * e0 + e1 * e1 + e2 * e2
        # f = (sum_k gamma_k A_k) e, then 2 e^T P f
        for j in range(9):
            M[j] = 0.0
        for k in range(K):
            gk = gam[k]
            for a in range(3):
                for b in range(3):
                    M[3 * a + b] += gk * A[k, a, b]
        f0 = M[0] * e0 + M[1] * e1 + M[2] * e2
        f1 = M[3] * e0 + M[4] * e1 + M[5] * e2
        f2 = M[6] * e0 + M[7] * e1 + M[8] * e2
        p0 = e0 * P[0, 0] + e1 * P[1, 0] + e2 * P[2, 0]
        p1 = e0 * P[0, 1] + e1 * P[1, 1] + e2 * P[2, 1]
        p2 = e0 * P[0, 2] + e1 * P[1, 2] + e2 * P[2, 2]
        if ee > 1e-12:
            r = 2.0 * (p0 * f0 + p1 * f1 + p2 * f2) / ee
            if r != r:
                return math.nan
            if r > best:
                best = r
    return best


def _certificate_eigs(A, P, Ao, Pq, pos_lmi, top, pmin):
    """The eigenvalue tests of :func:`emp_core.ds.certificate.certify` (items 1 and 3 of its
    docstring) on 3-D parts: ``pos_lmi`` (K,) the largest eigenvalue of ``P A_k + (P A_k)^T``
    per position matrix ``A`` (K, 3, 3); ``top`` (K + Ko,) the largest eigenvalue of
    ``sym(T A_k T^-1)`` (``P = T^T T``, ``T = diag(sqrt(lam)) U^T``) of the position, then
    the orientation matrices ``Ao`` (Ko, 3, 3) with ``Pq``; ``pmin`` (2,) the smallest
    eigenvalues of ``P`` and ``Pq`` (a part whose P is not positive definite gets
    ``top`` = nan). The eigendecompositions of P and Pq by LAPACK's ``syevd`` as numpy calls
    it; the largest eigenvalues of the 3 x 3 LMI and rate matrices by Jacobi rotations
    (:func:`emp_core.ds.kernel_blocks.sym_max_eig`: accurate to ~1e-15 of the matrix's
    magnitude like syevd; numba's eigvalsh costs ~2 us per 3 x 3 call in copies and
    workspace queries)."""
    K = A.shape[0]
    M = np.empty((3, 3))
    Wj = np.empty((3, 3))
    for k in range(K):
        for a in range(3):
            for b in range(3):
                M[a, b] = P[a, 0] * A[k, 0, b] + P[a, 1] * A[k, 1, b] + P[a, 2] * A[k, 2, b]
        for a in range(3):
            for b in range(a, 3):
                v = M[a, b] + M[b, a]
                M[a, b] = v
                M[b, a] = v
        pos_lmi[k] = sym_max_eig(M, Wj)
    T = np.empty((3, 3))
    Ti = np.empty((3, 3))
    W = np.empty((3, 3))
    o = 0
    for part in range(2):
        Pp = P if part == 0 else Pq
        Ap = A if part == 0 else Ao
        lam, U = np.linalg.eigh(np.ascontiguousarray(Pp))
        pmin[part] = lam[0]
        ok = lam[0] > 0.0
        for a in range(3):
            sa = math.sqrt(lam[a]) if ok else 1.0
            for b in range(3):
                T[a, b] = sa * U[b, a]
                Ti[b, a] = U[b, a] / sa
        for k in range(Ap.shape[0]):
            for a in range(3):
                for b in range(3):
                    W[a, b] = T[a, 0] * Ap[k, 0, b] + T[a, 1] * Ap[k, 1, b] + T[a, 2] * Ap[k, 2, b]
            for a in range(3):
                for b in range(3):
                    M[a, b] = W[a, 0] * Ti[0, b] + W[a, 1] * Ti[1, b] + W[a, 2] * Ti[2, b]
            for a in range(3):
                for b in range(a, 3):
                    v = 0.5 * (M[a, b] + M[b, a])
                    M[a, b] = v
                    M[b, a] = v
            top[o + k] = sym_max_eig(M, Wj) if ok else math.nan
        o += Ap.shape[0]


def _compile() -> tuple[Callable[..., Any], ...] | None:
    """The kernels compiled for their signatures (at import; from numba's cache after the
    first time), or None without numba."""
    if NUMBA is None:
        return None
    t = NUMBA.types
    f8, i8 = t.float64, t.int64

    def ro(dim: int, dtype: Any = f8) -> Any:
        # read-only C arrays: the mixtures' and DS's tables are read-only; writeable arrays
        # convert to these types too (no copies)
        return t.Array(dtype, dim, "C", readonly=True)

    post_sig = t.none(ro(2), ro(3), ro(2), ro(1), f8, f8[:, ::1])
    vdot_sig = f8(ro(2), ro(3), ro(3), ro(1), ro(3), ro(2), ro(1), ro(1, i8), ro(2), ro(2), f8, f8)
    v = f8[::1]
    eig_sig = t.none(ro(3), ro(2), ro(3), ro(2), v, v, v)
    return (
        NUMBA.njit(post_sig, **JIT_OPTIONS)(_posteriors),
        NUMBA.njit(vdot_sig, **JIT_OPTIONS)(_sampled_vdot_max),
        NUMBA.njit(eig_sig, **JIT_OPTIONS)(_certificate_eigs),
    )


def _compile_or_fall_back() -> tuple[Callable[..., Any], ...] | None:
    """:func:`_compile`, or None (the numpy code) with a warning when this numba cannot
    compile the kernels."""
    # (a lambda: _compile is looked up when called, so a test can replace it)
    return compile_or_fall_back(
        lambda: _compile(), "the compiled mixture kernels", "the numpy code is used"
    )


_KERNELS = _compile_or_fall_back()
#: True when the compiled kernels are in use (numba importable and not disabled).
AVAILABLE = _KERNELS is not None


def use_kernels() -> bool:
    """Whether the callers take the compiled path: :data:`AVAILABLE` and not inside
    :func:`emp_core.ds.ipm_kernels.numpy_only` (the same switch as the solvers')."""
    return AVAILABLE and ipm_kernels.use_kernel(None)



def posteriors(mixture: GaussianMixture, X: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N, K) responsibilities of the finite points ``X`` (N, 3) under the 3-D ``mixture``
    (unchecked: the hot path; requires :data:`AVAILABLE`). Rows sum to 1; equal to
    ``mixture._posterior_unchecked(X)`` up to rounding."""
    if _KERNELS is None or mixture.means.shape[1] != 3:
        raise RuntimeError(_MISSING)
    out = np.empty((X.shape[0], mixture.means.shape[0]))
    _KERNELS[0](
        _c(X), _c(mixture._chol_inv), _c(mixture.means),  # type: ignore[attr-defined]
        _c(mixture._log_norm), LOG_FLOOR, out,  # type: ignore[attr-defined]
    )  # fmt: skip
    return out


def sampled_vdot_max(
    mixture: GaussianMixture,
    A: NDArray[np.float64],
    P: NDArray[np.float64],
    center: NDArray[np.float64],
    draws: tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]],
    clip: float,
) -> float:
    """The certificate's ``max Vdot / |e|^2`` [1/s] of the DS ``f(x) = sum_k gamma_k(x) A_k
    (x - center)`` (``A`` (K, d, d), ``P`` (d, d), ``center`` (d,)) over the points of the
    draws ``(ks (n,), z (n, d), g (n // 4, d))`` of the certificate around ``mixture``'s
    Gaussians (``clip`` > 0: points pulled inside that radius, the orientation chart's
    domain; 0: none). Requires :data:`AVAILABLE`; -inf when no point is off the attractor,
    nan when a ratio is not a number."""
    if _KERNELS is None or mixture.means.shape[1] != 3:
        raise RuntimeError(_MISSING)
    ks, z, g = draws
    return float(
        _KERNELS[1](
            _c(mixture.means), _c(mixture._chol),  # type: ignore[attr-defined]
            _c(mixture._chol_inv), _c(mixture._log_norm),  # type: ignore[attr-defined]
            _c(A), _c(P), _c(center),
            _c(ks, np.int64), _c(z), _c(g), float(clip), LOG_FLOOR,
        )  # fmt: skip
    )


def certificate_eigenvalues(
    A: NDArray[np.float64],
    P: NDArray[np.float64],
    A_ori: NDArray[np.float64],
    P_ori: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The certificate's eigenvalues of a 3-D position part (``A`` (K, 3, 3), ``P`` (3, 3))
    and an orientation part (``A_ori`` (Ko, 3, 3), ``P_ori`` (3, 3)), requires
    :data:`AVAILABLE`: ``(position LMIs (K,): max eig(A_k^T P + P A_k), rate tops (K + Ko,):
    max eig(sym(T A_k T^-1)) (nan for a part whose P is not positive definite), min eig of
    P and P_ori (2,))``."""
    if _KERNELS is None:
        raise RuntimeError(_MISSING)
    K, Ko = A.shape[0], A_ori.shape[0]
    pos_lmi, top, pmin = np.empty(K), np.empty(K + Ko), np.empty(2)
    _KERNELS[2](_c(A), _c(P), _c(A_ori), _c(P_ori), pos_lmi, top, pmin)
    return pos_lmi, top, pmin


#: Floor of the log ratios of the posteriors, as in GaussianMixture (exp(-300) ~ 1e-130:
#: below it exp() returns subnormal numbers; tests check the two agree).
LOG_FLOOR = 300.0
_MISSING = "the compiled mixture kernels are not available (numba missing or EMP_NUMBA=0; 3-D only)"

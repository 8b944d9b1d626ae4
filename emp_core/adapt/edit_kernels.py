"""Compiled point moves of the elastic edit (optional: numba).

:func:`blend_segment_maps` is :func:`emp_core.adapt.laplacian.blend_segment_maps` (linear
blend skinning of the demonstration samples with the segment maps, twice per elastic update:
positions and chart orientations) as one compiled loop over the points instead of ~8 numpy
calls on (N, K, 3) intermediates: ``x_n -> sum_k w_nk (p'_k - S_k p_k) + sum_k w_nk S_k x_n``,
the two sums formed as in the numpy version (equal up to rounding). Compiled eagerly at
import, cached on disk, off with ``EMP_NUMBA=0`` or inside
:func:`emp_core.ds.ipm_kernels.numpy_only` (:func:`use_kernels`); a numba that cannot compile
it leaves the numpy version in use, with a warning.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from emp_core.ds import ipm_kernels
from emp_core.ds.kernel_blocks import JIT_OPTIONS, NUMBA
from emp_core.ds.kernel_support import compile_or_fall_back
from emp_core.ds.kernel_support import contiguous as _c
from emp_core.exceptions import InvalidInputError

__all__ = [
    "AVAILABLE",
    "blend_segment_maps",
    "edit_pair",
    "joint_distances",
    "move_gaussians",
    "time_derivative",
    "use_kernels",
]


def _blend(X, W, P0, P1, S, out):
    """``out`` (N, 3) = the points ``X`` (N, 3) moved by the ``W`` (N, K)-blended maps
    ``x -> p'_k + S_k (x - p_k)`` (``P0``, ``P1`` (>= K, 3) old and new chain nodes,
    ``S`` (K, 3, 3))."""
    N = X.shape[0]
    K = S.shape[0]
    offs = np.empty((K, 3))
    for k in range(K):
        for a in range(3):
            offs[k, a] = P1[k, a] - (
                S[k, a, 0] * P0[k, 0] + S[k, a, 1] * P0[k, 1] + S[k, a, 2] * P0[k, 2]
            )
    for n in range(N):
        x0 = X[n, 0]
        x1 = X[n, 1]
        x2 = X[n, 2]
        for a in range(3):
            so = 0.0
            sy = 0.0
            for k in range(K):
                w = W[n, k]
                so += w * offs[k, a]
                sy += w * (S[k, a, 0] * x0 + S[k, a, 1] * x1 + S[k, a, 2] * x2)
            out[n, a] = so + sy


def _solve_chain(M, free, fixed, Lfix, L, anchors, target, Y):
    """One chain's Laplacian solve of :meth:`emp_core.adapt.laplacian.ChainEditor._solve`
    into ``Y`` (n, 3): the fixed nodes at ``anchors``, the free ones ``M (target - L_f
    anchors)``. Returns ``|L Y - target|_F``."""
    n = Y.shape[0]
    nf = fixed.shape[0]
    for j in range(nf):
        for a in range(3):
            Y[fixed[j], a] = anchors[j, a]
    if free.shape[0]:
        rhs = np.empty((n, 3))
        for i in range(n):
            for a in range(3):
                s = 0.0
                for j in range(nf):
                    s += Lfix[i, j] * anchors[j, a]
                rhs[i, a] = target[i, a] - s
        for r in range(free.shape[0]):
            for a in range(3):
                s = 0.0
                for i in range(n):
                    s += M[r, i] * rhs[i, a]
                Y[free[r], a] = s
    res = 0.0
    for i in range(n):
        for a in range(3):
            s = 0.0
            for j in range(n):
                s += L[i, j] * Y[j, a]
            r = s - target[i, a]
            res += r * r
    return math.sqrt(res)


if NUMBA is not None:
    _solve_chain = NUMBA.njit(**JIT_OPTIONS)(_solve_chain)


def _edit_pair(
    R0, U, angle, params, delta, Ma, free_a, fixed_a, Lfix_a, La, anch_a, Mb, free_b,
    fixed_b, Lfix_b, Lb, anch_b, old_len, old_short, old_u, old_uu, min_seg, R_out, Ya, Yb,
    S_out, resid,
):  # fmt: skip
    """The edit of two chains of :meth:`emp_core.adapt.laplacian.ChainPair.edit` (see
    there): ``R_out`` (m, 3, 3) the interpolated rotations ``R0 (I + sin(angle s) U + (1 -
    cos(angle s)) U^2)`` at the parameters ``params`` (m,) (the nodes of both chains, then
    their segments), ``Ya``, ``Yb`` the edited nodes, ``S_out`` (Ka + Kb, 3, 3) the segment
    maps and ``resid`` (2,) ``|L Y - target|_F`` of each chain."""
    m = params.shape[0]
    U2 = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            U2[a, b] = U[a, 0] * U[0, b] + U[a, 1] * U[1, b] + U[a, 2] * U[2, b]
    Rr = np.empty((3, 3))
    for p in range(m):
        th = angle * params[p]
        sn = math.sin(th)
        cs = 1.0 - math.cos(th)
        for a in range(3):
            for b in range(3):
                Rr[a, b] = ((1.0 if a == b else 0.0) + sn * U[a, b]) + cs * U2[a, b]
        for a in range(3):
            for b in range(3):
                R_out[p, a, b] = R0[a, 0] * Rr[0, b] + R0[a, 1] * Rr[1, b] + R0[a, 2] * Rr[2, b]
    na = Ya.shape[0]
    nb = Yb.shape[0]
    nn = na + nb
    target = np.empty((nn, 3))
    for i in range(nn):
        for a in range(3):
            target[i, a] = (
                R_out[i, a, 0] * delta[i, 0] + R_out[i, a, 1] * delta[i, 1]
                + R_out[i, a, 2] * delta[i, 2]
            )  # fmt: skip
    resid[0] = _solve_chain(Ma, free_a, fixed_a, Lfix_a, La, anch_a, target[:na], Ya)
    resid[1] = _solve_chain(Mb, free_b, fixed_b, Lfix_b, Lb, anch_b, target[na:], Yb)
    ka = na - 1
    d = np.empty(3)
    un = np.empty(3)
    Fu = np.empty(3)
    v = np.empty(3)
    R = np.empty((3, 3))
    Rb = np.empty((3, 3))
    for j in range(S_out.shape[0]):
        if j < ka:
            for a in range(3):
                d[a] = Ya[j + 1, a] - Ya[j, a]
        else:
            for a in range(3):
                d[a] = Yb[j - ka + 1, a] - Yb[j - ka, a]
        l_new = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        short = old_short[j] or l_new < min_seg
        l_old = 1.0 if short else old_len[j]
        ln = 1.0 if short else l_new
        F = R_out[nn + j]
        for a in range(3):
            un[a] = d[a] / ln
            Fu[a] = F[a, 0] * old_u[j, 0] + F[a, 1] * old_u[j, 1] + F[a, 2] * old_u[j, 2]
        if short:
            for a in range(3):
                Fu[a] = 1.0 if a == 0 else 0.0
                un[a] = Fu[a]
        # rotation_between(Fu, un): c I + [v]x + v v^T / (1 + c), v = Fu x un
        v[0] = Fu[1] * un[2] - Fu[2] * un[1]
        v[1] = Fu[2] * un[0] - Fu[0] * un[2]
        v[2] = Fu[0] * un[1] - Fu[1] * un[0]
        c = Fu[0] * un[0] + Fu[1] * un[1] + Fu[2] * un[2]
        if c < -1.0 + 1e-9:
            # antiparallel: a half turn about an axis orthogonal to Fu (its cross product
            # with the coordinate axis least aligned with it)
            im = 0
            for a in range(1, 3):
                if abs(Fu[a]) < abs(Fu[im]):
                    im = a
            e0 = 1.0 if im == 0 else 0.0
            e1 = 1.0 if im == 1 else 0.0
            e2 = 1.0 if im == 2 else 0.0
            n0 = Fu[1] * e2 - Fu[2] * e1
            n1 = Fu[2] * e0 - Fu[0] * e2
            n2 = Fu[0] * e1 - Fu[1] * e0
            nrm = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
            n0 /= nrm
            n1 /= nrm
            n2 /= nrm
            nv = (n0, n1, n2)
            for a in range(3):
                for b in range(3):
                    R[a, b] = 2.0 * nv[a] * nv[b] - (1.0 if a == b else 0.0)
        else:
            den = 1.0 + c
            R[0, 0] = 0.0
            R[0, 1] = -v[2]
            R[0, 2] = v[1]
            R[1, 0] = v[2]
            R[1, 1] = 0.0
            R[1, 2] = -v[0]
            R[2, 0] = -v[1]
            R[2, 1] = v[0]
            R[2, 2] = 0.0
            for a in range(3):
                va = v[a] / den
                for b in range(3):
                    R[a, b] += va * v[b]
                R[a, a] += c
        for a in range(3):
            for b in range(3):
                Rb[a, b] = R[a, 0] * F[0, b] + R[a, 1] * F[1, b] + R[a, 2] * F[2, b]
        sm1 = (1.0 if short else l_new / l_old) - 1.0
        for a in range(3):
            for b in range(3):
                S_out[j, a, b] = (
                    Rb[a, 0] * ((1.0 if b == 0 else 0.0) + sm1 * old_uu[j, 0, b])
                    + Rb[a, 1] * ((1.0 if b == 1 else 0.0) + sm1 * old_uu[j, 1, b])
                    + Rb[a, 2] * ((1.0 if b == 2 else 0.0) + sm1 * old_uu[j, 2, b])
                )


def _move_gaussians(pri, mu, cov, P0, P1, S, pri_o, mu_o, cov_o, chol, log_norm, Li, Lit, c):
    """:func:`emp_core.adapt.laplacian.transform_mixture_impl`'s moved 3-D Gaussians and the
    tables of their mixture (those of :meth:`emp_core.ds.mixture.GaussianMixture._tables`):
    ``mu'_k = p'_k + S_k (mu_k - p_k)``, ``Sigma'_k = sym(S_k Sigma_k S_k^T)``, the priors
    renormalised, the Cholesky factors, the log normalisers, the inverse factors (and their
    transposes) and ``c_k = L_k^-1 mu'_k``, written into the outputs. Returns 0, or 1 for
    non-finite means, 2 for non-finite covariances, 3 for a covariance that is not positive
    definite."""
    K = mu.shape[0]
    tot = 0.0
    for k in range(K):
        tot += pri[k]
    W = np.empty((3, 3))
    for k in range(K):
        pri_o[k] = pri[k] / tot
        for a in range(3):
            mu_o[k, a] = P1[k, a] + (
                S[k, a, 0] * (mu[k, 0] - P0[k, 0]) + S[k, a, 1] * (mu[k, 1] - P0[k, 1])
                + S[k, a, 2] * (mu[k, 2] - P0[k, 2])
            )  # fmt: skip
        for a in range(3):
            for b in range(3):
                W[a, b] = S[k, a, 0] * cov[k, 0, b] + S[k, a, 1] * cov[k, 1, b] + S[k, a, 2] * cov[k, 2, b]
        for a in range(3):
            for b in range(3):
                cov_o[k, a, b] = W[a, 0] * S[k, b, 0] + W[a, 1] * S[k, b, 1] + W[a, 2] * S[k, b, 2]
        for a in range(3):
            for b in range(a + 1, 3):
                v = 0.5 * (cov_o[k, a, b] + cov_o[k, b, a])
                cov_o[k, a, b] = v
                cov_o[k, b, a] = v
    for k in range(K):
        for a in range(3):
            if not math.isfinite(mu_o[k, a]):
                return 1
    for k in range(K):
        for a in range(3):
            for b in range(3):
                if not math.isfinite(cov_o[k, a, b]):
                    return 2
    for k in range(K):
        # Cholesky factor (lower), its inverse and the log normaliser
        for a in range(3):
            for b in range(3):
                chol[k, a, b] = 0.0
                Li[k, a, b] = 0.0
        logdet = 0.0
        for j in range(3):
            s = cov_o[k, j, j]
            for e in range(j):
                s -= chol[k, j, e] * chol[k, j, e]
            if not s > 0.0:
                return 3
            ljj = math.sqrt(s)
            chol[k, j, j] = ljj
            logdet += math.log(ljj)
            for i in range(j + 1, 3):
                s = cov_o[k, i, j]
                for e in range(j):
                    s -= chol[k, i, e] * chol[k, j, e]
                chol[k, i, j] = s / ljj
        log_norm[k] = math.log(pri_o[k]) - logdet - 1.5 * math.log(2.0 * math.pi)
        for j in range(3):
            Li[k, j, j] = 1.0 / chol[k, j, j]
            for i in range(j + 1, 3):
                s = 0.0
                for e in range(j, i):
                    s += chol[k, i, e] * Li[k, e, j]
                Li[k, i, j] = -s / chol[k, i, i]
        for a in range(3):
            s = 0.0
            for b in range(3):
                Lit[k, b, a] = Li[k, a, b]
                s += Li[k, a, b] * mu_o[k, b]
            c[k, a] = s
    return 0


def _joint_distances(P_old, P_new, att_old, x_t, R_e, Z_old, Z_new, out):
    """The joint diagnostics of an elastic update (``AdaptationReport``) into ``out``
    (3, K-1): per inner chain node (joint) i = 1 .. K-1, ``|p'_i - p_i|`` [m], ``|p'_i -
    rigid_i|`` [m] with ``rigid_i = R_e (p_i - x*) + x_t`` (the chain moved rigidly with the
    target) and the rotation angle [rad] between the orientation joints ``Z_new[i]`` and
    ``R_e Z_old[i]`` (chart coordinates at the target: ``q = (sin|z| z/|z|, cos|z|) * q_t``,
    so the angle is ``2 acos |<e_1, e_2>|`` of the two chart exponentials)."""
    nj = P_old.shape[0] - 2
    zr = np.empty(3)
    for j in range(nj):
        i = j + 1
        s1 = 0.0
        s2 = 0.0
        for a in range(3):
            r = x_t[a]
            for b in range(3):
                r += R_e[a, b] * (P_old[i, b] - att_old[b])
            d1 = P_new[i, a] - P_old[i, a]
            d2 = P_new[i, a] - r
            s1 += d1 * d1
            s2 += d2 * d2
        out[0, j] = math.sqrt(s1)
        out[1, j] = math.sqrt(s2)
        for a in range(3):
            zr[a] = R_e[a, 0] * Z_old[i, 0] + R_e[a, 1] * Z_old[i, 1] + R_e[a, 2] * Z_old[i, 2]
        n1 = math.sqrt(zr[0] * zr[0] + zr[1] * zr[1] + zr[2] * zr[2])
        n2 = math.sqrt(Z_new[i, 0] ** 2 + Z_new[i, 1] ** 2 + Z_new[i, 2] ** 2)
        f1 = math.sin(n1) / n1 if n1 > 0.0 else 1.0
        f2 = math.sin(n2) / n2 if n2 > 0.0 else 1.0
        dot = math.cos(n1) * math.cos(n2) + f1 * f2 * (
            zr[0] * Z_new[i, 0] + zr[1] * Z_new[i, 1] + zr[2] * Z_new[i, 2]
        )
        out[2, j] = 2.0 * math.acos(min(abs(dot), 1.0))


def _time_derivative(F, a, b, c, dx0, dxn, uniform, out):
    """``np.gradient(F, t, axis=0)`` (edge order 1) of ``F`` (N, d) into ``out``: the
    formulas of :class:`emp_core.adapt.samples.TimeDerivative` element by element, in its
    order (no fused multiply-adds: the same results). ``a``, ``b``, ``c`` (N - 2,) the
    interior coefficients, ``dx0``, ``dxn`` the first and last time steps [s]; ``uniform``:
    every step is ``dx0`` (central differences ``(F[i+1] - F[i-1]) / (2 dx0)``)."""
    N, d = F.shape
    if uniform:
        h2 = 2.0 * dx0
        for i in range(1, N - 1):
            for j in range(d):
                out[i, j] = (F[i + 1, j] - F[i - 1, j]) / h2
    else:
        for i in range(1, N - 1):
            ai = a[i - 1]
            bi = b[i - 1]
            ci = c[i - 1]
            for j in range(d):
                out[i, j] = (ai * F[i - 1, j] + bi * F[i, j]) + ci * F[i + 1, j]
    for j in range(d):
        out[0, j] = (F[1, j] - F[0, j]) / dx0
        out[N - 1, j] = (F[N - 1, j] - F[N - 2, j]) / dxn


def _compile() -> tuple[Callable[..., Any], ...] | None:
    """The kernels compiled for their signatures (at import; from numba's cache after the first
    time), or None without numba."""
    if NUMBA is None:
        return None
    t = NUMBA.types

    def ro(dim: int) -> Any:
        # read-only C arrays (the editors' and the samples' arrays are read-only); writeable
        # arrays convert to these types too (no copies)
        return t.Array(t.float64, dim, "C", readonly=True)

    f8, i8 = t.float64, t.int64
    w2, w3 = f8[:, ::1], f8[:, :, ::1]
    ri = t.Array(i8, 1, "C", readonly=True)
    rb = t.Array(t.boolean, 1, "C", readonly=True)
    blend_sig = t.none(ro(2), ro(2), ro(2), ro(2), ro(3), w2)
    edit_sig = t.none(
        ro(2), ro(2), f8, ro(1), ro(2),
        ro(2), ri, ri, ro(2), ro(2), ro(2),
        ro(2), ri, ri, ro(2), ro(2), ro(2),
        ro(1), rb, ro(2), ro(3), f8, w3, w2, w2, w3, f8[::1],
    )  # fmt: skip
    move_sig = i8(ro(1), ro(2), ro(3), ro(2), ro(2), ro(3), f8[::1], w2, w3, w3, f8[::1], w3, w3, w2)
    return (
        NUMBA.njit(blend_sig, **JIT_OPTIONS)(_blend),
        NUMBA.njit(edit_sig, **JIT_OPTIONS)(_edit_pair),
        NUMBA.njit(move_sig, **JIT_OPTIONS)(_move_gaussians),
        NUMBA.njit(
            t.none(ro(2), ro(2), ro(1), ro(1), ro(2), ro(2), ro(2), w2), **JIT_OPTIONS
        )(_joint_distances),
        NUMBA.njit(
            t.none(ro(2), ro(1), ro(1), ro(1), f8, f8, t.boolean, w2), **JIT_OPTIONS
        )(_time_derivative),
    )


def _compile_or_fall_back() -> tuple[Callable[..., Any], ...] | None:
    """:func:`_compile`, or None (the numpy version) with a warning when this numba cannot
    compile the kernel."""
    # (a lambda: _compile is looked up when called, so a test can replace it)
    return compile_or_fall_back(
        lambda: _compile(), "the compiled edit kernels", "the numpy version is used"
    )


_KERNELS = _compile_or_fall_back()
#: True when the compiled kernels are in use (numba importable and not disabled).
AVAILABLE = _KERNELS is not None


def use_kernels() -> bool:
    """Whether the callers take the compiled path: :data:`AVAILABLE` and not inside
    :func:`emp_core.ds.ipm_kernels.numpy_only` (the same switch as the solvers')."""
    return AVAILABLE and ipm_kernels.use_kernel(None)



def blend_segment_maps(
    X: NDArray[np.float64],
    weights: NDArray[np.float64],
    old_nodes: NDArray[np.float64],
    new_nodes: NDArray[np.float64],
    S: NDArray[np.float64],
) -> NDArray[np.float64]:
    """:func:`emp_core.adapt.laplacian.blend_segment_maps` of float arrays (unchecked, the
    hot path; requires :data:`AVAILABLE`): points ``X`` (N, 3), ``weights`` (N, K), chain
    nodes ``old_nodes``, ``new_nodes`` (K+1, 3) [m or chart units], ``S`` (K, 3, 3).
    Returns the moved points (N, 3), a new array."""
    if _KERNELS is None:
        raise RuntimeError(_MISSING)
    out = np.empty((X.shape[0], 3))
    _KERNELS[0](_c(X), _c(weights), _c(old_nodes), _c(new_nodes), _c(S), out)
    return out


def edit_pair(
    R0: NDArray[np.float64],
    U: NDArray[np.float64],
    angle: float,
    params: NDArray[np.float64],
    delta: NDArray[np.float64],
    chain_a: tuple[NDArray[Any], ...],
    chain_b: tuple[NDArray[Any], ...],
    old_chain: tuple[NDArray[Any], ...],
    min_segment: float,
    n_nodes: tuple[int, int],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
           tuple[float, float]]:  # fmt: skip
    """The compiled edit of two chains (requires :data:`AVAILABLE`; the wrapper is
    :meth:`emp_core.adapt.laplacian.ChainPair.edit`, which passes its editors' tables):
    ``R0`` (3, 3) the start rotation of the interpolation, ``U`` (3, 3) the cross-product
    matrix of its unit axis, ``angle`` [rad], ``params`` (m,) its parameters (the nodes of
    both chains, then their segments), ``delta`` (na + nb, 3) both chains' differential
    coordinates; per chain ``(M, free, fixed, L_fixed, L, anchors)``; the old segments
    ``(length, short, u, uu)``. Returns ``(R_interp (m, 3, 3), Y_a (na, 3), Y_b (nb, 3),
    S (na + nb - 2, 3, 3), (|L_a Y_a - t_a|, |L_b Y_b - t_b|))``."""
    if _KERNELS is None:
        raise RuntimeError(_MISSING)
    na, nb = n_nodes
    R_out = np.empty((params.shape[0], 3, 3))
    Ya = np.empty((na, 3))
    Yb = np.empty((nb, 3))
    S = np.empty((na + nb - 2, 3, 3))
    resid = np.empty(2)
    _KERNELS[1](
        R0, U, float(angle), params, delta, *chain_a, *chain_b, *old_chain, float(min_segment),
        R_out, Ya, Yb, S, resid,
    )  # fmt: skip
    return R_out, Ya, Yb, S, (float(resid[0]), float(resid[1]))


def move_gaussians(
    priors: NDArray[np.float64],
    means: NDArray[np.float64],
    covariances: NDArray[np.float64],
    old_nodes: NDArray[np.float64],
    new_nodes: NDArray[np.float64],
    S: NDArray[np.float64],
) -> tuple[NDArray[np.float64], ...]:
    """The moved Gaussians of a 3-D mixture (``priors`` (K,), ``means`` (K, 3),
    ``covariances`` (K, 3, 3)) by the segment maps ``S`` (K, 3, 3) of the chain ``old_nodes``
    -> ``new_nodes`` (K+1, 3), and their mixture's tables (requires :data:`AVAILABLE`):
    ``(priors, means, covariances, chol, log_norm, chol_inv, chol_inv_t, c (K d,))`` as
    :meth:`emp_core.ds.mixture.GaussianMixture._tables` computes them (equal up to
    rounding). Raises InvalidInputError as ``GaussianMixture._trusted`` does."""
    if _KERNELS is None:
        raise RuntimeError(_MISSING)
    K = means.shape[0]
    out = (
        np.empty(K), np.empty((K, 3)), np.empty((K, 3, 3)), np.empty((K, 3, 3)), np.empty(K),
        np.empty((K, 3, 3)), np.empty((K, 3, 3)), np.empty((K, 3)),
    )  # fmt: skip
    status = _KERNELS[2](
        _c(priors), _c(means), _c(covariances), _c(old_nodes), _c(new_nodes), _c(S), *out
    )
    if status:
        raise InvalidInputError(_MOVE_ERRORS[status])
    return out[:7] + (out[7].ravel(),)



def time_derivative(
    F: NDArray[np.float64],
    a: NDArray[np.float64],
    b: NDArray[np.float64],
    c: NDArray[np.float64],
    dx0: float,
    dxn: float,
    uniform: bool,
) -> NDArray[np.float64]:
    """The compiled :class:`emp_core.adapt.samples.TimeDerivative` (requires
    :data:`AVAILABLE`): ``F`` (N, d) samples at N >= 2 times, ``a``, ``b``, ``c`` (N - 2,)
    its interior coefficients, ``dx0``, ``dxn`` [s] its first and last steps, ``uniform``
    (central differences with step ``dx0``). Returns the (N, d) derivative, a new array
    (the same values as the numpy formulas)."""
    if _KERNELS is None:
        raise RuntimeError(_MISSING)
    out = np.empty((F.shape[0], F.shape[1]))
    _KERNELS[4](_c(F), a, b, c, float(dx0), float(dxn), bool(uniform), out)
    return out

def joint_distances(
    old_nodes: NDArray[np.float64],
    new_nodes: NDArray[np.float64],
    attractor: NDArray[np.float64],
    target: NDArray[np.float64],
    R_end: NDArray[np.float64],
    old_chart_nodes: NDArray[np.float64],
    new_chart_nodes: NDArray[np.float64],
) -> NDArray[np.float64]:
    """(3, K-1) joint diagnostics of an elastic update (requires :data:`AVAILABLE`): the
    position chain's nodes before / after ``old_nodes``, ``new_nodes`` (K+1, 3) [m], the
    nominal ``attractor`` and the new ``target`` (3,) [m], the end rotation ``R_end``
    (3, 3), the orientation chain's chart nodes before (at the nominal attractor) and after
    (at the target) (K+1, 3) [rad]. Rows: joint displacement [m], elastic displacement
    (from the chain moved rigidly with the target) [m], orientation joint displacement
    (from the rigidly moved joint) [rad]; see ``AdaptationReport``."""
    if _KERNELS is None:
        raise RuntimeError(_MISSING)
    out = np.empty((3, old_nodes.shape[0] - 2))
    _KERNELS[3](
        _c(old_nodes), _c(new_nodes), _c(attractor), _c(target), _c(R_end),
        _c(old_chart_nodes), _c(new_chart_nodes), out,
    )  # fmt: skip
    return out


_MOVE_ERRORS = {
    1: "Expected finite mixture means",
    2: "Expected finite mixture covariances",
    3: "Expected positive definite covariances",
}
_MISSING = "the compiled edit kernels are not available (numba missing or EMP_NUMBA=0)"

"""The LMI problem's compiled set-up, checks and finish (the bodies; optional: numba).

The parts of :func:`emp_core.ds.lmi_ipm.solve_compiled` around its interior point, written
out on scalars: :func:`lmi_input_flags` (the input test of :func:`emp_core.ds.lmi._check_inputs`
in one pass), :func:`lmi_setup` (the Hessian, linear term, LMI bound and start of
:class:`~emp_core.ds.lmi_ipm.LmiProblem`, its Gram matrix by :func:`gram_blocks`),
:func:`lmi_finish` (the solution back in A-coordinates with its norm and boundary tests)
and :func:`lmi_top_eigs` (the LMI eigenvalues returned with the fit).
:mod:`emp_core.ds.ipm_kernels` compiles them for explicit signatures, alone and chained in
its one-call solve; the d x d helpers are in :mod:`emp_core.ds.kernel_blocks`. Plain Python
here (:func:`gram_blocks` compiled lazily by :func:`~emp_core.ds.kernel_blocks.jit_sums`);
without numba they are not called (the numpy code runs).
"""

from __future__ import annotations

import math

import numpy as np

from .kernel_blocks import jit_sums, positive_definite, strictly_feasible, sym_max_eig

__all__ = [
    "LMI_FAILS",
    "NEEDS_REPAIR",
    "gram_blocks",
    "lmi_finish",
    "lmi_input_flags",
    "lmi_setup",
    "lmi_top_eigs",
]


def lmi_input_flags(X, V, G, P):
    """Bit flags of what :func:`emp_core.ds.lmi._check_inputs` refuses, in one pass over the
    arrays (``X``, ``V`` (N, d), ``G`` (N, K), ``P`` (d, d)): 1, 2, 4, 8 a non-finite entry
    in X, V, G, P; 16 a negative weight; 32 P not exactly symmetric. 0: all accepted (the
    caller runs its numpy checks, with their messages, only otherwise)."""
    flags = 0
    for i in range(X.shape[0]):
        for j in range(X.shape[1]):
            if not math.isfinite(X[i, j]):
                flags |= 1
            if not math.isfinite(V[i, j]):
                flags |= 2
    for i in range(G.shape[0]):
        for j in range(G.shape[1]):
            g = G[i, j]
            if not math.isfinite(g):
                flags |= 4
            elif g < 0.0:
                flags |= 16
    for i in range(P.shape[0]):
        for j in range(P.shape[1]):
            if not math.isfinite(P[i, j]):
                flags |= 8
            if P[i, j] != P[j, i]:
                flags |= 32
    return flags


@jit_sums
def gram_blocks(GT, XT, VT, lo, hi, M, C):
    """The Gram matrix ``M = Zeta^T Zeta`` (Kd, Kd) and ``C = Zeta^T (T V)`` (Kd, d) of the
    LMI problem's data, ``Zeta[i, (k, l)] = gamma_ik (T x_i)_l``, from ``GT`` (K, N) the
    weights, ``XT``, ``VT`` (d, N) the transformed positions and velocities and the
    supports ``lo``, ``hi`` (K,) of the weights (``GT[k, i] = 0`` outside ``lo[k] <= i <
    hi[k]``), d in {2, 3}.

    Block by block: ``M_kk'[c, c'] = sum_i (gamma_ik gamma_ik') (x_ic x_ic')`` is
    symmetric in (c, c') (d (d + 1) / 2 sums, over the samples where both weights are
    nonzero: the products outside are exact zeros), ``C_k[l, b] = sum_i gamma_ik (x_il
    v_ib)``; the sums in one pass over the samples per block (rows contiguous)."""
    K, N = GT.shape
    d = XT.shape[0]
    # the products x_c x_c' (c <= c') and x_l v_b of every sample, rows contiguous
    npr = d * (d + 1) // 2
    Q = np.empty((npr, N))
    R = np.empty((d * d, N))
    e = 0
    for c in range(d):
        for c2 in range(c, d):
            for i in range(N):
                Q[e, i] = XT[c, i] * XT[c2, i]
            e += 1
        for b in range(d):
            for i in range(N):
                R[c * d + b, i] = XT[c, i] * VT[b, i]
    for k in range(K):
        for k2 in range(k, K):
            i0 = max(lo[k], lo[k2])
            i1 = min(hi[k], hi[k2])
            m = max(i1 - i0, 0)
            # (views from i0: loop indices from 0 let the compiler vectorise the sums)
            ga = GT[k, i0:]
            gb = GT[k2, i0:]
            if d == 3:
                q0 = Q[0, i0:]
                q1 = Q[1, i0:]
                q2 = Q[2, i0:]
                q3 = Q[3, i0:]
                q4 = Q[4, i0:]
                q5 = Q[5, i0:]
                s0 = 0.0
                s1 = 0.0
                s2 = 0.0
                s3 = 0.0
                s4 = 0.0
                s5 = 0.0
                for i in range(m):
                    g = ga[i] * gb[i]
                    s0 += g * q0[i]
                    s1 += g * q1[i]
                    s2 += g * q2[i]
                    s3 += g * q3[i]
                    s4 += g * q4[i]
                    s5 += g * q5[i]
                a, b = 3 * k, 3 * k2
                M[a, b] = s0
                M[a, b + 1] = s1
                M[a, b + 2] = s2
                M[a + 1, b] = s1
                M[a + 1, b + 1] = s3
                M[a + 1, b + 2] = s4
                M[a + 2, b] = s2
                M[a + 2, b + 1] = s4
                M[a + 2, b + 2] = s5
            else:
                q0 = Q[0, i0:]
                q1 = Q[1, i0:]
                q2 = Q[2, i0:]
                s0 = 0.0
                s1 = 0.0
                s2 = 0.0
                for i in range(m):
                    g = ga[i] * gb[i]
                    s0 += g * q0[i]
                    s1 += g * q1[i]
                    s2 += g * q2[i]
                a, b = 2 * k, 2 * k2
                M[a, b] = s0
                M[a, b + 1] = s1
                M[a + 1, b] = s1
                M[a + 1, b + 1] = s2
            for c in range(d):
                for c2 in range(d):
                    M[d * k2 + c2, d * k + c] = M[d * k + c, d * k2 + c2]
        i0 = lo[k]
        m = hi[k] - i0
        ga = GT[k, i0:]
        for j in range(d * d):
            rj = R[j, i0:]
            s = 0.0
            for i in range(m):
                s += ga[i] * rj[i]
            C[d * k + j // d, j % d] = s


def lmi_setup(X, V, G, T, Ti, lam, eps, beta, rate, A0, warm, consts, H, q, Cup, phi):
    """The problem data of :class:`emp_core.ds.lmi_ipm.LmiProblem` and the start of
    :func:`emp_core.ds.lmi_ipm._start`, written into ``H`` (n, n), ``q`` (n,), ``Cup``
    (d, d) and ``phi`` (n,) (n = K d^2): the same formulas (products summed in another
    order). ``X``, ``V`` (N, d), ``G`` (N, K), ``T``, ``Ti`` (d, d) with ``T^T T = P``,
    ``lam`` (d,) the eigenvalues of P, ``A0`` (K, d, d) the warm start (used when
    ``warm``), ``consts`` = (eps inflation, tiny Hessian entry, tiny gamma) of
    :mod:`emp_core.ds.lmi_ipm`. Returns (qmax = 1 + max |q|, tau of the centre -tau I).
    Compiled by :mod:`emp_core.ds.ipm_kernels` (explicit signature)."""
    eps_inflate, tiny, tiny_gamma = consts[0], consts[1], consts[2]
    N, d = X.shape
    K = G.shape[1]
    d2 = d * d
    Kd = K * d
    gmax = 0.0
    for i in range(N):
        for k in range(K):
            gmax = max(gmax, G[i, k])
    thr = tiny_gamma * gmax
    # T x_i, T v_i and the weights (below the tiny threshold: 0) transposed (rows
    # contiguous), and each weight's support (first and one past the last nonzero sample)
    XT = np.empty((d, N))
    VT = np.empty((d, N))
    GT = np.empty((K, N))
    lo = np.zeros(K, dtype=np.int64)
    hi = np.zeros(K, dtype=np.int64)
    fs = 0.0
    for i in range(N):
        for a in range(d):
            s = 0.0
            u = 0.0
            for b in range(d):
                s += X[i, b] * T[a, b]
                u += V[i, b] * T[a, b]
            XT[a, i] = s
            VT[a, i] = u
            fs += V[i, a] * V[i, a]
    for k in range(K):
        first = N
        last = -1
        for i in range(N):
            gk = G[i, k]
            if gk < thr:
                gk = 0.0
            elif gk != 0.0:
                if first == N:
                    first = i
                last = i
            GT[k, i] = gk
        if last >= 0:
            lo[k] = first
            hi[k] = last + 1
    M = np.empty((Kd, Kd))
    C = np.empty((Kd, d))  # C[(k, l), b]
    gram_blocks(GT, XT, VT, lo, hi, M, C)
    amax = 0.0
    for i in range(Kd):
        for j in range(Kd):
            amax = max(amax, abs(M[i, j]))
    for i in range(Kd):
        for j in range(Kd):
            if abs(M[i, j]) < tiny * amax:
                M[i, j] = 0.0
    if fs <= 0.0:
        fs = 1.0
    H[:, :] = 0.0
    qabs = 0.0
    for k in range(K):
        for b in range(d):
            w = 2.0 / (lam[b] * fs)
            for c in range(d):
                r = k * d2 + b * d + c
                for k2 in range(K):
                    for c2 in range(d):
                        H[r, k2 * d2 + b * d + c2] = w * M[k * d + c, k2 * d + c2]
                q[r] = -(C[k * d + c, b] * w)
                qabs = max(qabs, abs(q[r]))
    n = K * d2
    for i in range(n):
        if abs(q[i]) < tiny * qabs:
            q[i] = 0.0
    e_int = eps * (1.0 + eps_inflate)
    r_int = rate * (1.0 + eps_inflate)
    for a in range(d):
        for b in range(d):
            Cup[a, b] = 0.0
        Cup[a, a] = -((0.5 * e_int) / lam[a] + r_int)
    e_b = 0.5 * e_int / lam[0] + r_int
    tau = math.sqrt(e_b * beta / math.sqrt(d))
    for k in range(K):
        for j in range(d2):
            phi[k * d2 + j] = -tau if j % (d + 1) == 0 else 0.0
    if warm:
        # from_A: B_k = T A0_k Ti, blended 0.9 / 0.1 with the centre when strictly feasible
        blend = np.empty(n)
        W = np.empty((d, d))
        for k in range(K):
            for a in range(d):
                for b in range(d):
                    s = 0.0
                    for j in range(d):
                        s += T[a, j] * A0[k, j, b]
                    W[a, b] = s
            for a in range(d):
                for b in range(d):
                    s = 0.0
                    for j in range(d):
                        s += W[a, j] * Ti[j, b]
                    o = k * d2 + a * d + b
                    blend[o] = 0.9 * s + 0.1 * phi[o]
        if strictly_feasible(Cup, beta, blend, K, d):
            phi[:] = blend
    return 1.0 + qabs, tau


def lmi_top_eigs(A, P, out):
    """``out[k]`` = the largest eigenvalue of ``P A_k + A_k^T P`` for ``A`` (K, d, d), ``P``
    (d, d) symmetric (formed as :func:`emp_core.ds.lmi._fit_compiled`'s numpy code forms
    it: ``PA + (PA)^T``), by :func:`sym_max_eig`. Compiled by :mod:`emp_core.ds.ipm_kernels`."""
    K, d = A.shape[0], A.shape[1]
    PA = np.empty((d, d))
    M = np.empty((d, d))
    W = np.empty((d, d))
    for k in range(K):
        for a in range(d):
            for b in range(d):
                s = 0.0
                for j in range(d):
                    s += P[a, j] * A[k, j, b]
                PA[a, b] = s
        for a in range(d):
            for b in range(d):
                M[a, b] = PA[a, b] + PA[b, a]
        out[k] = sym_max_eig(M, W)


#: :func:`lmi_finish` flag: a B_k on or outside the boundary (repair it)
NEEDS_REPAIR = 1
#: :func:`lmi_finish` flag: an A_k fails ``A_k^T P + P A_k + shift P <= -bound I``
LMI_FAILS = 2


def lmi_finish(phi, Cup, beta, T, Ti, P, shift, bound, K, d, A, nrm):
    """The solution ``phi`` (n,) in A-coordinates: ``A_k = Ti B_k T`` into ``A`` (K, d, d),
    ``||T A_k Ti||_F`` recomputed from A into ``nrm`` (K,), and two tests, returned as the
    flags :data:`NEEDS_REPAIR` (a B_k on or outside the boundary:
    ``lambda_min(Cup - sym B_k) <= 0`` or ``|B_k|_F >= beta``, :func:`emp_core.ds.lmi_ipm.repair`'s
    test) and :data:`LMI_FAILS` (recomputed from A: ``-(A_k^T P + P A_k + shift P) - bound I``
    not positive definite, i.e. ``lambda_max(A_k^T P + P A_k + shift P) <= -bound`` fails;
    ``shift = 2 rate``). Compiled by :mod:`emp_core.ds.ipm_kernels`."""
    d2 = d * d
    flags = 0
    Sy = np.empty((d, d))
    W = np.empty((d, d))
    for k in range(K):
        o = k * d2
        fro = 0.0
        for j in range(d2):
            fro += phi[o + j] * phi[o + j]
        for a in range(d):
            for b in range(d):
                Sy[a, b] = Cup[a, b] - 0.5 * (phi[o + a * d + b] + phi[o + b * d + a])
        if not (positive_definite(Sy, W) and math.sqrt(fro) < beta):
            flags |= NEEDS_REPAIR
        for a in range(d):
            for b in range(d):
                s = 0.0
                for j in range(d):
                    s += Ti[a, j] * phi[o + j * d + b]
                W[a, b] = s
        for a in range(d):
            for b in range(d):
                s = 0.0
                for j in range(d):
                    s += W[a, j] * T[j, b]
                A[k, a, b] = s
        for a in range(d):
            for b in range(d):
                s = 0.0
                for j in range(d):
                    s += T[a, j] * A[k, j, b]
                W[a, b] = s
        s2 = 0.0
        for a in range(d):
            for b in range(d):
                s = 0.0
                for j in range(d):
                    s += W[a, j] * Ti[j, b]
                s2 += s * s
        nrm[k] = math.sqrt(s2)
        # the LMI with its rate: W = P A_k, Sy = -(W + W^T + shift P) - bound I
        for a in range(d):
            for b in range(d):
                s = 0.0
                for j in range(d):
                    s += P[a, j] * A[k, j, b]
                W[a, b] = s
        for a in range(d):
            for b in range(d):
                Sy[a, b] = -(W[a, b] + W[b, a] + shift * P[a, b])
            Sy[a, a] -= bound
        if not positive_definite(Sy, W):
            flags |= LMI_FAILS
    return flags

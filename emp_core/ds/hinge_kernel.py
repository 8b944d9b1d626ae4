"""The body of the P-QLF hinge interior point's compiled kernel.

:func:`hinge_ipm` is :func:`emp_core.ds.lyapunov_ipm.solve_hinge`'s method (the same steps,
written out on scalars for d in {2, 3}); :mod:`emp_core.ds.ipm_kernels` compiles it for an
explicit signature (``hinge_ipm_kernel``), with the d x d helpers of
:mod:`emp_core.ds.kernel_blocks`. Plain Python here: without numba it is not called (the
numpy solver runs).
"""

from __future__ import annotations

import math

import numpy as np

from .kernel_blocks import hinge_step_eig, lu_solve_small, spd_inverse, sym_min_eig

__all__ = ["CONVERGED", "NOT_CONVERGED", "hinge_ipm"]

#: Status codes of :func:`hinge_ipm` (re-exported by :mod:`emp_core.ds.ipm_kernels`, whose
#: LMI kernel uses them too).
CONVERGED = 0
NOT_CONVERGED = 1


def hinge_ipm(G, c, E, eps, tol, max_iter, P_out):
    """The interior point of :func:`emp_core.ds.lyapunov_ipm.solve_hinge` (see there; the
    same steps): ``G`` (N, m), ``c`` (N,), ``E`` (m, d, d) the trace-free basis. Writes P
    (d, d) into ``P_out``; returns (status, objective at P, iterations, duality gap)."""
    N, m = G.shape
    d = E.shape[1]
    p = np.zeros(m)
    x = np.empty(2 * N)  # [u; t]
    w = np.full(2 * N, 0.5)  # [y; z]
    for i in range(N):
        t0 = max(c[i], 0.0) + 1.0
        x[i] = t0 - c[i]
        x[N + i] = t0
    dx = np.empty(2 * N)
    dw = np.empty(2 * N)
    xw = np.empty(2 * N)
    R = np.empty(2 * N)
    rw = np.empty(2 * N)
    Wv = np.empty(N)
    qv = np.empty(N)
    dyv = np.empty(N)
    rhs = np.empty(m)
    dp = np.empty(m)
    H = np.empty((m, m))
    S = np.empty((d, d))
    Z = np.empty((d, d))
    Si = np.empty((d, d))
    Zi = np.empty((d, d))
    dS = np.empty((d, d))
    dZ = np.empty((d, d))
    Zt = np.empty((d, d))
    T1 = np.empty((d, d))
    T2 = np.empty((d, d))
    Wk = np.empty((d, d))
    EZ = np.empty((m, d, d))
    ES = np.empty((m, d, d))
    # dual start: Z = zeta I + E(G^T y)
    for a in range(d):
        for b in range(d):
            Z[a, b] = 0.0
            S[a, b] = 0.0
    for j in range(m):
        gy = 0.0
        for i in range(N):
            gy += G[i, j] * w[i]
        for a in range(d):
            for b in range(d):
                Z[a, b] += gy * E[j, a, b]
    zeta = max(1.0, 1.0 - sym_min_eig(Z))
    for a in range(d):
        Z[a, a] += zeta
        S[a, a] = 1.0 / d - eps
    nu = 2.0 * N + d
    obj = 0.0
    for i in range(N):
        obj += x[N + i]
    p_ok = p.copy()
    S_ok = S.copy()
    gap_ok = math.inf
    obj_ok = obj
    n_iter = 0
    for it in range(max_iter):
        n_iter = it
        gap = 0.0
        for i in range(2 * N):
            xw[i] = x[i] * w[i]
            gap += xw[i]
        for a in range(d):
            for b in range(d):
                gap += Z[a, b] * S[a, b]
        obj = 0.0
        for i in range(N):
            obj += x[N + i]
        if not (math.isfinite(gap) and sym_min_eig(S) > 0.0):
            break
        p_ok[:] = p
        S_ok[:, :] = S
        gap_ok = gap
        obj_ok = obj
        if gap <= tol * (1.0 + abs(obj)):
            break
        mu = gap / nu
        if d == 2:
            spd_inverse(S, Si)
        else:
            try:
                Si[:, :] = np.linalg.inv(S)
            except Exception:  # noqa: BLE001 (numba: np.linalg.LinAlgError)
                break
        spd_inverse(Z, Zi)
        for i in range(2 * N):
            R[i] = x[i] / w[i]
        for i in range(N):
            Wv[i] = 1.0 / (R[i] + R[N + i])
        # H = G^T diag(W) G + Hs, Hs_jk = tr(E_j Z E_k Si)
        for j in range(m):
            for a in range(d):
                for b in range(d):
                    s1 = 0.0
                    s2 = 0.0
                    for e in range(d):
                        s1 += E[j, a, e] * Z[e, b]
                        s2 += E[j, a, e] * Si[e, b]
                    EZ[j, a, b] = s1
                    ES[j, a, b] = s2
        for j in range(m):
            for k in range(m):
                s = 0.0
                for i in range(N):
                    s += G[i, j] * Wv[i] * G[i, k]
                h = 0.0
                for a in range(d):
                    for b in range(d):
                        h += EZ[j, a, b] * ES[k, b, a]
                H[j, k] = s + h
        for i in range(2 * N):
            rw[i] = -x[i]
        for a in range(d):
            for b in range(d):
                Zt[a, b] = -Z[a, b]
        alpha = 0.0
        broke = False
        for corrector in range(2):
            for i in range(N):
                qv[i] = rw[i] - rw[N + i]
            for j in range(m):
                s = 0.0
                for a in range(d):
                    for b in range(d):
                        s += E[j, a, b] * Zt[a, b]
                s2 = 0.0
                for i in range(N):
                    s2 += G[i, j] * (Wv[i] * qv[i])
                rhs[j] = s - s2
            if not lu_solve_small(H, rhs, dp):
                broke = True
                break
            for i in range(N):
                s = 0.0
                for j in range(m):
                    s += G[i, j] * dp[j]
                dyv[i] = Wv[i] * (s + qv[i])
                dw[i] = dyv[i]
                dw[N + i] = -dyv[i]
            for i in range(2 * N):
                dx[i] = rw[i] - R[i] * dw[i]
            for a in range(d):
                for b in range(d):
                    s = 0.0
                    for j in range(m):
                        s += dp[j] * E[j, a, b]
                    dS[a, b] = s
            # dZ = Zt - sym(Z dS Si)
            for a in range(d):
                for b in range(d):
                    s = 0.0
                    for e in range(d):
                        s += Z[a, e] * dS[e, b]
                    T1[a, b] = s
            for a in range(d):
                for b in range(d):
                    s = 0.0
                    for e in range(d):
                        s += T1[a, e] * Si[e, b]
                    T2[a, b] = s
            for a in range(d):
                for b in range(d):
                    dZ[a, b] = Zt[a, b] - 0.5 * (T2[a, b] + T2[b, a])
            rmin = math.inf
            for i in range(2 * N):
                rmin = min(rmin, dx[i] / x[i], dw[i] / w[i])
            mx = max(
                -rmin, -hinge_step_eig(S, Si, dS, Wk), -hinge_step_eig(Z, Zi, dZ, Wk)
            )
            alpha = 1.0 / mx if mx > 0.0 else math.inf
            if corrector == 0:
                alpha = min(1.0, alpha)
                xa = 0.0
                for i in range(2 * N):
                    xa += (x[i] + alpha * dx[i]) * (w[i] + alpha * dw[i])
                for a in range(d):
                    for b in range(d):
                        xa += (Z[a, b] + alpha * dZ[a, b]) * (S[a, b] + alpha * dS[a, b])
                mu_aff = xa / nu
                smu = (mu_aff / mu) ** 3 * mu
                for i in range(2 * N):
                    rw[i] = (smu - xw[i] - dx[i] * dw[i]) / w[i]
                # C = sym(dZ dS Si); Zt = smu Si - Z - C
                for a in range(d):
                    for b in range(d):
                        s = 0.0
                        for e in range(d):
                            s += dZ[a, e] * dS[e, b]
                        T1[a, b] = s
                for a in range(d):
                    for b in range(d):
                        s = 0.0
                        for e in range(d):
                            s += T1[a, e] * Si[e, b]
                        T2[a, b] = s
                for a in range(d):
                    for b in range(d):
                        Zt[a, b] = (smu * Si[a, b] - Z[a, b]) - 0.5 * (T2[a, b] + T2[b, a])
            else:
                alpha = min(1.0, 0.99 * alpha)
        if broke or not math.isfinite(alpha):
            break
        for j in range(m):
            p[j] += alpha * dp[j]
        for i in range(2 * N):
            x[i] += alpha * dx[i]
            w[i] += alpha * dw[i]
        for a in range(d):
            for b in range(d):
                S[a, b] += alpha * dS[a, b]
                Z[a, b] += alpha * dZ[a, b]
    for a in range(d):
        for b in range(d):
            P_out[a, b] = S_ok[a, b] + (eps if a == b else 0.0)
    for a in range(d):
        for b in range(a + 1, d):
            v = 0.5 * (P_out[a, b] + P_out[b, a])
            P_out[a, b] = v
            P_out[b, a] = v
    val = 0.0
    for i in range(N):
        s = c[i]
        for j in range(m):
            s += G[i, j] * p_ok[j]
        val += max(s, 0.0)
    if not gap_ok <= 1e-6 * (1.0 + abs(obj_ok)):
        return NOT_CONVERGED, val, n_iter, gap_ok
    return CONVERGED, val, n_iter, gap_ok

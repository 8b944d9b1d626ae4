"""Small d x d building blocks of the compiled interior-point kernels (optional: numba).

The helpers :mod:`emp_core.ds.ipm_kernels` compiles into its two solvers, on scalars
(d in {2, 3}): inverses of SPD blocks, the smallest generalised eigenvalue of a step-length
test, triangular and small dense solves, the feasibility tests of the LMI problem. Each is
a numba function (``njit``, cached on disk) when numba can be imported and the environment
variable ``EMP_NUMBA`` is not ``0``; otherwise the plain Python function (then unused: the
solvers run their numpy implementations). :data:`NUMBA` is the numba module or None.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from .kernel_support import import_numba

__all__ = [
    "JIT_OPTIONS",
    "NUMBA",
    "cho_solve",
    "cholesky_lower",
    "hinge_gmm_data",
    "hinge_step_eig",
    "jit",
    "jit_sums",
    "lu_solve_small",
    "matvec",
    "min_gen_eig",
    "min_root3",
    "objective",
    "positive_definite",
    "pull_into_balls",
    "spd_inverse",
    "strictly_feasible",
    "sym_max_eig",
    "sym_min_eig",
]


#: The numba module when the kernels are compiled, else None.
NUMBA = import_numba()

#: Options of every compiled function: cached on disk, releases the GIL, IEEE division
#: (a zero divisor gives inf / nan as in numpy, no exception).
JIT_OPTIONS: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy"}


def jit(f: Callable[..., Any]) -> Callable[..., Any]:
    """``numba.njit(**JIT_OPTIONS)(f)``, or ``f`` itself without numba."""
    return f if NUMBA is None else NUMBA.njit(**JIT_OPTIONS)(f)


def jit_sums(f: Callable[..., Any]) -> Callable[..., Any]:
    """:func:`jit` that lets the compiler reorder sums (``fastmath`` reassociation and
    fused multiply-adds only, no assumptions on inf / nan): the long dot products of the
    Newton solves vectorised. Deterministic (one compiled order), not numpy's order."""
    if NUMBA is None:
        return f
    return NUMBA.njit(fastmath={"reassoc", "contract"}, **JIT_OPTIONS)(f)


_TWO_PI_3 = 2.0 * math.pi / 3.0


@jit
def spd_inverse(M, out):
    """Inverse of a symmetric positive definite d x d matrix, d in {2, 3} (cofactors)."""
    d = M.shape[0]
    if d == 2:
        det = M[0, 0] * M[1, 1] - M[0, 1] * M[0, 1]
        out[0, 0] = M[1, 1] / det
        out[0, 1] = -M[0, 1] / det
        out[1, 0] = -M[1, 0] / det
        out[1, 1] = M[0, 0] / det
        return
    a, b, c = M[0, 0], M[0, 1], M[0, 2]
    e, f = M[1, 1], M[1, 2]
    i = M[2, 2]
    c00 = e * i - f * f
    c01 = c * f - b * i
    c02 = b * f - c * e
    det = a * c00 + b * c01 + c * c02
    out[0, 0] = c00 / det
    out[0, 1] = c01 / det
    out[0, 2] = c02 / det
    out[1, 0] = c01 / det
    out[1, 1] = (a * i - c * c) / det
    out[1, 2] = (c * b - a * f) / det
    out[2, 0] = c02 / det
    out[2, 1] = (c * b - a * f) / det
    out[2, 2] = (a * e - b * b) / det


@jit
def min_gen_eig(Minv, dM, A):
    """Smallest eigenvalue of ``Minv dM`` (Minv the inverse of an SPD matrix, dM symmetric:
    a real spectrum), closed form (``A`` a d x d work array)."""
    d = Minv.shape[0]
    for r in range(d):
        for c in range(d):
            s = 0.0
            for j in range(d):
                s += Minv[r, j] * dM[j, c]
            A[r, c] = s
    if d == 2:
        tr = A[0, 0] + A[1, 1]
        det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        return 0.5 * tr - math.sqrt(max(0.25 * tr * tr - det, 0.0))
    tr = A[0, 0] + A[1, 1] + A[2, 2]
    c1 = (
        A[0, 0] * A[1, 1] + A[0, 0] * A[2, 2] + A[1, 1] * A[2, 2]
        - A[0, 1] * A[1, 0] - A[0, 2] * A[2, 0] - A[1, 2] * A[2, 1]
    )  # fmt: skip
    det = (
        A[0, 0] * A[1, 1] * A[2, 2] + A[0, 1] * A[1, 2] * A[2, 0] + A[0, 2] * A[1, 0] * A[2, 1]
        - A[0, 0] * A[1, 2] * A[2, 1] - A[0, 1] * A[1, 0] * A[2, 2] - A[0, 2] * A[1, 1] * A[2, 0]
    )  # fmt: skip
    q = tr * (1.0 / 3.0)
    qq = q * q
    p3 = max(qq - c1 * (1.0 / 3.0), 0.0)
    s = math.sqrt(p3)
    arg = (det - q * (c1 - 2.0 * qq)) / max(2.0 * s * p3, 1e-300)
    arg = min(max(arg, -1.0), 1.0)
    return q + 2.0 * s * math.cos(math.acos(arg) * (1.0 / 3.0) + _TWO_PI_3)


@jit_sums
def cholesky_lower(A):
    """Cholesky factorisation ``A = L L^T`` of the symmetric positive definite C-ordered
    (n, n) ``A`` in place: its lower triangle (with the diagonal) is read and becomes L,
    the strictly upper triangle is left as it was. Returns False when a pivot is not > 0
    (not positive definite, or nan; A is then partly overwritten).

    Row by row (``L_ij = (A_ij - <L_i,:j, L_j,:j>) / L_jj``, dot products of contiguous
    rows), four rows i at a time against two rows j: each loaded element of L serves two
    or four products, which the compiler vectorises along the rows. For the 36-180 sized
    Newton matrices of the LMI fit ~1.6x faster than LAPACK's ``dpotrf`` (whose blocking
    pays off at larger n); the same factorisation up to rounding. (Near the end the last
    rows repeat, i1..i3 = i: the same values computed and written twice.) The pivots'
    reciprocals are kept (a product per entry instead of a division: ~15 % faster)."""
    n = A.shape[0]
    inv = np.empty(n)  # 1 / L_jj
    i = 0
    while i < n:
        i1 = min(i + 1, n - 1)
        i2 = min(i + 2, n - 1)
        i3 = min(i + 3, n - 1)
        j = 0
        while j + 1 < i:
            s0 = A[i, j]
            s1 = A[i1, j]
            s2 = A[i2, j]
            s3 = A[i3, j]
            t0 = A[i, j + 1]
            t1 = A[i1, j + 1]
            t2 = A[i2, j + 1]
            t3 = A[i3, j + 1]
            for k in range(j):
                r = A[j, k]
                u = A[j + 1, k]
                a0 = A[i, k]
                a1 = A[i1, k]
                a2 = A[i2, k]
                a3 = A[i3, k]
                s0 -= a0 * r
                s1 -= a1 * r
                s2 -= a2 * r
                s3 -= a3 * r
                t0 -= a0 * u
                t1 -= a1 * u
                t2 -= a2 * u
                t3 -= a3 * u
            # the 2 x 2 triangle of rows j, j + 1 by substitution
            ip = inv[j]
            q = A[j + 1, j]
            ie = inv[j + 1]
            s0 *= ip
            s1 *= ip
            s2 *= ip
            s3 *= ip
            A[i, j] = s0
            A[i1, j] = s1
            A[i2, j] = s2
            A[i3, j] = s3
            A[i, j + 1] = (t0 - s0 * q) * ie
            A[i1, j + 1] = (t1 - s1 * q) * ie
            A[i2, j + 1] = (t2 - s2 * q) * ie
            A[i3, j + 1] = (t3 - s3 * q) * ie
            j += 2
        # the remaining columns of the four rows, one at a time, and their pivots
        for r in range(i, i3 + 1):
            for c in range(j, r):
                s = A[r, c]
                for k in range(c):
                    s -= A[r, k] * A[c, k]
                A[r, c] = s * inv[c]
            s = A[r, r]
            for k in range(r):
                s -= A[r, k] * A[r, k]
            if not s > 0.0:
                return False
            p = math.sqrt(s)
            A[r, r] = p
            inv[r] = 1.0 / p
        i += 4
    return True


@jit_sums
def cho_solve(L, b, x):
    """x = (L L^T)^{-1} b for a lower triangular L (forward substitution with row dot
    products, back substitution as column updates: both on contiguous rows of L)."""
    n = L.shape[0]
    for i in range(n):
        s = 0.0
        for j in range(i):
            s += L[i, j] * x[j]
        x[i] = (b[i] - s) / L[i, i]
    for i in range(n - 1, -1, -1):
        xi = x[i] / L[i, i]
        x[i] = xi
        for j in range(i):
            x[j] -= L[i, j] * xi


@jit_sums
def matvec(H, v, out):
    """out = H v ((n, n) by (n,))."""
    n = H.shape[0]
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += H[i, j] * v[j]
        out[i] = s


@jit_sums
def objective(H, q, f0, phi):
    n = phi.shape[0]
    acc = 0.0
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += H[i, j] * phi[j]
        acc += phi[i] * (0.5 * s + q[i])
    return f0 + acc


@jit
def strictly_feasible(Cup, beta, phi, K, d):
    d2 = d * d
    Sy = np.empty((d, d))
    for k in range(K):
        o = k * d2
        nrm = 0.0
        for j in range(d2):
            nrm += phi[o + j] * phi[o + j]
        if not math.sqrt(nrm) < beta:
            return False
        for a in range(d):
            for b in range(d):
                Sy[a, b] = Cup[a, b] - 0.5 * (phi[o + a * d + b] + phi[o + b * d + a])
        if not np.linalg.eigvalsh(Sy)[0] > 0.0:
            return False
    return True


@jit
def pull_into_balls(Cup, beta, tau, phi, K, d, out):
    """:func:`emp_core.ds.lmi_ipm._pull_into_balls` into ``out``; False if it fails."""
    d2 = d * d
    target = beta * beta * (1.0 - 2e-10)
    for i in range(phi.shape[0]):
        out[i] = phi[i]
    for k in range(K):
        o = k * d2
        n2 = 0.0
        for j in range(d2):
            n2 += phi[o + j] * phi[o + j]
        if n2 < target:
            continue
        a = 0.0
        b = 0.0
        for j in range(d2):
            cj = -tau if j % (d + 1) == 0 else 0.0
            D = cj - phi[o + j]
            a += D * D
            b += 2.0 * phi[o + j] * D
        c0 = n2 - target
        disc = b * b - 4.0 * a * c0
        if a <= 0.0 or disc < 0.0:
            return False
        theta = (-b - math.sqrt(disc)) / (2.0 * a)
        if not (theta >= 0.0 and theta <= 1.0):
            return False
        for j in range(d2):
            cj = -tau if j % (d + 1) == 0 else 0.0
            out[o + j] = phi[o + j] + theta * (cj - phi[o + j])
    return strictly_feasible(Cup, beta, out, K, d)


@jit
def sym_min_eig(M):
    """Smallest eigenvalue of a symmetric d x d matrix (d = 2 closed form, else LAPACK)."""
    if M.shape[0] == 2:
        a, b, c = M[0, 0], M[0, 1], M[1, 1]
        return 0.5 * (a + c) - math.sqrt(0.25 * (a - c) ** 2 + b * b)
    return np.linalg.eigvalsh(M)[0]


@jit
def min_root3(A):
    """:func:`emp_core.ds.lyapunov_ipm._min_root3` (smallest root of the characteristic
    polynomial of a 3 x 3 matrix with a real spectrum)."""
    tr = A[0, 0] + A[1, 1] + A[2, 2]
    c1 = (
        A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0] + A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
        + A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    )  # fmt: skip
    det = (
        A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
        - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
        + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0])
    )
    q = tr / 3.0
    p3 = max(q * q - c1 / 3.0, 0.0)
    s = math.sqrt(p3)
    den = 2.0 * s * p3
    if den <= 1e-300:
        return q
    r = c1 * q - 2.0 * q**3 - det
    arg = min(max(-r / den, -1.0), 1.0)
    return q + 2.0 * s * math.cos(math.acos(arg) / 3.0 + _TWO_PI_3)


@jit
def hinge_step_eig(M, Minv, dM, W):
    """Smallest eigenvalue of ``M^{-1} dM`` as the numpy solver computes it: d = 2 from
    ``det(dM - l M) = 0``, d = 3 by :func:`min_root3` on ``Minv dM``."""
    if M.shape[0] == 2:
        a, b, c = M[0, 0], M[0, 1], M[1, 1]
        e, f, g = dM[0, 0], dM[0, 1], dM[1, 1]
        qa = a * c - b * b
        qb = a * g + c * e - 2.0 * b * f
        qc = e * g - f * f
        disc = math.sqrt(max(qb * qb - 4.0 * qa * qc, 0.0))
        return (qb - disc) / (2.0 * qa)
    for r in range(3):
        for c in range(3):
            W[r, c] = Minv[r, 0] * dM[0, c] + Minv[r, 1] * dM[1, c] + Minv[r, 2] * dM[2, c]
    return min_root3(W)


@jit
def lu_solve_small(H, r, x):
    """x = H^{-1} r by Gaussian elimination with partial pivoting (m x m, m <= 5); False
    when H is singular."""
    m = H.shape[0]
    A = H.copy()
    b = r.copy()
    for j in range(m):
        piv = j
        for i in range(j + 1, m):
            if abs(A[i, j]) > abs(A[piv, j]):
                piv = i
        if A[piv, j] == 0.0:
            return False
        if piv != j:
            for c in range(m):
                tmp = A[j, c]
                A[j, c] = A[piv, c]
                A[piv, c] = tmp
            tmp = b[j]
            b[j] = b[piv]
            b[piv] = tmp
        for i in range(j + 1, m):
            f = A[i, j] / A[j, j]
            for c in range(j + 1, m):
                A[i, c] -= f * A[j, c]
            b[i] -= f * b[j]
    for i in range(m - 1, -1, -1):
        s = b[i]
        for c in range(i + 1, m):
            s -= A[i, c] * x[c]
        x[i] = s / A[i, i]
    return True


def hinge_gmm_data(X, V, w, margin, zero_rel, E, G, c):
    """The hinge problem of :func:`emp_core.ds.lyapunov.fit_p_gmm` (normalized weighting)
    on the informative points: ``G`` (N, m), ``c`` (N,) written in their first rows, the
    number of informative points returned. ``X``, ``V`` (N, d) the points and velocities,
    ``w`` (N,) the weights, ``E`` (m, d, d) the trace-free basis. The same formulas as
    ``_informative``, ``_scores_scale`` and ``hinge_coefficients`` (``c_i + w_i margin``):
    a point is informative when ``|x_i|`` and ``|xdot_i|`` exceed ``zero_rel`` times the
    largest norm; its scale is ``w_i / (|x_i| |xdot_i|)``."""
    N, d = X.shape
    m = E.shape[0]
    nx = np.empty(N)
    nv = np.empty(N)
    xmax = 1e-300
    vmax = 1e-300
    for i in range(N):
        sx = 0.0
        sv = 0.0
        for a in range(d):
            sx += X[i, a] * X[i, a]
            sv += V[i, a] * V[i, a]
        nx[i] = math.sqrt(sx)
        nv[i] = math.sqrt(sv)
        xmax = max(xmax, nx[i])
        vmax = max(vmax, nv[i])
    r = 0
    for i in range(N):
        if not (nx[i] > zero_rel * xmax and nv[i] > zero_rel * vmax):
            continue
        scale = w[i] / (nx[i] * nv[i])
        s = 0.0
        for a in range(d):
            s += X[i, a] * V[i, a]
        c[r] = s * (scale / d) + w[i] * margin
        for j in range(m):
            s = 0.0
            for a in range(d):
                for b in range(d):
                    s += V[i, a] * E[j, a, b] * X[i, b]
            G[r, j] = s * scale
        r += 1
    return r


@jit
def sym_max_eig(M, W):
    """Largest eigenvalue of a symmetric d x d matrix, d in {2, 3} (``W`` a d x d work
    array): d = 2 in closed form, d = 3 by cyclic Jacobi rotations to an off-diagonal part
    below rounding (accurate to ~eps |M| like LAPACK's syevd, also for clustered
    eigenvalues, where the closed-form cubic loses digits)."""
    d = M.shape[0]
    if d == 2:
        a, b, c = M[0, 0], M[0, 1], M[1, 1]
        return 0.5 * (a + c) + math.sqrt(0.25 * (a - c) * (a - c) + b * b)
    for r in range(3):
        for c in range(3):
            W[r, c] = M[r, c]
    for _ in range(32):
        off = W[0, 1] * W[0, 1] + W[0, 2] * W[0, 2] + W[1, 2] * W[1, 2]
        dg = W[0, 0] * W[0, 0] + W[1, 1] * W[1, 1] + W[2, 2] * W[2, 2]
        if off <= 1e-34 * (dg + off) or off == 0.0:
            break
        for p, q, r in ((0, 1, 2), (0, 2, 1), (1, 2, 0)):
            apq = W[p, q]
            if apq == 0.0:
                continue
            theta = (W[q, q] - W[p, p]) / (2.0 * apq)
            if abs(theta) > 1e150:
                t = 0.5 / theta
            else:
                t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
            cs = 1.0 / math.sqrt(t * t + 1.0)
            sn = t * cs
            W[p, p] -= t * apq
            W[q, q] += t * apq
            W[p, q] = 0.0
            W[q, p] = 0.0
            arp = W[r, p]
            arq = W[r, q]
            W[r, p] = cs * arp - sn * arq
            W[p, r] = W[r, p]
            W[r, q] = sn * arp + cs * arq
            W[q, r] = W[r, q]
    return max(W[0, 0], max(W[1, 1], W[2, 2]))


@jit
def positive_definite(M, W):
    """Whether the symmetric d x d ``M`` (d <= 3) is positive definite: every pivot of its
    LDL^T factorisation (``W`` a d x d work array for L) is > 0 (backward stable: the
    eigenvalue test ``lambda_min > 0`` up to rounding of the order of eps |M|)."""
    d = M.shape[0]
    piv = np.empty(3)
    for j in range(d):
        s = M[j, j]
        for k in range(j):
            s -= W[j, k] * W[j, k] * piv[k]
        if not s > 0.0:
            return False
        piv[j] = s
        for i in range(j + 1, d):
            t = M[i, j]
            for k in range(j):
                t -= W[i, k] * W[j, k] * piv[k]
            W[i, j] = t / s
    return True

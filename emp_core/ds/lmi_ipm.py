"""The primal-dual interior-point method of the LMI fit (:mod:`emp_core.ds.lmi`).

:class:`LmiProblem` holds the least-squares problem of :func:`emp_core.ds.lmi.fit_lpv_matrices`
in B-coordinates (``B_k = T A_k T^{-1}``, ``T^T T = P``; see :mod:`emp_core.ds.lmi`): the
constant (K d^2) x (K d^2) Hessian of the objective, its linear term and the constraint data
``-(eps/2) diag(1/lam) - rate I - sym(B_k) >= 0`` and ``||B_k||_F <= max_norm``.

Method
------
A dense primal-dual interior-point method: HKM direction for the K d x d semidefinite
blocks; the norm bounds as the convex quadratic constraints ``(max_norm^2 - |vec B_k|^2)/2
= t_k >= 0`` with slacks t_k (their curvature enters the Newton matrix); predictor-corrector
with Mehrotra's second-order terms and a centring parameter set from the previous step
length. It starts from the strictly feasible ``B_k = -tau I`` (or from a blend of the warm
start with it). Each iteration forms the Schur complement (the constant Hessian plus
block-diagonal terms), factorises it once (LAPACK ``potrf``) and solves twice. With the dual
residual below 1e-6, the Lagrangian bound ``f* >= f(phi) - sum_k (<Z_k, S_k> + y_k g_k)``
holds at any iterate; the method stops at a primal feasible point whose objective is within
``tol`` times itself of that bound (so within ``1 + tol`` of the optimum): the iterate
itself when it is feasible, else -- the norm constraints are nonlinear, so near the optimum
an iterate can lie slightly outside a ball (``g_k < 0``) for a few more iterations -- the
iterate with those B_k pulled into their balls along the segment to ``-tau I``. The dual
start is centred (``Z_k S_k = mu0 I``) at a duality measure ``mu0`` of 1 % of the starting
objective per barrier unit. :func:`solve_ipm_batch` iterates several problems of the same
size in lockstep (one set of array operations for all, their own steps and stopping tests);
:func:`solve_compiled` runs the set-up of :class:`LmiProblem`, the method and
:func:`repair` as compiled kernels (:mod:`emp_core.ds.ipm_kernels`).
:func:`repair` blends components that rounding left on the boundary with their interior
point, so that the returned B_k satisfy the constraints exactly.

The step lengths and inverses of the small blocks come from :mod:`emp_core.ds.linalg`.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from emp_core.exceptions import OptimizationError

from . import ipm_kernels
from .linalg import min_generalized_eigenvalues, spd_inverses

__all__ = [
    "LmiProblem",
    "repair",
    "solve_compiled",
    "solve_compiled_in_one",
    "solve_ipm",
    "solve_ipm_batch",
]

#: Iteration limit of the interior-point method.
_MAX_ITER = 60
# duality measure of the interior-point start relative to objective / barrier parameter
_MU0_REL = 1e-2
# internal margin inflation so that rounding never breaks the certified eps
_EPS_INFLATE = 1e-8
# relative magnitude below which Hessian entries are set to zero (subnormal avoidance)
_TINY = 1e-100
# relative magnitude below which scheduling weights are set to zero (subnormal avoidance)
_TINY_GAMMA = 1e-50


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


class LmiProblem:
    """The LMI least-squares problem in B-coordinates (see the module docstring).

    ``X`` (N, d) positions relative to the attractor, ``V`` (N, d) velocities, ``G`` (N, K)
    scheduling weights, ``P`` (d, d) SPD, ``eps`` [1/s] the LMI margin, ``beta`` [1/s] the
    norm bound, ``eig`` = ``(lam, U)`` the eigendecomposition of P when the caller has it,
    ``rate`` [1/s] the certified rate; checked by the caller. The unknowns ``phi`` (K d^2,)
    are the row-major ``B_k``; :meth:`to_A` and :meth:`from_A` convert.
    """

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


def solve_ipm(
    pb: LmiProblem, tol: float, phi0: NDArray[np.float64] | None, *, backend: str | None = None
) -> tuple[NDArray[np.float64], int, float]:
    """Interior-point method on one problem; returns (phi, iterations, normalised objective)."""
    return solve_ipm_batch([pb], tol, [phi0], backend=backend)[0]


def _start(pb: LmiProblem, phi0: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """The strictly feasible start: ``B_k = -tau I``, or the warm start blended with it
    (0.9 / 0.1) when that blend is strictly feasible."""
    K, d = pb.K, pb.d
    tau = math.sqrt(pb.e_b * pb.beta / math.sqrt(d))
    phi = np.empty(pb.n)
    phi.reshape(K, d * d)[...] = -tau * np.eye(d).ravel()
    if phi0 is not None:
        blend = 0.9 * phi0 + 0.1 * phi
        if _strictly_feasible(pb, blend):
            return blend
    return phi


def _raise_on_failure(status: int, val: float) -> None:
    """:class:`OptimizationError` for a failed status of the compiled LMI kernel (``val``:
    its last duality gap)."""
    if status == ipm_kernels.SCHUR_FAILED:
        raise OptimizationError("LMI interior point: Schur complement not positive definite")
    if status == ipm_kernels.NOT_CONVERGED:
        raise OptimizationError(
            f"LMI interior point did not converge in {_MAX_ITER} iterations (gap {val:.3g})"
        )


def _solve_kernel(
    pb: LmiProblem, tol: float, phi0: NDArray[np.float64] | None
) -> tuple[NDArray[np.float64], int, float]:
    """One problem by the compiled kernel (the method of :func:`solve_ipm_batch`)."""
    K, d = pb.K, pb.d
    tau = math.sqrt(pb.e_b * pb.beta / math.sqrt(d))
    q = np.ascontiguousarray(pb.q, dtype=float)
    out = np.empty(pb.n)
    status, it, val, _ = ipm_kernels.lmi_ipm_kernel(
        pb.H, q, np.ascontiguousarray(pb.C_up), 0.5 * pb.beta * pb.beta, float(pb.f0),
        _start(pb, phi0), float(tol), 1.0 + float(np.abs(q).max()), K, d, tau,
        float(pb.beta), _MAX_ITER, _MU0_REL, out,
    )  # fmt: skip
    _raise_on_failure(status, val)
    return out, it, val


# (eps inflation, tiny Hessian entry, tiny gamma) for the compiled set-up (writeable:
# numba types read-only arrays apart; never written)
_SETUP_CONSTS = np.array([_EPS_INFLATE, _TINY, _TINY_GAMMA])


def solve_compiled(
    X: NDArray[np.float64],
    V: NDArray[np.float64],
    G: NDArray[np.float64],
    P: NDArray[np.float64],
    eig: tuple[NDArray[np.float64], NDArray[np.float64]],
    eps: float,
    beta: float,
    rate: float,
    A0: NDArray[np.float64] | None,
    tol: float,
    lmi_bound: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], bool, int]:
    """The problem of :class:`LmiProblem` set up, solved and converted back by the compiled
    kernels (requires :data:`emp_core.ds.ipm_kernels.AVAILABLE`): the same formulas, start,
    method and :func:`repair` as ``LmiProblem`` + :func:`solve_ipm` + :func:`repair` +
    :meth:`LmiProblem.to_A` (equal up to rounding), without their ~100 small numpy calls.

    Inputs as checked by :func:`emp_core.ds.lmi.fit_lpv_matrices`: ``X``, ``V`` (N, d),
    ``G`` (N, K), ``P`` (d, d) and ``eig = (lam (d,), U (d, d))`` its eigendecomposition,
    ``A0`` (K, d, d) the warm start or None. Returns ``(A (K, d, d), ||T A_k T^-1||_F (K,)
    and lmi_ok, both recomputed from A, iterations)``; ``lmi_ok``: every
    ``A_k^T P + P A_k + 2 rate P < -lmi_bound I`` (a definiteness test,
    :func:`emp_core.ds.kernel_blocks.positive_definite`).
    """
    K, d = G.shape[1], X.shape[1]
    lam, U = eig
    sl = np.sqrt(lam)
    T = sl[:, None] * U.T
    Ti = U / sl[None, :]
    H, q, Cup, phi0, qmax, tau = ipm_kernels.lmi_setup_kernel(
        X, V, G, T, Ti, lam, eps, beta, rate, A0, _SETUP_CONSTS
    )
    phi = np.empty(K * d * d)
    status, it, val, _ = ipm_kernels.lmi_ipm_kernel(
        H, q, Cup, 0.5 * beta * beta, 1.0, phi0, float(tol), qmax, K, d, tau, float(beta),
        _MAX_ITER, _MU0_REL, phi,
    )  # fmt: skip
    _raise_on_failure(status, val)
    b = float(beta)
    A, nrm, bad, ok = ipm_kernels.lmi_finish_kernel(phi, Cup, b, T, Ti, P, rate, lmi_bound, K, d)
    if bad:  # rare: rounding left a component on the boundary
        phi = _repair(phi, K, d, Cup, b, tau)
        A, nrm, _, ok = ipm_kernels.lmi_finish_kernel(phi, Cup, b, T, Ti, P, rate, lmi_bound, K, d)
    return A, nrm, ok, it


def solve_compiled_in_one(
    X: NDArray[np.float64],
    V: NDArray[np.float64],
    G: NDArray[np.float64],
    P: NDArray[np.float64],
    eps: float,
    beta: float,
    rate: float,
    tol: float,
    lmi_bound: float,
    A0: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """:func:`emp_core.ds.lmi.fit_lpv_matrices`'s input checks and :func:`solve_compiled`
    with the final norm test and the LMI eigenvalues, in three compiled calls
    (:func:`emp_core.ds.ipm_kernels.lmi_solve_kernel`; requires
    :data:`emp_core.ds.ipm_kernels.AVAILABLE`): the same functions and values, without
    the ~15 numpy calls and 5 kernel calls of the checked path. ``X``, ``V`` (N, d), ``G`` (N, K),
    ``P`` (d, d) float64 C-contiguous writeable arrays of consistent shapes (unchecked
    otherwise), ``eps``, ``beta``, ``rate`` [1/s] the bounds, ``lmi_bound`` the final LMI
    test's, ``A0`` (K, d, d) a finite warm start or None. Returns ``(A (K, d, d), lmi
    (K,))``, the max eigenvalues of ``A_k^T P + P A_k``
    with A verified, or None when a check did not pass or the solve needs the checked path
    (a boundary repair, a failed solve): the caller then runs the checked path."""
    try:
        code, A, lmi = ipm_kernels.lmi_solve_kernel(
            X, V, G, P, eps, beta, rate, A0, tol, lmi_bound, _SETUP_CONSTS, _MAX_ITER,
            _MU0_REL,
        )  # fmt: skip
    except np.linalg.LinAlgError:  # (the eigendecomposition of P failed)
        return None
    return (A, lmi) if code == ipm_kernels.SOLVED else None


def solve_ipm_batch(
    pbs: list[LmiProblem],
    tol: float,
    phi0s: list[NDArray[np.float64] | None],
    *,
    backend: str | None = None,
) -> list[tuple[NDArray[np.float64], int, float]]:
    """Primal-dual interior-point method on R independent problems of the same (K, d).

    ``backend``: None (the compiled kernel of :mod:`emp_core.ds.ipm_kernels` when numba
    is available, else numpy), ``"numba"`` or ``"numpy"`` (the array implementation below:
    the reference, the same iterates up to rounding).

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
    if ipm_kernels.use_kernel(backend):
        return [_solve_kernel(pb, tol, phi0) for pb, phi0 in zip(pbs, phi0s, strict=True)]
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
    Z[...] = (mu0[:, None, None, None] * spd_inverses(S).reshape(R, K, d, d)).reshape(RK, d, d)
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
        SZi = spd_inverses(SZ)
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
        ev = min_generalized_eigenvalues(SZi, dSZ).reshape(2, R, K)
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


def _pull_into_balls(pb: LmiProblem, phi: NDArray[np.float64]) -> NDArray[np.float64] | None:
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


def repair(pb: LmiProblem, phi: NDArray[np.float64]) -> NDArray[np.float64]:
    """Move components that are (by rounding) on or outside the boundary strictly inside.

    Each offending B_k is blended with the interior point ``-tau I`` of its own constraint
    set (convex: the blend is feasible), with the smallest weight 2^-j that works.
    """
    tau = math.sqrt(pb.e_b * pb.beta / math.sqrt(pb.d))
    return _repair(phi, pb.K, pb.d, pb.C_up, pb.beta, tau)


def _repair(
    phi: NDArray[np.float64],
    K: int,
    d: int,
    C_up: NDArray[np.float64],
    beta: float,
    tau: float,
) -> NDArray[np.float64]:
    """:func:`repair` on the problem's data (``C_up`` (d, d), ``beta``, centre ``-tau I``)."""
    B = phi.reshape(K, d, d).copy()
    centre = -tau * np.eye(d)

    def bad(Bk):
        Sy = 0.5 * (Bk + Bk.transpose(0, 2, 1))
        lmin = np.linalg.eigvalsh(C_up[None] - Sy)[:, 0]
        fro = np.sqrt((Bk.reshape(Bk.shape[0], -1) ** 2).sum(axis=1))
        return (lmin <= 0.0) | (fro >= beta)

    idx = np.flatnonzero(bad(B))
    theta = 2.0**-30
    while idx.size and theta <= 1.0:
        B[idx] = (1.0 - theta) * B[idx] + theta * centre
        idx = idx[bad(B[idx])]
        theta *= 2.0
    return B.reshape(K * d * d)


def _strictly_feasible(pb: LmiProblem, phi: NDArray[np.float64]) -> bool:
    K, d = pb.K, pb.d
    B = phi.reshape(K, d, d)
    Sy = 0.5 * (B + np.swapaxes(B, 1, 2))
    up = np.linalg.eigvalsh(pb.C_up - Sy)[:, 0]
    fro = np.linalg.norm(phi.reshape(K, d * d), axis=1)
    return bool(np.all(up > 0.0) and np.all(fro < pb.beta))

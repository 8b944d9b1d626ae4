"""The passive DS impedance law of one tick as one compiled function (optional: numba).

:meth:`emp_core.control.impedance.PassiveDsImpedance.step_unchecked` is ~45 numpy calls on
(7,) and (6, 7) arrays; in a 1 kHz controller process that wakes up for every joint state on
a shared 2-core machine each call costs 1-3 us (cold caches), about a fifth of the node's CPU
time. :func:`impedance_tick` computes the same formulas (:mod:`emp_core.control.impedance`
module docstring: the wrench from the damping matrix, the null-space torque through a 6 x 6
Cholesky solve, the joint-limit spring, the velocity guard, the rate and magnitude limits) in
one call. It is a numba function (``njit``, cached on disk) when numba can be imported and the
environment variable ``EMP_NUMBA`` is not ``0`` (:data:`NUMBA` is then the numba module),
otherwise the plain Python function, which the controller does not use: it runs its numpy
code (:data:`AVAILABLE` says which). ``tests/test_impedance_kernel.py`` keeps both equal.

The damping matrix D (3, 3) and the hold spring's wrench are computed by the caller (Python:
the basis blending of :mod:`emp_core.control.damping` keeps its state there).
"""

from __future__ import annotations

import math

import numpy as np

from emp_core.ds.kernel_support import import_numba

__all__ = ["AVAILABLE", "NUMBA", "impedance_tick", "warm_up"]


def _clamp(x: float, lo: float, hi: float) -> float:
    """min(max(x, lo), hi) with numpy's NaN propagation (a NaN stays NaN)."""
    if x < lo:
        x = lo
    if x > hi:
        x = hi
    return x


def impedance_tick(
    q,
    dq,
    J,
    Minv,
    nle,
    g,
    twist,
    D,
    kw,
    extra,
    posture,
    ns_k,
    ns_d,
    dynamic,
    eps,
    jl_k,
    jl_lo,
    jl_hi,
    dq_soft,
    vel_margin,
    vel_damp,
    last,
    step,
    gravity_compensation,
    lim,
    out,
    wrench,
    u_out,
):
    """One tick of the law into ``out`` (7,) [N m], ``wrench`` (6,) and ``u_out`` (7,).

    Parameters
    ----------
    q, dq : (7,) [rad], [rad/s]
    J : (6, 7)
        TCP Jacobian, ``LOCAL_WORLD_ALIGNED``.
    Minv : (7, 7)
        M(q)^-1 (used when ``dynamic``).
    nle, g : (7,) [N m]
        C(q, dq) dq + g(q) and g(q).
    twist : (6,)
        Desired (f [m/s], w_d [rad/s]), base frame (zero while holding).
    D : (3, 3) [N s/m]
        Linear damping matrix (the DS one, or the hold brake).
    kw : float [N m s/rad]
        Angular damping.
    extra : (6,) [N, N m]
        Added to the wrench (the hold spring; zeros while tracking).
    posture : (7,) [rad]; ns_k, ns_d : float
        Null-space spring and damper (both 0: no null-space torque).
    dynamic : bool
        Dynamically consistent projector (else the pseudo-inverse one); ``eps`` its damping.
    jl_k : float; jl_lo, jl_hi : (7,) [rad]
        Joint-limit spring and its inner bounds (``jl_k`` 0: off).
    dq_soft : (7,) [rad/s]
        dq_max - margin of the velocity guard (any entry < 0: guard off; ``vel_margin``,
        ``vel_damp`` its band and brake).
    last : (7,) [N m]
        The torque above gravity sent last tick; ``step`` the rate limit per command.
    gravity_compensation : bool
    lim : (7,) [N m]
        Torque limits.

    Returns
    -------
    (n_rate, n_sat, n_vel, ok) : ints
        Joints clipped by the rate and the magnitude limit, joints in the velocity guard's
        band; ``ok`` 0 when the null-space system was not positive definite (nothing valid
        written: the caller runs its numpy path, which falls back to least squares).
    """
    e = np.empty(6)
    for i in range(6):
        s = 0.0
        for j in range(7):
            s += J[i, j] * dq[j]
        e[i] = twist[i] - s
    for i in range(3):
        wrench[i] = D[i, 0] * e[0] + D[i, 1] * e[1] + D[i, 2] * e[2] + extra[i]
    for i in range(3, 6):
        wrench[i] = kw * e[i] + extra[i]
    tau = np.empty(7)
    for j in range(7):
        s = 0.0
        for i in range(6):
            s += J[i, j] * wrench[i]
        tau[j] = nle[j] + s
    if ns_k > 0.0 or ns_d > 0.0:
        tau0 = np.empty(7)
        for j in range(7):
            tau0[j] = ns_k * (posture[j] - q[j]) - ns_d * dq[j]
        # A x = b with A = J M^-1 J^T (+ eps I), b = J M^-1 tau0 (or J J^T, J tau0)
        B = np.empty((7, 6))  # M^-1 J^T, or J^T
        for r in range(7):
            for c in range(6):
                if dynamic:
                    s = 0.0
                    for k in range(7):
                        s += Minv[r, k] * J[c, k]
                    B[r, c] = s
                else:
                    B[r, c] = J[c, r]
        A = np.empty((6, 6))
        b = np.empty(6)
        for r in range(6):
            for c in range(6):
                s = 0.0
                for k in range(7):
                    s += J[r, k] * B[k, c]
                A[r, c] = s
            A[r, r] += eps
            s = 0.0
            for k in range(7):
                s += B[k, r] * tau0[k]
            b[r] = s
        # Cholesky A = L L^T (lower, in place), then L L^T x = b
        for c in range(6):
            s = A[c, c]
            for k in range(c):
                s -= A[c, k] * A[c, k]
            if not s > 0.0:
                return 0, 0, 0, 0
            d = math.sqrt(s)
            A[c, c] = d
            for r in range(c + 1, 6):
                s = A[r, c]
                for k in range(c):
                    s -= A[r, k] * A[c, k]
                A[r, c] = s / d
        for r in range(6):
            s = b[r]
            for k in range(r):
                s -= A[r, k] * b[k]
            b[r] = s / A[r, r]
        for r in range(5, -1, -1):
            s = b[r]
            for k in range(r + 1, 6):
                s -= A[k, r] * b[k]
            b[r] = s / A[r, r]
        for j in range(7):
            s = 0.0
            for i in range(6):
                s += J[i, j] * b[i]
            tau[j] += tau0[j] - s
    if jl_k > 0.0:
        for j in range(7):
            tau[j] += jl_k * (_clamp(q[j], jl_lo[j], jl_hi[j]) - q[j])
    cmd = np.empty(7)
    for j in range(7):
        cmd[j] = tau[j] - g[j]
    n_vel = 0
    if dq_soft[0] >= 0.0:
        for j in range(7):
            over = abs(dq[j]) - dq_soft[j]
            if over > 0.0:
                n_vel += 1
                if cmd[j] * dq[j] > 0.0:
                    cmd[j] *= _clamp(1.0 - over / vel_margin, 0.0, 1.0)
                sign = 1.0 if dq[j] > 0.0 else (-1.0 if dq[j] < 0.0 else 0.0)
                cmd[j] -= vel_damp * over * sign
    n_rate = 0
    n_sat = 0
    again = False
    for j in range(7):
        lo, hi = last[j] - step, last[j] + step
        c = _clamp(cmd[j], lo, hi)
        if c != cmd[j]:
            n_rate += 1
        if gravity_compensation:
            total = g[j] + c
            o = _clamp(total, -lim[j], lim[j])
            if o != total:
                n_sat += 1
            u = o - g[j]
        else:
            u = _clamp(c, -lim[j] - g[j], lim[j] - g[j])
            u = _clamp(u, -lim[j], lim[j])
            o = u
            if o != c:
                n_sat += 1
        # the magnitude bounds move with g: the rate limit once more, it wins
        u_rl = _clamp(u, lo, hi)
        if u_rl != u:
            again = True
        out[j] = o
        u_out[j] = u_rl
    if again:  # as the numpy code: the whole command rebuilt from the rate-limited u
        for j in range(7):
            out[j] = g[j] + u_out[j] if gravity_compensation else u_out[j]
    return n_rate, n_sat, n_vel, 1


NUMBA = import_numba()
AVAILABLE = False
if NUMBA is not None:
    try:
        _clamp = NUMBA.njit(cache=True, inline="always")(_clamp)
        impedance_tick = NUMBA.njit(cache=True)(impedance_tick)
        AVAILABLE = True
    except Exception as exc:  # noqa: BLE001 - any numba failure: the numpy path, and say so
        import warnings

        warnings.warn(
            f"numba {getattr(NUMBA, '__version__', '?')}: the impedance kernel is not "
            f"available ({type(exc).__name__}: {exc}); the controller uses its numpy code",
            RuntimeWarning,
            stacklevel=2,
        )


_warm = False


def warm_up() -> None:
    """Compile (or load from the disk cache) :func:`impedance_tick` now, once per process:
    the first call otherwise takes 0.3-4 s, too long for the first tick of a torque loop."""
    global _warm
    if _warm or not AVAILABLE:
        return
    z7, z6 = np.zeros(7), np.zeros(6)
    for dynamic, gc in ((True, True), (False, False)):
        impedance_tick(
            z7, z7, np.zeros((6, 7)), np.eye(7), z7, z7, z6, np.eye(3), 1.0, z6, z7, 1.0, 1.0,
            dynamic, 1e-6, 1.0, z7 - 1.0, z7 + 1.0, z7 + 1.0, 0.5, 1.0, z7, 1.0, gc, z7 + 1.0,
            np.empty(7), np.empty(6), np.empty(7),
        )  # fmt: skip
    _warm = True

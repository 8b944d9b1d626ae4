"""The served policy's twist at one pose as one compiled function (optional: numba).

The policy node evaluates its :class:`~emp_core.ds.policy.Se3Policy` once per control tick at
the measured TCP pose: the position LPV-DS velocity ``v = sum_k gamma_k(x) A_k (x - x*)``
(:meth:`emp_core.ds.lpvds.LpvDs.velocity`) and the quaternion DS's angular velocity
``omega = rotvec(q_next q^-1) / dt`` (:meth:`emp_core.ds.quaternion_ds.QuaternionDs.angular_velocity`,
world/base frame). Written with numpy that is ~30 array calls on (K,), (3,) and (3, 3)
arrays, ~40 us of call overhead per tick; :func:`se3_twist` computes the same formulas in one
call (a few microseconds).

:class:`PointTables` holds the arrays of one policy in the layout of the kernel, computed from
the policy's public arrays with the same numpy calls as the mixtures' own tables;
:func:`twist_into` evaluates a policy at a pose into a (6,) buffer (through
:func:`se3_twist_packed`: the tables in one array, six arguments instead of fifteen), with the tables of the
last policies it saw cached (weakly: a policy replaced by an adaptation is not kept alive).

Equal to :meth:`Se3Policy.velocity <emp_core.ds.policy.Se3Policy.velocity>` up to rounding
(sums in another order: ~1e-15 relative; ``tests/test_serve_kernels.py``). A numba function
(``njit``, cached on disk) when numba can be imported and the environment variable
``EMP_NUMBA`` is not ``0`` (:data:`AVAILABLE`); otherwise :func:`twist_into` runs the policy's
numpy code.
"""

from __future__ import annotations

import dataclasses
import math
import weakref
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from emp_core.ds.kernel_support import import_numba
from emp_core.geometry.riemannian import tangent_basis_impl

__all__ = [
    "AVAILABLE",
    "NUMBA",
    "LOG_FLOOR",
    "PointTables",
    "se3_twist",
    "se3_twist_packed",
    "twist_into",
    "warm_up",
]

#: Lower bound of the position posterior's log ratios to the largest, as the mixture's
#: (:meth:`emp_core.ds.mixture.GaussianMixture.posterior`: exp(-300) ~ 1e-130, no subnormals).
LOG_FLOOR = 300.0
#: Below this chart norm sin(theta) / theta is replaced by its series (as the quaternion DS).
SMALL_SIN = 1e-9


def se3_twist(
    p,
    x_means,
    x_linv,
    x_log_norm,
    x_A,
    x_att,
    q_means,
    q_linv,
    q_log_norm,
    q_A,
    q_att,
    q_basis_t,
    dt,
    out,
    w,
):
    """The twist of an SE(3) policy at the pose ``p`` (7,) = (x [m], q (x, y, z, w) unit) into
    ``out`` (6,) = (v [m/s], omega [rad/s]), base frame.

    ``x_means`` (K, 3), ``x_linv`` (K, 3, 3) the inverse Cholesky factors of the position
    Gaussians, ``x_log_norm`` (K,) ``log pi_k - 1/2 log det Sigma_k - 3/2 log 2 pi``, ``x_A``
    (K, 3, 3) [1/s], ``x_att`` (3,) [m]; the same for the orientation chart (``q_*``, L
    Gaussians), its attractor ``q_att`` (4,) and ``q_basis_t`` (3, 4) the transposed tangent
    basis; ``dt`` [s] the orientation look-ahead; ``w`` (max(K, L),) scratch.
    """
    # ---- position: gamma_k(x) with the log floor, v = (sum_k gamma_k A_k) (x - x*)
    x0, x1, x2 = p[0], p[1], p[2]
    K = x_means.shape[0]
    m = -math.inf
    for k in range(K):
        z0 = x0 - x_means[k, 0]
        z1 = x1 - x_means[k, 1]
        z2 = x2 - x_means[k, 2]
        t0 = x_linv[k, 0, 0] * z0 + x_linv[k, 0, 1] * z1 + x_linv[k, 0, 2] * z2
        t1 = x_linv[k, 1, 0] * z0 + x_linv[k, 1, 1] * z1 + x_linv[k, 1, 2] * z2
        t2 = x_linv[k, 2, 0] * z0 + x_linv[k, 2, 1] * z1 + x_linv[k, 2, 2] * z2
        lj = x_log_norm[k] - 0.5 * (t0 * t0 + t1 * t1 + t2 * t2)
        w[k] = lj
        if lj > m:
            m = lj
    tot = 0.0
    for k in range(K):
        v = w[k] - m
        if v < -LOG_FLOOR:
            v = -LOG_FLOOR
        v = math.exp(v)
        w[k] = v
        tot += v
    e0, e1, e2 = x0 - x_att[0], x1 - x_att[1], x2 - x_att[2]
    v0 = 0.0
    v1 = 0.0
    v2 = 0.0
    for k in range(K):
        g = w[k] / tot
        v0 += g * (x_A[k, 0, 0] * e0 + x_A[k, 0, 1] * e1 + x_A[k, 0, 2] * e2)
        v1 += g * (x_A[k, 1, 0] * e0 + x_A[k, 1, 1] * e1 + x_A[k, 1, 2] * e2)
        v2 += g * (x_A[k, 2, 0] * e0 + x_A[k, 2, 1] * e1 + x_A[k, 2, 2] * e2)
    out[0] = v0
    out[1] = v1
    out[2] = v2
    # ---- orientation: chart point z of q (hemisphere-flipped), zdot, one Euler step in the
    # chart, omega = rotvec(e(z_next) e(z)^-1) / dt
    qx, qy, qz, qw = p[3], p[4], p[5], p[6]
    d = qx * q_att[0] + qy * q_att[1] + qz * q_att[2] + qw * q_att[3]
    u0 = q_basis_t[0, 0] * qx + q_basis_t[0, 1] * qy + q_basis_t[0, 2] * qz + q_basis_t[0, 3] * qw
    u1 = q_basis_t[1, 0] * qx + q_basis_t[1, 1] * qy + q_basis_t[1, 2] * qz + q_basis_t[1, 3] * qw
    u2 = q_basis_t[2, 0] * qx + q_basis_t[2, 1] * qy + q_basis_t[2, 2] * qz + q_basis_t[2, 3] * qw
    if d < 0.0:
        u0, u1, u2, d = -u0, -u1, -u2, -d
    s = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    kz = math.atan2(s, d) / s if s > SMALL_SIN else 1.0 + s * s / 6.0
    zx, zy, zz = kz * u0, kz * u1, kz * u2
    L = q_means.shape[0]
    m = -math.inf
    for k in range(L):
        z0 = zx - q_means[k, 0]
        z1 = zy - q_means[k, 1]
        z2 = zz - q_means[k, 2]
        t0 = q_linv[k, 0, 0] * z0 + q_linv[k, 0, 1] * z1 + q_linv[k, 0, 2] * z2
        t1 = q_linv[k, 1, 0] * z0 + q_linv[k, 1, 1] * z1 + q_linv[k, 1, 2] * z2
        t2 = q_linv[k, 2, 0] * z0 + q_linv[k, 2, 1] * z1 + q_linv[k, 2, 2] * z2
        lj = q_log_norm[k] - 0.5 * (t0 * t0 + t1 * t1 + t2 * t2)
        w[k] = lj
        if lj > m:
            m = lj
    tot = 0.0
    for k in range(L):
        v = math.exp(w[k] - m)
        w[k] = v
        tot += v
    d0 = 0.0
    d1 = 0.0
    d2 = 0.0
    for k in range(L):
        g = w[k] / tot
        d0 += g * (q_A[k, 0, 0] * zx + q_A[k, 0, 1] * zy + q_A[k, 0, 2] * zz)
        d1 += g * (q_A[k, 1, 0] * zx + q_A[k, 1, 1] * zy + q_A[k, 1, 2] * zz)
        d2 += g * (q_A[k, 2, 0] * zx + q_A[k, 2, 1] * zy + q_A[k, 2, 2] * zz)
    nx, ny, nz = zx + dt * d0, zy + dt * d1, zz + dt * d2
    tb = math.sqrt(zx * zx + zy * zy + zz * zz)
    ta = math.sqrt(nx * nx + ny * ny + nz * nz)
    kb = math.sin(tb) / tb if tb > 1e-8 else 1.0 - tb * tb / 6.0
    ka = math.sin(ta) / ta if ta > 1e-8 else 1.0 - ta * ta / 6.0
    bx, by, bz, bw = kb * zx, kb * zy, kb * zz, math.cos(tb)
    ax, ay, az, aw = ka * nx, ka * ny, ka * nz, math.cos(ta)
    # r = a * conj(b) = (bw a_v - aw b_v - a_v x b_v, aw bw + a_v . b_v)
    rx = bw * ax - aw * bx - (ay * bz - az * by)
    ry = bw * ay - aw * by - (az * bx - ax * bz)
    rz = bw * az - aw * bz - (ax * by - ay * bx)
    rw = aw * bw + ax * bx + ay * by + az * bz
    if rw < 0.0:
        rx, ry, rz, rw = -rx, -ry, -rz, -rw
    s = math.sqrt(rx * rx + ry * ry + rz * rz)
    kr = (2.0 * math.atan2(s, rw) / s if s > 1e-8 else 2.0 + s * s / 3.0) / dt
    out[3] = rx * kr
    out[4] = ry * kr
    out[5] = rz * kr


def se3_twist_packed(p, tables, n_x, n_q, out, w):
    """:func:`se3_twist` with its tables in one float64 array (:attr:`PointTables.packed`:
    ``x_means``, ``x_linv``, ``x_log_norm``, ``x_A``, ``x_att``, ``q_means``, ``q_linv``,
    ``q_log_norm``, ``q_A``, ``q_att``, ``q_basis_t`` flattened in this order, then ``dt``)
    for ``n_x`` position and ``n_q`` orientation Gaussians: six arguments to pass instead of
    fifteen (a compiled call's cost is mostly its arguments' type checks and unboxing)."""
    i = 0
    x_means = tables[i : i + 3 * n_x].reshape((n_x, 3))
    i += 3 * n_x
    x_linv = tables[i : i + 9 * n_x].reshape((n_x, 3, 3))
    i += 9 * n_x
    x_log_norm = tables[i : i + n_x]
    i += n_x
    x_A = tables[i : i + 9 * n_x].reshape((n_x, 3, 3))
    i += 9 * n_x
    x_att = tables[i : i + 3]
    i += 3
    q_means = tables[i : i + 3 * n_q].reshape((n_q, 3))
    i += 3 * n_q
    q_linv = tables[i : i + 9 * n_q].reshape((n_q, 3, 3))
    i += 9 * n_q
    q_log_norm = tables[i : i + n_q]
    i += n_q
    q_A = tables[i : i + 9 * n_q].reshape((n_q, 3, 3))
    i += 9 * n_q
    q_att = tables[i : i + 4]
    i += 4
    q_basis_t = tables[i : i + 12].reshape((3, 4))
    i += 12
    se3_twist(
        p, x_means, x_linv, x_log_norm, x_A, x_att,
        q_means, q_linv, q_log_norm, q_A, q_att, q_basis_t, tables[i], out, w,
    )  # fmt: skip


NUMBA = import_numba()
AVAILABLE = False
if NUMBA is not None:
    try:
        se3_twist = NUMBA.njit(cache=True, nogil=True, error_model="numpy")(se3_twist)
        se3_twist_packed = NUMBA.njit(cache=True, nogil=True, error_model="numpy")(
            se3_twist_packed
        )
        AVAILABLE = True
    except Exception as exc:  # noqa: BLE001 - any numba failure: the numpy path, and say so
        import warnings

        warnings.warn(
            f"numba {getattr(NUMBA, '__version__', '?')}: the policy's point kernel is not "
            f"available ({type(exc).__name__}: {exc}); the policy node uses its numpy code",
            RuntimeWarning,
            stacklevel=2,
        )


def _mixture_tables(mixture: Any) -> tuple[NDArray[np.float64], ...]:
    """(means (K, 3), inverse Cholesky factors (K, 3, 3), log normalisers (K,)) of a mixture,
    with the numpy calls of its own tables (equal to them bit for bit)."""
    mu = np.ascontiguousarray(mixture.means, dtype=float)
    chol = np.linalg.cholesky(mixture.covariances)
    logdet = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
    log_norm = np.log(mixture.priors) - 0.5 * logdet - 0.5 * mu.shape[1] * np.log(2 * np.pi)
    return mu, np.ascontiguousarray(np.linalg.inv(chol)), np.ascontiguousarray(log_norm)


@dataclass(frozen=True, eq=False)
class PointTables:
    """The arrays of one :class:`~emp_core.ds.policy.Se3Policy` in :func:`se3_twist`'s layout
    (see its parameters); built by :meth:`of`."""

    x_means: NDArray[np.float64]
    x_linv: NDArray[np.float64]
    x_log_norm: NDArray[np.float64]
    x_A: NDArray[np.float64]
    x_att: NDArray[np.float64]
    q_means: NDArray[np.float64]
    q_linv: NDArray[np.float64]
    q_log_norm: NDArray[np.float64]
    q_A: NDArray[np.float64]
    q_att: NDArray[np.float64]
    q_basis_t: NDArray[np.float64]
    dt: float
    scratch: NDArray[np.float64]
    #: every table above flattened in :func:`se3_twist_packed`'s order, then ``dt``
    packed: NDArray[np.float64] = dataclasses.field(init=False, repr=False)

    def __post_init__(self) -> None:
        parts = [
            self.x_means, self.x_linv, self.x_log_norm, self.x_A, self.x_att,
            self.q_means, self.q_linv, self.q_log_norm, self.q_A, self.q_att, self.q_basis_t,
        ]  # fmt: skip
        flat = np.concatenate([np.ravel(a) for a in parts] + [np.array([self.dt])])
        object.__setattr__(self, "packed", np.ascontiguousarray(flat, dtype=np.float64))

    @classmethod
    def of(cls, policy: Any) -> PointTables:
        """Tables of an ``Se3Policy`` with a 3-D position DS; ValueError otherwise."""
        pos, ori = policy.position, policy.orientation
        x_att = np.ascontiguousarray(pos.attractor, dtype=float)
        q_att = np.ascontiguousarray(ori.attractor, dtype=float)
        if x_att.shape != (3,) or q_att.shape != (4,):
            raise ValueError(
                f"Expected a 3-D position DS and a quaternion DS, got attractors of shapes "
                f"{x_att.shape} and {q_att.shape}"
            )
        xm, xl, xn = _mixture_tables(pos.mixture)
        qm, ql, qn = _mixture_tables(ori.mixture)
        return cls(
            x_means=xm,
            x_linv=xl,
            x_log_norm=xn,
            x_A=np.ascontiguousarray(pos.A, dtype=float),
            x_att=x_att,
            q_means=qm,
            q_linv=ql,
            q_log_norm=qn,
            q_A=np.ascontiguousarray(ori.A, dtype=float),
            q_att=q_att,
            q_basis_t=np.ascontiguousarray(tangent_basis_impl(q_att).T),
            dt=float(policy.orientation_dt),
            scratch=np.empty(max(xm.shape[0], qm.shape[0])),
        )

    def twist_into(self, pose: NDArray[np.float64], out: NDArray[np.float64]) -> None:
        """:func:`se3_twist` of these tables at ``pose`` (7,) (unit quaternion) into ``out`` (6,)."""
        se3_twist_packed(
            pose, self.packed, self.x_means.shape[0], self.q_means.shape[0], out, self.scratch
        )


_TABLES: weakref.WeakKeyDictionary[Any, PointTables] = weakref.WeakKeyDictionary()
# the last policy served and its tables: a control loop serves one policy for many ticks, and
# a WeakKeyDictionary look-up makes a weak reference each time (the policy is not kept alive)
_last: tuple[weakref.ref[Any], PointTables] | None = None


def twist_into(policy: Any, pose: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    """The twist (v [m/s], omega [rad/s], base frame) of ``policy`` (an ``Se3Policy``) at the
    pose (7,) = (x, y, z, qx, qy, qz, qw) (float64, unit quaternion, unchecked) into ``out``
    (6,): compiled when :data:`AVAILABLE`, else ``policy._velocity``. The policy's tables are
    built at its first call (tens of microseconds) and kept while the policy lives."""
    if not AVAILABLE:
        v, w = policy._velocity(pose)
        out[:3] = v
        out[3:] = w
        return
    global _last
    last = _last
    if last is not None and last[0]() is policy:
        tables = last[1]
    else:
        known = _TABLES.get(policy)
        tables = PointTables.of(policy) if known is None else known
        if known is None:
            _TABLES[policy] = tables
        _last = (weakref.ref(policy), tables)
    tables.twist_into(pose, out)


_warm = False


def warm_up() -> None:
    """Compile (or load from the disk cache) :func:`se3_twist_packed` now, once per process
    (the first call otherwise takes 0.3-3 s, too long for a control tick)."""
    global _warm
    if _warm or not AVAILABLE:
        return
    eye = np.eye(3)[None]
    one = np.zeros(1)
    z3 = np.zeros((1, 3))
    q_att = np.array([0.0, 0.0, 0.0, 1.0])
    tables = PointTables(
        x_means=z3, x_linv=eye, x_log_norm=one, x_A=-eye, x_att=np.zeros(3),
        q_means=z3, q_linv=eye, q_log_norm=one, q_A=-eye, q_att=q_att,
        q_basis_t=np.ascontiguousarray(tangent_basis_impl(q_att).T), dt=0.01,
        scratch=np.empty(1),
    )  # fmt: skip
    tables.twist_into(np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]), np.empty(6))
    _warm = True

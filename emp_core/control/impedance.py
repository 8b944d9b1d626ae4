"""Passive DS impedance control (Kronander & Billard, IEEE RA-L 2016), pure numpy.

Notation (all Cartesian quantities in the robot base frame ``fr3_link0``):

* x (3,) [m] TCP position, v = dx/dt (3,) [m/s], w (3,) [rad/s] TCP angular velocity;
* f(x) (3,) [m/s] and w_d (3,) [rad/s]: the desired twist handed down by a dynamical system;
* J (6, 7) TCP Jacobian in ``LOCAL_WORLD_ALIGNED`` ([v; w] = J dq), M (7, 7) joint mass matrix,
  n (7,) = C(q, dq) dq + g(q), g (7,) gravity torque, all from the rigid-body model.

Linear part (the passive DS controller of the paper)::

    F = -D(x) (v - f(x)),   D = Q diag(l1, l2, l3) Q^T,

with the first column of Q along f (damping ``l1`` against errors along the motion, ``l2``, ``l3``
across it). The basis is undefined when |f| -> 0; :func:`ds_damping_matrix` blends towards the
previous basis (or isotropic damping ``l1 I`` when there is none) below a speed threshold, so D is
continuous and never NaN. Angular part: ``Mw = -D_w (w - w_d)``.

The DS impedance only damps velocity errors, so it does not correct position drift by itself; a
converging DS does. To *hold* a pose (e.g. when the twist stream stops) the controller adds a weak
Cartesian spring towards a latched pose: ``F = -D_h v + K_x (x_hold - x)``,
``Mw = -D_w w + K_w rotvec(q_hold q^-1)`` (errors clipped to ``hold_max_error`` /
``hold_max_angle``), with the isotropic brake ``D_h = hold_damping I`` in place of D(x).

Joint torque::

    tau = n + J^T [F; Mw] + N (K_n (q_posture - q) - D_n dq) + tau_limits(q)

with N the null-space torque projector (dynamically consistent, ``N = I - J^T Jbar^T`` with
``Jbar = M^-1 J^T (J M^-1 J^T)^-1``, or the simple pseudo-inverse one), and ``tau_limits`` a spring
pushing joints away from ``margin`` of their limits.

Guards and limits, in this order, on ``u = tau - g``, the torque on top of gravity compensation
(what libfranka's torque interface takes: ``franka::Torques`` are "desired joint-level torques
without gravity and friction"):

1. velocity guard: a joint within ``joint_velocity_margin`` of its velocity limit ``dq_max`` gets
   the part of ``u_i`` that drives it further (``u_i dq_i > 0``) scaled by
   ``s = (dq_max - |dq_i|) / margin`` (0 at the limit), and a brake
   ``-joint_velocity_damping (|dq_i| - (dq_max - margin)) sign(dq_i)``;
2. rate limit: ``|u_k - u_{k-1}| <= torque_rate_limit * control_period`` per joint and command
   (libfranka's *necessary* condition on the commanded torque rate, ``dtau_max`` = 1000 N m/s);
3. magnitude limit: ``|g + u| <= torque_limits`` (the joint torque) and, without gravity
   compensation, also ``|u| <= torque_limits`` (libfranka's recommended ``|tau_d| < tau_max``);
   where g(q) moved the bounds beyond one rate step from the last command, the rate limit wins.

The command sent is ``g + u`` with ``gravity_compensation`` (a simulator or an effort interface
that applies what it is given) and ``u`` without it (libfranka / franka_ros2 add gravity
themselves). Either way the rate limit is on ``u``: without gravity compensation that is exactly the
command, so consecutive commands never differ by more than the step; with it the command also
carries the change of g(q) between states (|dg/dq dq|, tens of N m/s), as libfranka's own
gravity would.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray
from scipy.linalg.lapack import dposv as _dposv

from emp_core._validate import positive
from emp_core.control import impedance_kernel as _kernel
from emp_core.control import tick_kernel as _tick
from emp_core.control._arrays import check_matrix, check_vector
from emp_core.control.damping import (
    basis_from_columns,
    damping_basis,
    ds_damping_lists,
    ds_damping_matrix,
)
from emp_core.control.impedance_fused import FusedTick
from emp_core.exceptions import InvalidInputError

__all__ = [
    "ImpedanceGains",
    "ImpedanceCommand",
    "PassiveDsImpedance",
    "damping_basis",
    "ds_damping_matrix",
    "nullspace_projector",
    "saturate_torque",
    "limit_torque_rate",
    "joint_limit_torque",
    "pose_error_wrench",
]

_PROJECTORS = ("dynamic", "pseudoinverse")


# --------------------------------------------------------------------------- projector, limits
def nullspace_projector(
    jacobian: npt.ArrayLike,
    mass: npt.ArrayLike | None = None,
    *,
    regularization: float = 1e-6,
) -> NDArray[np.float64]:
    """Null-space torque projector N (n, n): ``J Jbar^T``-free torques ``tau = N tau0``.

    ``N = I - J^T Jbar^T``. With ``mass`` (dynamically consistent): ``Jbar = M^-1 J^T Lambda``,
    ``Lambda = (J M^-1 J^T + eps I)^-1``; then N tau0 causes no task-space acceleration. Without
    ``mass``: ``Jbar = J^T (J J^T + eps I)^-1`` (pseudo-inverse).

    Parameters
    ----------
    jacobian : array-like, shape (m, n)
        Task Jacobian (m <= n).
    mass : array-like, shape (n, n), optional
        Joint mass matrix (symmetric positive definite).
    regularization : float
        eps >= 0, damped inverse near singular configurations.
    """
    J = np.array(jacobian, dtype=float)
    if J.ndim != 2 or J.shape[0] > J.shape[1] or not np.all(np.isfinite(J)):
        raise InvalidInputError(
            f"Expected a finite jacobian with shape (m, n), m <= n, got {J.shape}"
        )
    M = None if mass is None else check_matrix(mass, (J.shape[1], J.shape[1]), "mass")
    eps = positive(regularization, "regularization", allow_zero=True)
    return _nullspace_impl(J, M, eps)


def _nullspace_impl(
    J: NDArray[np.float64], M: NDArray[np.float64] | None, eps: float
) -> NDArray[np.float64]:
    m, n = J.shape
    if M is None:
        Jbar = np.linalg.solve(J @ J.T + eps * np.eye(m), J).T
    else:
        MinvJt = np.linalg.solve(M, J.T)
        Jbar = np.linalg.solve(J @ MinvJt + eps * np.eye(m), MinvJt.T).T
    return np.eye(n) - J.T @ Jbar.T


def _nullspace_torque(
    tau0: NDArray[np.float64], J: NDArray[np.float64], Minv: NDArray[np.float64] | None, eps: float
) -> NDArray[np.float64]:
    """N tau0 without forming N: ``tau0 - J^T Lambda J M^-1 tau0`` (or the pseudo-inverse form)."""
    if Minv is None:
        A = J @ J.T
        b = J @ tau0
    else:
        MinvJt = Minv @ J.T
        A = J @ MinvJt
        b = MinvJt.T @ tau0
    A.flat[:: A.shape[0] + 1] += eps
    # A is symmetric positive definite (eps > 0 or J full rank): Cholesky solve straight through
    # LAPACK (~1 us) instead of np.linalg.solve (~7 us of Python-side checks for a 6x6).
    _, x, info = _dposv(A, b)
    if info != 0:
        x = np.linalg.lstsq(A, b, rcond=None)[0]  # singular without regularisation
    return tau0 - J.T @ x


def saturate_torque(tau: npt.ArrayLike, limits: npt.ArrayLike) -> tuple[NDArray[np.float64], int]:
    """Clip tau (n,) [N m] to [-limits, limits]; returns (clipped copy, clipped joint count)."""
    t = check_vector(tau, np.size(tau), "tau")
    lim = check_vector(limits, t.shape[0], "limits")
    if np.any(lim < 0.0):
        raise InvalidInputError(f"Expected non-negative torque limits, got {lim}")
    out = np.clip(t, -lim, lim)
    return out, int(np.count_nonzero(out != t))


def limit_torque_rate(
    tau: npt.ArrayLike, tau_previous: npt.ArrayLike, max_rate: float, dt: float
) -> tuple[NDArray[np.float64], int]:
    """Limit |tau - tau_previous| to max_rate * dt per joint.

    Parameters
    ----------
    tau, tau_previous : array-like, shape (n,)
        [N m].
    max_rate : float
        [N m / s], > 0.
    dt : float
        Control period [s], > 0.

    Returns
    -------
    (limited copy (n,), number of limited joints)
    """
    t = check_vector(tau, np.size(tau), "tau")
    p = check_vector(tau_previous, t.shape[0], "tau_previous")
    step = positive(max_rate, "max_rate") * positive(dt, "dt")
    out = np.clip(t, p - step, p + step)
    return out, int(np.count_nonzero(out != t))


def joint_limit_torque(
    q: npt.ArrayLike,
    q_lower: npt.ArrayLike,
    q_upper: npt.ArrayLike,
    *,
    margin: float,
    stiffness: float,
) -> NDArray[np.float64]:
    """Repulsive spring torque (n,) [N m], zero farther than ``margin`` [rad] from every limit.

    ``tau_i = stiffness * (q_lower_i + margin - q_i)`` inside the lower band, and
    ``-stiffness * (q_i - q_upper_i + margin)`` inside the upper band ([N m / rad]).
    """
    qa = check_vector(q, np.size(q), "q")
    lo = check_vector(q_lower, qa.shape[0], "q_lower")
    hi = check_vector(q_upper, qa.shape[0], "q_upper")
    if np.any(hi <= lo):
        raise InvalidInputError("Expected q_upper > q_lower")
    return _joint_limit_impl(
        qa,
        lo,
        hi,
        positive(margin, "margin", allow_zero=True),
        positive(stiffness, "stiffness", allow_zero=True),
    )


def _joint_limit_impl(q, lo, hi, margin: float, k: float) -> NDArray[np.float64]:
    below = np.maximum(lo + margin - q, 0.0)
    above = np.maximum(q - hi + margin, 0.0)
    return k * (below - above)


def pose_error_wrench(
    position: npt.ArrayLike,
    quaternion: npt.ArrayLike,
    position_ref: npt.ArrayLike,
    quaternion_ref: npt.ArrayLike,
    *,
    linear_stiffness: float,
    angular_stiffness: float,
    max_error: float = np.inf,
    max_angle: float = np.inf,
) -> NDArray[np.float64]:
    """Spring wrench (6,) = (F [N], M [N m]) in the base frame pulling the pose to the reference.

    ``F = K_x clip(x_ref - x)``, ``M = K_w clip(rotvec(q_ref q^-1))``; quaternions (x, y, z, w)
    (sign-invariant), errors clipped to ``max_error`` [m] / ``max_angle`` [rad] in norm.
    """
    x = check_vector(position, 3, "position")
    xr = check_vector(position_ref, 3, "position_ref")
    qc = check_vector(quaternion, 4, "quaternion")
    qr = check_vector(quaternion_ref, 4, "quaternion_ref")
    if abs(np.linalg.norm(qc) - 1.0) > 1e-6 or abs(np.linalg.norm(qr) - 1.0) > 1e-6:
        raise InvalidInputError("Expected unit quaternions (x, y, z, w)")
    return _pose_error_wrench_impl(
        x,
        qc,
        xr,
        qr,
        positive(linear_stiffness, "linear_stiffness", allow_zero=True),
        positive(angular_stiffness, "angular_stiffness", allow_zero=True),
        positive(max_error, "max_error", allow_inf=True),
        positive(max_angle, "max_angle", allow_inf=True),
    )


def _quat_rotvec_error(q: NDArray[np.float64], qr: NDArray[np.float64]) -> NDArray[np.float64]:
    """rotvec(qr q^-1) (3,) [rad], base frame; xyzw quaternions, shortest rotation."""
    x1, y1, z1, w1 = qr.tolist()
    x2, y2, z2, w2 = q.tolist()
    x2, y2, z2 = -x2, -y2, -z2
    ex = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
    ey = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
    ez = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    ew = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    if ew < 0.0:
        ex, ey, ez, ew = -ex, -ey, -ez, -ew
    s = math.sqrt(ex * ex + ey * ey + ez * ez)
    k = 2.0 if s < 1e-9 else 2.0 * math.atan2(s, min(ew, 1.0)) / s
    return np.array([k * ex, k * ey, k * ez])


def _clip_norm(v: NDArray[np.float64], limit: float) -> NDArray[np.float64]:
    n = float(np.sqrt(v @ v))
    return v * (limit / n) if n > limit else v


def _pose_error_wrench_impl(x, qc, xr, qr, k_lin, k_ang, max_err, max_ang) -> NDArray[np.float64]:
    out = np.empty(6)
    out[:3] = k_lin * _clip_norm(xr - x, max_err)
    out[3:] = k_ang * _clip_norm(_quat_rotvec_error(qc, qr), max_ang)
    return out


# --------------------------------------------------------------------------- controller
def _frozen(x: npt.ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    arr = check_vector(x, n, name)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class ImpedanceGains:
    """Gains and limits of :class:`PassiveDsImpedance` (SI units, base frame).

    Attributes
    ----------
    linear_damping : (3,) [N s/m]
        (l1, l2, l3): along the desired velocity, then across it.
    angular_damping : float [N m s/rad]
        Isotropic damping on (w - w_d).
    speed_threshold : float [m/s]
        Below |f| = speed_threshold the damping basis blends to the previous one.
    hold_damping : float [N s/m]
        Isotropic linear damping in hold mode (replaces the DS damping; a brake: an arm
        moving at v stops within about m v / hold_damping of where the hold began).
    hold_linear_stiffness, hold_angular_stiffness : float [N/m], [N m/rad]
        Spring to the latched pose in hold mode.
    hold_max_error, hold_max_angle : float [m], [rad]
        Clip of the hold spring's error (bounds the hold wrench).
    nullspace_stiffness, nullspace_damping : float [N m/rad], [N m s/rad]
        Joint-space posture spring/damper, projected into the task null space.
    posture : (7,) [rad]
        Null-space posture target.
    projector : {"dynamic", "pseudoinverse"}
        Null-space projector (dynamically consistent, or J^+ based).
    joint_limit_margin, joint_limit_stiffness : float [rad], [N m/rad]
        Repulsive spring inside ``margin`` of a joint limit (0 stiffness disables it).
    q_lower, q_upper : (7,) [rad]
        Joint limits used by the repulsive spring.
    torque_limits : (7,) [N m]
        Magnitude limit of the joint torque (and, without gravity compensation, of the command).
    torque_rate_limit : float [N m/s]
        Rate limit of the torque on top of gravity compensation, ``u = tau - g``, per command.
    gravity_compensation : bool
        True: the command includes g(q) (simulator); False: it excludes it (libfranka adds it).
    joint_velocity_limits : (7,) [rad/s] or None
        ``dq_max`` of the velocity guard; None disables it.
    joint_velocity_margin : float [rad/s]
        Width of the band below ``dq_max`` where the guard acts (< min dq_max).
    joint_velocity_damping : float [N m s/rad]
        Brake of the guard per rad/s inside the band.
    control_period : float [s]
        Nominal tick period used by the rate limit.
    regularization : float
        Damping of the inverses in the null-space projector.
    """

    linear_damping: NDArray[np.float64]
    angular_damping: float
    posture: NDArray[np.float64]
    q_lower: NDArray[np.float64]
    q_upper: NDArray[np.float64]
    torque_limits: NDArray[np.float64]
    speed_threshold: float = 0.01
    hold_damping: float = 300.0
    hold_linear_stiffness: float = 300.0
    hold_angular_stiffness: float = 10.0
    hold_max_error: float = 0.05
    hold_max_angle: float = 0.5
    nullspace_stiffness: float = 10.0
    nullspace_damping: float = 2.0
    projector: str = "dynamic"
    joint_limit_margin: float = 0.1
    joint_limit_stiffness: float = 20.0
    torque_rate_limit: float = 1000.0
    control_period: float = 0.001
    regularization: float = 1e-6
    gravity_compensation: bool = True
    joint_velocity_limits: NDArray[np.float64] | None = None
    joint_velocity_margin: float = 0.5
    joint_velocity_damping: float = 10.0
    _lam_t: tuple = field(init=False, repr=False, compare=False)
    _neg_limits: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _hold_D: list = field(init=False, repr=False, compare=False)
    _jl_lo: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _jl_hi: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _dq_soft: NDArray[np.float64] | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        lam = _frozen(self.linear_damping, 3, "linear_damping")
        if np.any(lam <= 0.0):
            raise InvalidInputError(f"Expected positive linear_damping, got {lam}")
        set_(self, "linear_damping", lam)
        set_(self, "_lam_t", tuple(lam.tolist()))
        set_(self, "posture", _frozen(self.posture, 7, "posture"))
        set_(self, "q_lower", _frozen(self.q_lower, 7, "q_lower"))
        set_(self, "q_upper", _frozen(self.q_upper, 7, "q_upper"))
        if np.any(self.q_upper <= self.q_lower):
            raise InvalidInputError("Expected q_upper > q_lower")
        tl = _frozen(self.torque_limits, 7, "torque_limits")
        if np.any(tl <= 0.0):
            raise InvalidInputError(f"Expected positive torque_limits, got {tl}")
        set_(self, "torque_limits", tl)
        set_(self, "_neg_limits", _frozen(-tl, 7, "torque_limits"))
        set_(self, "angular_damping", positive(self.angular_damping, "angular_damping"))
        for name in (
            "speed_threshold",
            "hold_damping",
            "hold_max_error",
            "hold_max_angle",
            "torque_rate_limit",
            "control_period",
        ):
            set_(self, name, positive(getattr(self, name), name))
        for name in (
            "hold_linear_stiffness",
            "hold_angular_stiffness",
            "nullspace_stiffness",
            "nullspace_damping",
            "joint_limit_margin",
            "joint_limit_stiffness",
            "regularization",
        ):
            set_(self, name, positive(getattr(self, name), name, allow_zero=True))
        hd = self.hold_damping
        set_(self, "_hold_D", [[hd, 0.0, 0.0], [0.0, hd, 0.0], [0.0, 0.0, hd]])
        if 2.0 * self.joint_limit_margin >= float(np.min(self.q_upper - self.q_lower)):
            raise InvalidInputError(
                "Expected joint_limit_margin < half the smallest joint range, "
                f"got {self.joint_limit_margin}"
            )
        set_(self, "_jl_lo", _frozen(self.q_lower + self.joint_limit_margin, 7, "q_lower"))
        set_(self, "_jl_hi", _frozen(self.q_upper - self.joint_limit_margin, 7, "q_upper"))
        if self.projector not in _PROJECTORS:
            raise InvalidInputError(f"Expected projector in {_PROJECTORS}, got {self.projector!r}")
        if not isinstance(self.gravity_compensation, (bool, np.bool_)):
            raise InvalidInputError(
                f"Expected gravity_compensation True or False, got {self.gravity_compensation!r}"
            )
        set_(self, "gravity_compensation", bool(self.gravity_compensation))
        margin = positive(self.joint_velocity_margin, "joint_velocity_margin")
        set_(self, "joint_velocity_margin", margin)
        set_(
            self,
            "joint_velocity_damping",
            positive(self.joint_velocity_damping, "joint_velocity_damping", allow_zero=True),
        )
        soft = None
        if self.joint_velocity_limits is not None:
            dq_max = _frozen(self.joint_velocity_limits, 7, "joint_velocity_limits")
            if np.any(dq_max <= margin):
                raise InvalidInputError(
                    f"Expected joint_velocity_limits > joint_velocity_margin ({margin} rad/s), "
                    f"got {dq_max}"
                )
            set_(self, "joint_velocity_limits", dq_max)
            soft = _frozen(dq_max - margin, 7, "joint_velocity_limits")
        set_(self, "_dq_soft", soft)


@dataclass(frozen=True)
class ImpedanceCommand:
    """One tick's output of :class:`PassiveDsImpedance`.

    Attributes
    ----------
    torque : (7,) [N m]
        The command to send, within the limits: the joint torque g + u with
        ``gravity_compensation``, the torque on top of gravity u without it.
    wrench : (6,) [N, N m]
        Task wrench (F, Mw) in the base frame before mapping to joints.
    saturated : int
        Joints clipped by the magnitude limit this tick.
    rate_limited : int
        Joints clipped by the rate limit this tick.
    velocity_limited : int
        Joints inside the velocity guard's band this tick.
    """

    torque: NDArray[np.float64]
    wrench: NDArray[np.float64]
    saturated: int
    rate_limited: int
    velocity_limited: int = 0


class PassiveDsImpedance(FusedTick):
    """Stateful passive DS impedance controller (state: damping basis, last command).

    Parameters
    ----------
    gains : ImpedanceGains

    Notes
    -----
    Call :meth:`step` once per control tick with the model terms at the measured (q, dq). The
    controller remembers the damping basis (for |f| -> 0) and the last command (rate limit);
    :meth:`reset` forgets both. Changing gains: assign a new :class:`ImpedanceGains` to
    :attr:`gains` (the state is kept). With ``compiled`` (default) and numba available, a tick's
    law after the damping matrix runs as one compiled function
    (:mod:`emp_core.control.impedance_kernel`); the numpy code is its reference (equal to
    rounding, tested) and the fallback. The whole tick with the arm's terms as one compiled
    call: :class:`emp_core.control.impedance_fused.FusedTick`.
    """

    def __init__(self, gains: ImpedanceGains, *, compiled: bool = True) -> None:
        if not isinstance(gains, ImpedanceGains):
            raise InvalidInputError(f"Expected ImpedanceGains, got {type(gains).__name__}")
        #: the law runs as :func:`emp_core.control.impedance_kernel.impedance_tick` (numba;
        #: the same formulas as the numpy code here, to ~1e-12) when available and not
        #: switched off with ``compiled=False``
        self.compiled = bool(compiled) and _kernel.AVAILABLE
        if self.compiled:
            _kernel.warm_up()
            _tick.warm_up()  # the fused tick too: its first call would load (or compile) it
        self.gains = gains
        self._basis_cols = None  # damping basis columns as float tuples, None = not yet defined
        self._last_cmd = np.zeros(7)  # torque on top of gravity sent last tick [N m]

    @property
    def gains(self) -> ImpedanceGains:
        """The gains (assign new ones to change them; the state is kept)."""
        return self._gains

    @gains.setter
    def gains(self, gains: ImpedanceGains) -> None:
        if not isinstance(gains, ImpedanceGains):
            raise InvalidInputError(f"Expected ImpedanceGains, got {type(gains).__name__}")
        self._gains = gains
        gn = gains
        soft = gn._dq_soft if gn._dq_soft is not None else np.full(7, -1.0)
        # the kernel's constant arguments, in its order after (..., twist, D)
        self._kernel_rest = (
            np.array(gn.posture, dtype=float), float(gn.nullspace_stiffness),
            float(gn.nullspace_damping), gn.projector == "dynamic", float(gn.regularization),
            float(gn.joint_limit_stiffness), np.array(gn._jl_lo, dtype=float),
            np.array(gn._jl_hi, dtype=float), np.array(soft, dtype=float),
            float(gn.joint_velocity_margin), float(gn.joint_velocity_damping),
        )  # fmt: skip
        self._kernel_step = float(gn.torque_rate_limit * gn.control_period)
        self._kernel_limits = np.array(gn.torque_limits, dtype=float)
        r = self._kernel_rest  # the same constants packed for the fused tick (tick_kernel)
        self._law7 = np.array([r[0], r[6], r[7], r[8], self._kernel_limits])
        self._law_s = np.array([gn.angular_damping, *r[1:6], *r[9:], self._kernel_step,
                                gn.gravity_compensation], dtype=float)  # fmt: skip
        self._hold_gains = np.array([gn.hold_linear_stiffness, gn.hold_angular_stiffness,
                                     gn.hold_max_error, gn.hold_max_angle])  # fmt: skip
        self._D = np.zeros((3, 3))
        self._damp_key = None  # (f, basis) whose tracking damping _D holds (step_fused)
        self._no_extra = np.zeros(6)
        self._no_hold = np.zeros(7)

    @property
    def basis(self) -> NDArray[np.float64] | None:
        """Current damping basis (3, 3) (columns e1, e2, e3), or None before the first motion."""
        return None if self._basis_cols is None else basis_from_columns(self._basis_cols)

    def reset(self) -> None:
        """Forget the damping basis and the last command (next rate limit starts from 0)."""
        self._basis_cols = None
        self._damp_key = None
        self._last_cmd = np.zeros(7)

    def note_sent(self, torque: npt.ArrayLike, gravity: npt.ArrayLike) -> None:
        """Tell the rate limiter what was actually sent [N m], (7,).

        ``torque`` is the command as sent (gravity included iff ``gains.gravity_compensation``),
        ``gravity`` g(q) at the state it answered.
        """
        t = check_vector(torque, 7, "torque")
        g = check_vector(gravity, 7, "gravity")
        self._last_cmd = t - g if self.gains.gravity_compensation else t

    def fallback(self, gravity: npt.ArrayLike) -> NDArray[np.float64]:
        """Gravity compensation only (u -> 0), through the rate and magnitude limits.

        For a tick without a usable state or control law: the command moves from the last one
        towards pure gravity compensation at most one rate-limit step per call (a jump would break
        libfranka's torque-rate condition). Returns the command (7,) [N m] and remembers it.
        """
        g = check_vector(gravity, 7, "gravity")
        return self._limit(np.zeros(7), g)[0]

    def _limit(self, cmd, g):
        """Rate then magnitude limit of u = cmd (7,) at gravity g: (command, n_rate, n_sat)."""
        gn = self.gains
        last = self._last_cmd
        step = gn.torque_rate_limit * gn.control_period
        cmd_rl = np.minimum(np.maximum(cmd, last - step), last + step)
        n_rate = int(np.count_nonzero(cmd_rl != cmd))
        if gn.gravity_compensation:
            total = g + cmd_rl
            out = np.minimum(np.maximum(total, gn._neg_limits), gn.torque_limits)
            n_sat = int(np.count_nonzero(out != total))
            u = out - g
        else:  # libfranka adds g itself: |g + u| and |u| within the limits (|u| first if
            # |g| alone exceeds a limit, where no command meets both)
            lim = gn.torque_limits
            u = np.minimum(np.maximum(cmd_rl, gn._neg_limits - g), lim - g)
            out = u = np.minimum(np.maximum(u, gn._neg_limits), lim)
            n_sat = int(np.count_nonzero(out != cmd_rl))
        # The magnitude bounds move with g; where that put them beyond one step from the last
        # command the rate wins (libfranka aborts on the rate; |tau_d| < tau_max is advisory).
        u_rl = np.minimum(np.maximum(u, last - step), last + step)
        if (u_rl != u).any():
            u = u_rl
            out = g + u if gn.gravity_compensation else u
        if math.isfinite(float(u @ u)):  # a non-finite u is never the rate limit's reference
            self._last_cmd = u
        return out, n_rate, n_sat

    def step(
        self,
        *,
        q: npt.ArrayLike,
        dq: npt.ArrayLike,
        position: npt.ArrayLike,
        quaternion: npt.ArrayLike,
        jacobian: npt.ArrayLike,
        mass_inverse: npt.ArrayLike,
        nonlinear: npt.ArrayLike,
        gravity: npt.ArrayLike,
        desired_twist: npt.ArrayLike,
        hold_pose: npt.ArrayLike | None = None,
    ) -> ImpedanceCommand:
        """One control tick (checked inputs).

        Parameters
        ----------
        q, dq : (7,) [rad], [rad/s]
            Measured joint state.
        position : (3,) [m], quaternion : (4,) (x, y, z, w)
            Measured TCP pose in the base frame.
        jacobian : (6, 7)
            TCP Jacobian, ``LOCAL_WORLD_ALIGNED`` (linear rows first).
        mass_inverse : (7, 7)
            M(q)^-1 [1 / (kg m^2)].
        nonlinear, gravity : (7,) [N m]
            C(q, dq) dq + g(q) and g(q).
        desired_twist : (6,)
            (f [m/s], w_d [rad/s]) in the base frame.
        hold_pose : (7,), optional
            (x, y, z, qx, qy, qz, qw) to hold with the weak spring (hold mode), base frame.

        Returns
        -------
        ImpedanceCommand
        """
        x = check_vector(position, 3, "position")
        quat = check_vector(quaternion, 4, "quaternion")
        if abs(np.linalg.norm(quat) - 1.0) > 1e-6:
            raise InvalidInputError("Expected a unit quaternion (x, y, z, w)")
        hp = None
        if hold_pose is not None:
            hp = check_vector(hold_pose, 7, "hold_pose")
            n = np.linalg.norm(hp[3:])
            if n < 1e-9:
                raise InvalidInputError("Expected a non-zero hold_pose quaternion")
            hp[3:] /= n
        return self.step_unchecked(
            check_vector(q, 7, "q"),
            check_vector(dq, 7, "dq"),
            x,
            quat,
            check_matrix(jacobian, (6, 7), "jacobian"),
            check_matrix(mass_inverse, (7, 7), "mass_inverse"),
            check_vector(nonlinear, 7, "nonlinear"),
            check_vector(gravity, 7, "gravity"),
            check_vector(desired_twist, 6, "desired_twist"),
            hp,
        )

    def step_unchecked(self, q, dq, position, quaternion, J, Minv, nle, g, twist_des, hold_pose):
        """:meth:`step` without input checks (finite float64 arrays of the documented shapes)."""
        if self.compiled:
            cmd = self._step_compiled(q, dq, position, quaternion, J, Minv, nle, g, twist_des, hold_pose)
            if cmd is not None:
                return cmd
        return self._step_numpy(q, dq, position, quaternion, J, Minv, nle, g, twist_des, hold_pose)

    def _step_compiled(self, q, dq, position, quaternion, J, Minv, nle, g, twist_des, hold_pose):
        """The law through the compiled kernel; None (state untouched) when its null-space
        system was not positive definite (the numpy code then solves it by least squares)."""
        gn = self._gains
        if hold_pose is None:
            Dl, basis = ds_damping_lists(
                twist_des[:3].tolist(), gn._lam_t, self._basis_cols, gn.speed_threshold
            )
            extra = self._no_extra
        else:
            Dl, basis = gn._hold_D, self._basis_cols
            extra = _pose_error_wrench_impl(
                position,
                quaternion,
                hold_pose[:3],
                hold_pose[3:],
                gn.hold_linear_stiffness,
                gn.hold_angular_stiffness,
                gn.hold_max_error,
                gn.hold_max_angle,
            )
        D = self._D
        self._damp_key = None  # D is overwritten here
        D[0, 0], D[0, 1], D[0, 2] = Dl[0]
        D[1, 0], D[1, 1], D[1, 2] = Dl[1]
        D[2, 0], D[2, 1], D[2, 2] = Dl[2]
        out, wrench, u = np.empty(7), np.empty(6), np.empty(7)
        n_rate, n_sat, n_vel, ok = _kernel.impedance_tick(
            q, dq, J, Minv, nle, g, twist_des, D, gn.angular_damping, extra,
            *self._kernel_rest, self._last_cmd, self._kernel_step, gn.gravity_compensation,
            self._kernel_limits, out, wrench, u,
        )  # fmt: skip
        if not ok:
            return None
        self._basis_cols = basis
        if math.isfinite(float(u @ u)):  # a non-finite u is never the rate limit's reference
            self._last_cmd = u
        return ImpedanceCommand(
            torque=out, wrench=wrench, saturated=n_sat, rate_limited=n_rate, velocity_limited=n_vel
        )

    def _step_numpy(self, q, dq, position, quaternion, J, Minv, nle, g, twist_des, hold_pose):
        """:meth:`step_unchecked` in numpy (the reference of the compiled kernel)."""
        gn = self.gains
        err = (twist_des - J @ dq).tolist()  # (f - v, w_d - w)
        if hold_pose is None:
            D, self._basis_cols = ds_damping_lists(
                twist_des[:3].tolist(), gn._lam_t, self._basis_cols, gn.speed_threshold
            )
        else:  # hold: isotropic brake (the DS basis is kept for when tracking resumes)
            D = gn._hold_D
        ex, ey, ez = err[0], err[1], err[2]
        kw = gn.angular_damping
        wrench = np.array(
            [
                D[0][0] * ex + D[0][1] * ey + D[0][2] * ez,
                D[1][0] * ex + D[1][1] * ey + D[1][2] * ez,
                D[2][0] * ex + D[2][1] * ey + D[2][2] * ez,
                kw * err[3],
                kw * err[4],
                kw * err[5],
            ]
        )
        if hold_pose is not None:
            wrench += _pose_error_wrench_impl(
                position,
                quaternion,
                hold_pose[:3],
                hold_pose[3:],
                gn.hold_linear_stiffness,
                gn.hold_angular_stiffness,
                gn.hold_max_error,
                gn.hold_max_angle,
            )
        tau = nle + J.T @ wrench
        if gn.nullspace_stiffness > 0.0 or gn.nullspace_damping > 0.0:
            tau0 = gn.nullspace_stiffness * (gn.posture - q) - gn.nullspace_damping * dq
            tau += _nullspace_torque(
                tau0, J, Minv if gn.projector == "dynamic" else None, gn.regularization
            )
        if gn.joint_limit_stiffness > 0.0:
            # = _joint_limit_impl: distance into the band is clip(q, inner bounds) - q.
            tau += gn.joint_limit_stiffness * (np.minimum(np.maximum(q, gn._jl_lo), gn._jl_hi) - q)
        # Guards and limits on u = tau - g, the torque above gravity (Franka semantics).
        cmd = tau - g
        n_vel = 0
        soft = gn._dq_soft
        if soft is not None:
            over = np.abs(dq) - soft  # > 0: inside the band below dq_max
            if over.max() > 0.0:
                inside = over > 0.0
                n_vel = int(np.count_nonzero(inside))
                scale = np.clip(1.0 - over / gn.joint_velocity_margin, 0.0, 1.0)
                driving = inside & (cmd * dq > 0.0)
                cmd = np.where(driving, cmd * scale, cmd)
                cmd -= gn.joint_velocity_damping * np.maximum(over, 0.0) * np.sign(dq)
        out, n_rate, n_sat = self._limit(cmd, g)
        return ImpedanceCommand(
            torque=out, wrench=wrench, saturated=n_sat, rate_limited=n_rate, velocity_limited=n_vel
        )

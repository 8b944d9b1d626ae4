"""The rigid-body terms of a 7-joint serial arm as one compiled function (optional: numba).

:meth:`emp_core.robot.model.RobotModel.terms_unchecked` asks pinocchio for the TCP pose, the
TCP Jacobian, C(q, dq) dq + g(q), g(q) and M(q)^-1 in six Python calls, each converting its
result to numpy: ~100 us per controller tick on a shared 2-core machine, for a few thousand
flops. :func:`arm_terms` computes the same quantities in one call from the model's constant
parameters (read once from pinocchio by :func:`chain_parameters`):

* forward kinematics, all in the base frame: joint k's frame ``o_R_k`` (3, 3), ``o_p_k`` (3,)
  ``= o_T_parent * placement_k * exp(axis_k q_k)``, the TCP frame ``o_T_k * tcp_placement``;
* the TCP Jacobian in ``LOCAL_WORLD_ALIGNED`` (6, 7): column j of the joints up to the TCP's
  joint is ``(z_j x (p_tcp - p_j), z_j)`` with ``z_j`` joint j's axis in the base frame;
* gravity g(q) and the nonlinear effects n = C(q, dq) dq + g(q) by the recursive Newton-Euler
  algorithm in the base frame (base acceleration -gravity, ddq = 0): body k's angular velocity
  ``w_k = w_{k-1} + z_k dq_k``, acceleration ``alpha_k = alpha_{k-1} + w_{k-1} x z_k dq_k``, the
  accelerations of joint origins and centres of mass, the forces ``F_k = m_k a_ck`` and moments
  ``N_k = I_k alpha_k + w_k x I_k w_k`` about the centre of mass (I_k in the base frame), summed
  from the tip inwards into moments about each joint origin, projected on ``z_k``;
* the mass matrix ``M = sum_k m_k Jv_k^T Jv_k + Jw_k^T I_k Jw_k`` (centre-of-mass Jacobians of
  body k) plus the joints' armature on its diagonal, its Cholesky factor L and
  ``M^-1 = L^-T L^-1``.

Units: [m], [rad], [rad/s], [kg], [kg m^2], [N m]. Only revolute joints about an axis through
their frame's origin (pinocchio's RX, RY, RZ and revolute-unaligned joints), each the child of
the previous one: :func:`chain_parameters` refuses anything else, and
:class:`~emp_core.robot.model.RobotModel` compares the kernel with pinocchio at construction
before using it (``tests/test_dynamics_kernel.py`` does at many states, to ~1e-12).

:func:`arm_terms` is a numba function (``njit``, cached on disk) when numba can be imported and
the environment variable ``EMP_NUMBA`` is not ``0`` (:data:`AVAILABLE`); otherwise the model
uses pinocchio, which is always the reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from emp_core.ds.kernel_support import import_numba
from emp_core.exceptions import InvalidInputError

__all__ = ["AVAILABLE", "NUMBA", "ChainParameters", "chain_parameters", "arm_terms", "warm_up"]

_N = 7
_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0),
         "JointModelRZ": (0.0, 0.0, 1.0)}  # fmt: skip


@dataclass(frozen=True)
class ChainParameters:
    """The constant parameters of a 7-joint serial arm, as :func:`arm_terms` takes them.

    Attributes
    ----------
    placement_R : (7, 3, 3), placement_p : (7, 3) [m]
        Joint k's frame in its parent's (before the joint's own rotation).
    axis : (7, 3)
        Unit rotation axis of each joint in its own frame.
    mass : (7,) [kg]; com : (7, 3) [m]; inertia : (7, 3, 3) [kg m^2]
        Each body's mass, centre of mass and rotational inertia about it, in the joint frame.
    armature : (7,) [kg m^2]
        Added to the diagonal of M (pinocchio's ``model.armature``).
    gravity : (3,) [m/s^2]
        Gravity in the base frame.
    tcp_joint : int
        Index (0..6) of the joint the TCP frame is attached to.
    tcp_R : (3, 3); tcp_p : (3,) [m]
        The TCP frame in that joint's frame.
    """

    placement_R: NDArray[np.float64]
    placement_p: NDArray[np.float64]
    axis: NDArray[np.float64]
    mass: NDArray[np.float64]
    com: NDArray[np.float64]
    inertia: NDArray[np.float64]
    armature: NDArray[np.float64]
    gravity: NDArray[np.float64]
    tcp_joint: int
    tcp_R: NDArray[np.float64]
    tcp_p: NDArray[np.float64]

    def packed(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(chain (7, 29), tcp (16,)), the parameters as :func:`arm_terms` takes them.

        Row k of ``chain``: placement_R (9, row-major), placement_p (3), axis (3), mass (1),
        com (3), inertia (9, row-major), armature (1); ``tcp``: gravity (3), tcp_R (9,
        row-major), tcp_p (3), tcp_joint (1, as a float).
        """
        chain = np.concatenate(
            (self.placement_R.reshape(_N, 9), self.placement_p, self.axis, self.mass[:, None],
             self.com, self.inertia.reshape(_N, 9), self.armature[:, None]), axis=1,
        )  # fmt: skip
        tcp = np.concatenate(
            (self.gravity, self.tcp_R.reshape(9), self.tcp_p, [float(self.tcp_joint)])
        )
        return np.ascontiguousarray(chain), np.ascontiguousarray(tcp)


def chain_parameters(model: Any, tcp_frame_id: int) -> ChainParameters:
    """The :class:`ChainParameters` of a pinocchio model (7 revolute joints in a chain).

    Raises
    ------
    InvalidInputError
        A joint the kernel does not handle (not revolute, not a chain, nq != 7), a gravity
        with an angular part, rotor inertias it does not model, or a TCP frame off the chain.
    """
    if model.nq != _N or model.nv != _N or model.njoints != _N + 1:
        raise InvalidInputError(f"Expected a 7-joint arm, got nq={model.nq} nv={model.nv}")
    axes: list[tuple[float, ...]] = []
    for k in range(1, _N + 1):
        joint = model.joints[k]
        kind = joint.shortname()
        if model.parents[k] != k - 1:
            raise InvalidInputError(f"joint {k} is not the child of joint {k - 1}")
        if kind in _AXES:
            axes.append(_AXES[kind])
        elif kind == "JointModelRevoluteUnaligned":
            axes.append(tuple(float(a) for a in joint.extract().axis))
        else:
            raise InvalidInputError(f"joint {k} is a {kind}: not a revolute joint the kernel has")
        if joint.nq != 1 or joint.nv != 1 or joint.idx_q != k - 1 or joint.idx_v != k - 1:
            raise InvalidInputError(f"joint {k} does not take q[{k - 1}] alone")
    for name in ("rotorInertia",):
        extra = np.asarray(getattr(model, name, np.zeros(_N)), dtype=float)
        if np.any(extra != 0.0):
            raise InvalidInputError(f"model.{name} is not zero: the kernel does not model it")
    gravity = model.gravity
    if np.any(np.asarray(gravity.angular) != 0.0):
        raise InvalidInputError("gravity with an angular part")
    frame = model.frames[tcp_frame_id]
    tcp_joint = int(frame.parentJoint)
    if not 1 <= tcp_joint <= _N:
        raise InvalidInputError(f"TCP frame on joint {tcp_joint}, not one of the arm's")
    plc = [model.jointPlacements[k] for k in range(1, _N + 1)]
    inert = [model.inertias[k] for k in range(1, _N + 1)]
    arm = np.asarray(getattr(model, "armature", np.zeros(_N)), dtype=float).copy()
    return ChainParameters(
        placement_R=np.ascontiguousarray([np.asarray(p.rotation) for p in plc], dtype=float),
        placement_p=np.ascontiguousarray([np.asarray(p.translation) for p in plc], dtype=float),
        axis=np.ascontiguousarray(axes, dtype=float),
        mass=np.array([float(i.mass) for i in inert]),
        com=np.ascontiguousarray([np.asarray(i.lever) for i in inert], dtype=float),
        inertia=np.ascontiguousarray([np.asarray(i.inertia) for i in inert], dtype=float),
        armature=arm,
        gravity=np.array(np.asarray(gravity.linear), dtype=float),
        tcp_joint=tcp_joint - 1,
        tcp_R=np.ascontiguousarray(frame.placement.rotation, dtype=float),
        tcp_p=np.ascontiguousarray(frame.placement.translation, dtype=float),
    )


def arm_terms(q, dq, chain, tcp, pose, J, nle, g, Minv):
    """The terms at (q, dq) (7,) [rad], [rad/s] into the output arrays; see the module docstring.

    ``chain`` (7, 29) and ``tcp`` (16,): the parameters packed by :meth:`ChainParameters.packed`.

    Outputs: ``pose`` (7,) = TCP (x, y, z, qx, qy, qz, qw) in the base frame (w >= 0), ``J``
    (6, 7) the TCP Jacobian (``LOCAL_WORLD_ALIGNED``, linear rows first), ``nle`` (7,)
    C(q, dq) dq + g(q) and ``g`` (7,) g(q) [N m], ``Minv`` (7, 7) M(q)^-1 (symmetric).

    Returns 1, or 0 when M was not positive definite (then ``Minv`` is not valid; the others
    are) -- impossible for a physical arm, but the caller must not use a garbage inverse.
    """
    n = 7
    oR = np.empty((n, 3, 3))
    op = np.empty((n, 3))
    z = np.empty((n, 3))
    c = np.empty((n, 3))  # centres of mass, base frame
    Iw = np.empty((n, 3, 3))  # inertias about them, base frame
    pR = np.eye(3)
    pp = np.zeros(3)
    for k in range(n):
        ax, ay, az = chain[k, 12], chain[k, 13], chain[k, 14]
        s = math.sin(q[k])
        cs = math.cos(q[k])
        v = 1.0 - cs
        # Rodrigues: exp([a]x q) for the unit axis a
        E = np.empty((3, 3))
        E[0, 0] = cs + ax * ax * v
        E[0, 1] = ax * ay * v - az * s
        E[0, 2] = ax * az * v + ay * s
        E[1, 0] = ay * ax * v + az * s
        E[1, 1] = cs + ay * ay * v
        E[1, 2] = ay * az * v - ax * s
        E[2, 0] = az * ax * v - ay * s
        E[2, 1] = az * ay * v + ax * s
        E[2, 2] = cs + az * az * v
        # parent frame * placement
        A = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                A[i, j] = pR[i, 0] * chain[k, 0+j] + pR[i, 1] * chain[k, 3+j] + pR[i, 2] * chain[k, 6+j]
            op[k, i] = pp[i] + pR[i, 0] * chain[k, 9] + pR[i, 1] * chain[k, 10] + pR[i, 2] * chain[k, 11]
        for i in range(3):
            for j in range(3):
                oR[k, i, j] = A[i, 0] * E[0, j] + A[i, 1] * E[1, j] + A[i, 2] * E[2, j]
            # the axis is fixed by the joint's own rotation: z = A a
            z[k, i] = A[i, 0] * ax + A[i, 1] * ay + A[i, 2] * az
        for i in range(3):
            c[k, i] = op[k, i] + oR[k, i, 0] * chain[k, 16] + oR[k, i, 1] * chain[k, 17] + oR[k, i, 2] * chain[k, 18]
        B = np.empty((3, 3))  # R I
        for i in range(3):
            for j in range(3):
                B[i, j] = (oR[k, i, 0] * chain[k, 19 + j] + oR[k, i, 1] * chain[k, 22 + j]
                           + oR[k, i, 2] * chain[k, 25 + j])  # fmt: skip
        for i in range(3):
            for j in range(3):
                Iw[k, i, j] = B[i, 0] * oR[k, j, 0] + B[i, 1] * oR[k, j, 1] + B[i, 2] * oR[k, j, 2]
        pR = oR[k]
        pp = op[k]
    # TCP frame and its pose
    t = int(tcp[15])
    R = np.empty((3, 3))
    pt = np.empty(3)
    for i in range(3):
        for j in range(3):
            R[i, j] = oR[t, i, 0] * tcp[3 + j] + oR[t, i, 1] * tcp[6 + j] + oR[t, i, 2] * tcp[9 + j]
        pt[i] = op[t, i] + oR[t, i, 0] * tcp[12] + oR[t, i, 1] * tcp[13] + oR[t, i, 2] * tcp[14]
        pose[i] = pt[i]
    _quaternion_into(R, pose)
    # TCP Jacobian, LOCAL_WORLD_ALIGNED
    for j in range(n):
        if j <= t:
            dx, dy, dz = pt[0] - op[j, 0], pt[1] - op[j, 1], pt[2] - op[j, 2]
            J[0, j] = z[j, 1] * dz - z[j, 2] * dy
            J[1, j] = z[j, 2] * dx - z[j, 0] * dz
            J[2, j] = z[j, 0] * dy - z[j, 1] * dx
            J[3, j] = z[j, 0]
            J[4, j] = z[j, 1]
            J[5, j] = z[j, 2]
        else:
            for i in range(6):
                J[i, j] = 0.0
    # Newton-Euler, forward: velocities and accelerations (ddq = 0, base accelerating at -g)
    w = np.zeros((n, 3))
    al = np.zeros((n, 3))
    F = np.empty((n, 3))
    N = np.empty((n, 3))
    wp = np.zeros(3)
    alp = np.zeros(3)
    ap = np.empty(3)  # acceleration of the previous joint's origin
    for i in range(3):
        ap[i] = -tcp[i]
    prev = np.zeros(3)
    for k in range(n):
        d0, d1, d2 = op[k, 0] - prev[0], op[k, 1] - prev[1], op[k, 2] - prev[2]
        # a_pk = a_p(k-1) + alpha x d + w x (w x d), all of body k-1
        wd0 = wp[1] * d2 - wp[2] * d1
        wd1 = wp[2] * d0 - wp[0] * d2
        wd2 = wp[0] * d1 - wp[1] * d0
        a0 = ap[0] + alp[1] * d2 - alp[2] * d1 + wp[1] * wd2 - wp[2] * wd1
        a1 = ap[1] + alp[2] * d0 - alp[0] * d2 + wp[2] * wd0 - wp[0] * wd2
        a2 = ap[2] + alp[0] * d1 - alp[1] * d0 + wp[0] * wd1 - wp[1] * wd0
        qd = dq[k]
        w[k, 0] = wp[0] + z[k, 0] * qd
        w[k, 1] = wp[1] + z[k, 1] * qd
        w[k, 2] = wp[2] + z[k, 2] * qd
        al[k, 0] = alp[0] + (wp[1] * z[k, 2] - wp[2] * z[k, 1]) * qd
        al[k, 1] = alp[1] + (wp[2] * z[k, 0] - wp[0] * z[k, 2]) * qd
        al[k, 2] = alp[2] + (wp[0] * z[k, 1] - wp[1] * z[k, 0]) * qd
        r0, r1, r2 = c[k, 0] - op[k, 0], c[k, 1] - op[k, 1], c[k, 2] - op[k, 2]
        wk0, wk1, wk2 = w[k, 0], w[k, 1], w[k, 2]
        wr0 = wk1 * r2 - wk2 * r1
        wr1 = wk2 * r0 - wk0 * r2
        wr2 = wk0 * r1 - wk1 * r0
        ac0 = a0 + al[k, 1] * r2 - al[k, 2] * r1 + wk1 * wr2 - wk2 * wr1
        ac1 = a1 + al[k, 2] * r0 - al[k, 0] * r2 + wk2 * wr0 - wk0 * wr2
        ac2 = a2 + al[k, 0] * r1 - al[k, 1] * r0 + wk0 * wr1 - wk1 * wr0
        m = chain[k, 15]
        F[k, 0], F[k, 1], F[k, 2] = m * ac0, m * ac1, m * ac2
        Iwv = np.empty(3)
        Ial = np.empty(3)
        for i in range(3):
            Iwv[i] = Iw[k, i, 0] * wk0 + Iw[k, i, 1] * wk1 + Iw[k, i, 2] * wk2
            Ial[i] = Iw[k, i, 0] * al[k, 0] + Iw[k, i, 1] * al[k, 1] + Iw[k, i, 2] * al[k, 2]
        N[k, 0] = Ial[0] + wk1 * Iwv[2] - wk2 * Iwv[1]
        N[k, 1] = Ial[1] + wk2 * Iwv[0] - wk0 * Iwv[2]
        N[k, 2] = Ial[2] + wk0 * Iwv[1] - wk1 * Iwv[0]
        ap[0], ap[1], ap[2] = a0, a1, a2
        for i in range(3):
            wp[i] = w[k, i]
            alp[i] = al[k, i]
            prev[i] = op[k, i]
    # backward: forces f and moments about each joint origin, with (n) and without (g) motion
    f = np.zeros(3)
    mom = np.zeros(3)
    fg = np.zeros(3)
    mg = np.zeros(3)
    for k in range(n - 1, -1, -1):
        if k < n - 1:  # move the moments of the outer bodies from joint k+1's origin to k's
            d0, d1, d2 = op[k + 1, 0] - op[k, 0], op[k + 1, 1] - op[k, 1], op[k + 1, 2] - op[k, 2]
            mom[0] += d1 * f[2] - d2 * f[1]
            mom[1] += d2 * f[0] - d0 * f[2]
            mom[2] += d0 * f[1] - d1 * f[0]
            mg[0] += d1 * fg[2] - d2 * fg[1]
            mg[1] += d2 * fg[0] - d0 * fg[2]
            mg[2] += d0 * fg[1] - d1 * fg[0]
        r0, r1, r2 = c[k, 0] - op[k, 0], c[k, 1] - op[k, 1], c[k, 2] - op[k, 2]
        F0, F1, F2 = F[k, 0], F[k, 1], F[k, 2]
        mom[0] += N[k, 0] + r1 * F2 - r2 * F1
        mom[1] += N[k, 1] + r2 * F0 - r0 * F2
        mom[2] += N[k, 2] + r0 * F1 - r1 * F0
        f[0] += F0
        f[1] += F1
        f[2] += F2
        m = chain[k, 15]
        G0, G1, G2 = -m * tcp[0], -m * tcp[1], -m * tcp[2]
        mg[0] += r1 * G2 - r2 * G1
        mg[1] += r2 * G0 - r0 * G2
        mg[2] += r0 * G1 - r1 * G0
        fg[0] += G0
        fg[1] += G1
        fg[2] += G2
        nle[k] = z[k, 0] * mom[0] + z[k, 1] * mom[1] + z[k, 2] * mom[2]
        g[k] = z[k, 0] * mg[0] + z[k, 1] * mg[1] + z[k, 2] * mg[2]
    # mass matrix from the bodies' centre-of-mass Jacobians
    M = np.zeros((n, n))
    Jv = np.empty((n, 3))
    Iz = np.empty((n, 3))
    for k in range(n):
        for j in range(k + 1):
            d0, d1, d2 = c[k, 0] - op[j, 0], c[k, 1] - op[j, 1], c[k, 2] - op[j, 2]
            Jv[j, 0] = z[j, 1] * d2 - z[j, 2] * d1
            Jv[j, 1] = z[j, 2] * d0 - z[j, 0] * d2
            Jv[j, 2] = z[j, 0] * d1 - z[j, 1] * d0
            for i in range(3):
                Iz[j, i] = Iw[k, i, 0] * z[j, 0] + Iw[k, i, 1] * z[j, 1] + Iw[k, i, 2] * z[j, 2]
        m = chain[k, 15]
        for i in range(k + 1):
            for j in range(i + 1):
                M[i, j] += m * (Jv[i, 0] * Jv[j, 0] + Jv[i, 1] * Jv[j, 1] + Jv[i, 2] * Jv[j, 2]) + (
                    z[i, 0] * Iz[j, 0] + z[i, 1] * Iz[j, 1] + z[i, 2] * Iz[j, 2]
                )
    for i in range(n):
        M[i, i] += chain[i, 28]
    # Cholesky M = L L^T (lower triangle of M, in place), then M^-1 = L^-T L^-1
    for j in range(n):
        s = M[j, j]
        for k in range(j):
            s -= M[j, k] * M[j, k]
        if not s > 0.0:
            return 0
        d = math.sqrt(s)
        M[j, j] = d
        for i in range(j + 1, n):
            s = M[i, j]
            for k in range(j):
                s -= M[i, k] * M[j, k]
            M[i, j] = s / d
    Li = np.zeros((n, n))  # L^-1, lower
    for j in range(n):
        Li[j, j] = 1.0 / M[j, j]
        for i in range(j + 1, n):
            s = 0.0
            for k in range(j, i):
                s -= M[i, k] * Li[k, j]
            Li[i, j] = s / M[i, i]
    for i in range(n):
        for j in range(i + 1):
            s = 0.0
            for k in range(i, n):
                s += Li[k, i] * Li[k, j]
            Minv[i, j] = s
            Minv[j, i] = s
    return 1


def _quaternion_into(R, pose):
    """(qx, qy, qz, qw) of the rotation R (3, 3) into pose[3:7], w >= 0 (Shepperd's method,
    as :func:`emp_core.robot.model._quaternion_from_rotation`)."""
    r00, r01, r02 = R[0, 0], R[0, 1], R[0, 2]
    r10, r11, r12 = R[1, 0], R[1, 1], R[1, 2]
    r20, r21, r22 = R[2, 0], R[2, 1], R[2, 2]
    tr = r00 + r11 + r22
    if tr >= r00 and tr >= r11 and tr >= r22:
        s = 2.0 * math.sqrt(1.0 + tr)
        x, y, zz, w = (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s, 0.25 * s
    elif r00 >= r11 and r00 >= r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        x, y, zz, w = 0.25 * s, (r01 + r10) / s, (r02 + r20) / s, (r21 - r12) / s
    elif r11 >= r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        x, y, zz, w = (r01 + r10) / s, 0.25 * s, (r12 + r21) / s, (r02 - r20) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        x, y, zz, w = (r02 + r20) / s, (r12 + r21) / s, 0.25 * s, (r10 - r01) / s
    nq = math.sqrt(x * x + y * y + zz * zz + w * w)
    if w < 0.0:
        nq = -nq
    pose[3] = x / nq
    pose[4] = y / nq
    pose[5] = zz / nq
    pose[6] = w / nq


NUMBA = import_numba()
AVAILABLE = False
if NUMBA is not None:
    try:
        _quaternion_into = NUMBA.njit(cache=True, inline="always")(_quaternion_into)
        arm_terms = NUMBA.njit(cache=True)(arm_terms)
        AVAILABLE = True
    except Exception as exc:  # noqa: BLE001 - any numba failure: pinocchio, and say so
        import warnings

        warnings.warn(
            f"numba {getattr(NUMBA, '__version__', '?')}: the dynamics kernel is not "
            f"available ({type(exc).__name__}: {exc}); the robot model uses pinocchio",
            RuntimeWarning,
            stacklevel=2,
        )


_warm = False


def warm_up() -> None:
    """Compile (or load from the disk cache) :func:`arm_terms` now, once per process: the
    first call otherwise takes seconds, too long for the first tick of a torque loop."""
    global _warm
    if _warm or not AVAILABLE:
        return
    chain = np.zeros((_N, 29))
    chain[:, [0, 4, 8, 19, 23, 27]] = 1.0  # identity placements and inertias
    chain[:, 14] = chain[:, 15] = 1.0  # z axes, unit masses
    tcp = np.zeros(16)
    tcp[[2, 3, 7, 11, 15]] = -9.81, 1.0, 1.0, 1.0, 6.0
    z7 = np.zeros(7)
    arm_terms(z7, z7, chain, tcp, np.empty(7), np.empty((6, 7)), np.empty(7), np.empty(7),
              np.empty((7, 7)))  # fmt: skip
    _warm = True

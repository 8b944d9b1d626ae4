"""Rigid motions of SE(3) policies: the rigid baseline's transform, and the shortcut for a
segment whose constraints all moved together.

A rigid motion ``T`` of the base frame (:class:`RigidMotion`: ``x -> R x + t``,
``q -> dq q``) maps a certified policy to a certified policy:

* position DS: means ``R mu + t``, covariances ``R Sigma R^T``, ``A' = R A R^T``,
  ``P' = R P R^T``, attractor ``R x* + t``;
* orientation DS: attractor ``dq q*``; its chart coordinates are half world-frame rotation
  vectors of ``q q*^-1`` (:mod:`emp_core.adapt.elastic`), and
  ``(dq q)(dq q*)^-1 = dq (q q*^-1) dq^-1``, so the chart maps ``z -> R z``: means ``R mu``,
  covariances ``R Sigma R^T``, ``A' = R A R^T``, ``P' = R P R^T``.

Every eigenvalue (``A_k^T P + P A_k``, the rate matrices, P) is unchanged, and the moved DS
is the conjugate ``f'(T x) = R f(x)``: the certificate's LMIs, rates and sampled Lyapunov
derivatives carry over. Callers still certify the moved policy (:func:`certify`), as any
other, so a policy is never served on this argument alone.

Why it matters: the elastic update is equivariant too. Its Laplacian edit reproduces a rigid
motion of both ends exactly (:mod:`emp_core.adapt.laplacian`), and the convex re-learning
minimises rotation-invariant objectives under rotation-invariant constraints. So the morph
of a segment whose start and end constraints all moved by one ``T`` since a morph it served
is that morph moved by ``T``, to the solver's tolerance (measured on the pick and place's
box-to-box segments: A, P within 1e-10 relative, means and covariances within 1e-15). The
multi-step re-morph (:class:`~emp_core.tasks.sequencer.SegmentAdapters`) uses it for the
segments that live in one object's frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.ds.linalg import lmi_max_eigenvalues
from emp_core.ds.lpvds import LpvDs
from emp_core.ds.mixture import GaussianMixture
from emp_core.ds.policy import Se3Policy
from emp_core.ds.quaternion_ds import QuaternionDs
from emp_core.geometry.poses import (
    quat_multiply_floats,
    quat_normalize_floats,
    rotation_delta,
)

from .laplacian import transform_mixtures_impl

__all__ = ["RigidMotion", "move_policy", "motion_to"]


@dataclass(frozen=True)
class RigidMotion:
    """A rigid motion of the base frame: ``x -> R x + t``, ``q -> dq q``.

    Attributes
    ----------
    R : (3, 3) rotation matrix of ``dq``
    t : (3,) [m] translation
    dq : (4,) unit quaternion (x, y, z, w)
    """

    R: NDArray[np.float64]
    t: NDArray[np.float64]
    dq: NDArray[np.float64]

    @classmethod
    def between(cls, old: npt.ArrayLike, new: npt.ArrayLike) -> RigidMotion:
        """The motion taking pose ``old`` (7,) to pose ``new`` (7,) (unit quaternions):
        ``new = T old``. Unchecked."""
        a = np.asarray(old, dtype=float)
        b = np.asarray(new, dtype=float)
        dq, R = rotation_delta(b[3:], a[3:])
        return cls(R, b[:3] - R @ a[:3], dq)

    def apply(self, pose: npt.ArrayLike) -> NDArray[np.float64]:
        """``T pose`` (7,) of a pose (7,) with a unit quaternion; quaternion sign as computed."""
        p = np.asarray(pose, dtype=float)
        q = quat_normalize_floats(quat_multiply_floats(self.dq.tolist(), p[3:].tolist()))
        return np.concatenate([self.R @ p[:3] + self.t, q])

    def takes(self, old: npt.ArrayLike, new: npt.ArrayLike, tol: tuple[float, float]) -> bool:
        """True when ``T old`` is within ``tol`` = ([m], [rad]) of ``new`` (poses (7,), any
        quaternion sign). Computed on floats."""
        p = np.asarray(old, dtype=float).tolist()
        b = np.asarray(new, dtype=float).tolist()
        R = self.R.tolist()
        t = self.t.tolist()
        dx = [R[i][0] * p[0] + R[i][1] * p[1] + R[i][2] * p[2] + t[i] - b[i] for i in range(3)]
        if math.sqrt(dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2]) > tol[0]:
            return False
        qa = quat_normalize_floats(quat_multiply_floats(self.dq.tolist(), p[3:]))
        x, y, z, w = quat_normalize_floats(b[3:])
        # the angle of qb^-1 qa by atan2 (exact for small angles, unlike acos of a dot)
        rx, ry, rz, rw = quat_multiply_floats((-x, -y, -z, w), qa)
        return 2.0 * math.atan2(math.sqrt(rx * rx + ry * ry + rz * rz), abs(rw)) <= tol[1]


def _moved_mixtures(
    pos: GaussianMixture, ori: GaussianMixture, R: NDArray[np.float64], t: NDArray[np.float64]
) -> tuple[GaussianMixture, GaussianMixture]:
    """Both mixtures moved (positions by ``x -> R x + t``, the chart by ``z -> R z``), as the
    elastic update moves its Gaussians (:func:`~emp_core.adapt.laplacian.transform_mixtures_impl`,
    the compiled kernel when it is on): every segment map ``R``, the nodes from 0 to ``t``."""
    K = pos.n_components
    S = np.broadcast_to(R, (K, 3, 3)).copy()
    zero = np.zeros((K + 1, 3))
    moved = transform_mixtures_impl(
        ((pos, zero, np.broadcast_to(t, (K + 1, 3)).copy(), S), (ori, zero, zero, S))
    )
    return moved[0], moved[1]


def move_policy(
    policy: Se3Policy,
    motion: RigidMotion,
    *,
    attractor_pose: npt.ArrayLike | None = None,
    meta: dict[str, Any] | None = None,
) -> Se3Policy:
    """``policy`` moved by ``motion`` (module docstring): a new, uncertified Se3Policy.

    ``attractor_pose`` (7,): the moved attractor to store, when the caller has it exactly
    (e.g. the task's target pose; it must be ``T`` of the attractor up to rounding, any
    quaternion sign); default ``T`` of the attractor. ``meta``: the new policy's meta
    (default: the policy's). The orientation DS's LMI eigenvalues are recomputed from the moved matrices (a negative
    definite LMI stays so; a non-negative one raises CertificateError).
    """
    R, t = motion.R, motion.t
    pos, ori = policy.position, policy.orientation
    RT = R.T[None]
    pos_mix, ori_mix = _moved_mixtures(pos.mixture, ori.mixture, R, t)
    if attractor_pose is None:
        x_att = R @ np.asarray(pos.attractor) + t
        q_att = np.array(quat_multiply_floats(motion.dq.tolist(), ori.attractor.tolist()))
    else:
        att = np.asarray(attractor_pose, dtype=float)
        x_att, q_att = att[:3].copy(), att[3:]
    # R P R^T of a checked P is symmetric positive definite up to rounding (symmetrised by
    # the internal constructor; certify re-checks it)
    position = LpvDs._trusted(
        pos_mix,
        R[None] @ np.asarray(pos.A) @ RT,
        x_att,
        R @ np.asarray(pos.P) @ R.T,
        pos.rate,
    )
    A_q = R[None] @ np.asarray(ori.A) @ RT
    P_q = R @ np.asarray(ori.P) @ R.T
    P_q = 0.5 * (P_q + P_q.T)
    orientation = QuaternionDs._trusted(
        ori_mix,
        A_q,
        q_att,
        lmi_max_eigenvalues(A_q, P_q),
        P_q,
        ori.rate,
    )
    return Se3Policy(
        position=position,
        orientation=orientation,
        orientation_dt=policy.orientation_dt,
        meta=dict(policy.meta) if meta is None else meta,
    )


def motion_to(policy: Se3Policy, target_pose: npt.ArrayLike) -> RigidMotion:
    """The rigid motion about ``policy``'s attractor that takes it to ``target_pose`` (7,):
    rotation ``R(q_t) R(q*)^T`` (world frame), then the translation that lands the attractor
    on the target. Unchecked (a unit or non-zero target quaternion)."""
    tgt = np.asarray(target_pose, dtype=float)
    q_t = np.array(quat_normalize_floats(tgt[3:].tolist()))
    dq, R = rotation_delta(q_t, np.asarray(policy.orientation.attractor))
    return RigidMotion(R, tgt[:3] - R @ np.asarray(policy.position.attractor), dq)



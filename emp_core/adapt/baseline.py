"""Rigid object-centric SE(3) LPV-DS: the baseline the EMP paper compares against.

The nominal policy is moved rigidly with the END object: with the end-effector target
change ``T_e = T_t' T_t^-1`` (``T_t = object2base * keypose``, so ``T_e`` is the end
object's pose change; rotation ``R_e`` world frame, ``dq_e`` as a quaternion)

* position DS: means ``R_e mu + t``, covariances ``R_e Sigma R_e^T``, ``A' = R_e A R_e^T``,
  ``P' = R_e P R_e^T``, attractor ``x_t'`` (all eigenvalues, hence the certificate, are
  unchanged);
* orientation DS: attractor ``q*' = q_t'``; chart coordinates are half world-frame
  rotation vectors of ``q q*^-1``, so left-multiplying all orientations by ``dq_e`` maps
  ``z -> R_e z`` (see :mod:`emp_core.adapt.elastic`): means ``R_e mu``, covariances
  ``R_e Sigma R_e^T``, ``A' = R_e A R_e^T``.

The start of the motion is not constrained (the policy is global: it converges from
wherever the robot is). Same interface as :class:`emp_core.adapt.elastic.ElasticMotionPolicy`:
``adapt(object_poses, robot_pose=None) -> AdaptationResult``, ``current_policy``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import numpy.typing as npt

from emp_core.ds.certificate import certify
from emp_core.ds.policy import Se3Policy
from emp_core.exceptions import AdaptationError, InvalidInputError
from emp_core.geometry.poses import rotation_delta
from emp_core.geometry.rotations import quaternion_distance
from emp_core.tasks.task import Task

from .adapter import DEFAULT_CERTIFY_SAMPLES, PolicyAdapter
from .laplacian import joints_from_mixture
from .rigid import motion_to, move_policy
from .validation import (
    DEFAULT_CONSISTENCY_TOL,
    DEFAULT_QUATERNION_TOL,
    DEFAULT_WORKSPACE,
    PoseValidator,
    check_consistency,
)

__all__ = ["RigidObjectCentricPolicy", "rigid_transform_policy"]


def rigid_transform_policy(policy: Se3Policy, target_pose: npt.ArrayLike) -> Se3Policy:
    """The policy moved rigidly so that its attractor becomes ``target_pose`` (7,).

    The rotation is the world-frame change ``R(q_t') R(q*)^T`` of the attractor
    orientation, applied about the attractor (see the module docstring;
    :func:`emp_core.adapt.rigid.move_policy`). Unchecked target (internal;
    :class:`RigidObjectCentricPolicy` validates).
    """
    tgt = np.asarray(target_pose, dtype=float)
    q_t = tgt[3:] / np.linalg.norm(tgt[3:])
    if q_t[3] < 0.0:
        q_t = -q_t
    target = np.concatenate([tgt[:3], q_t])
    meta = dict(policy.meta)
    meta["rigid_baseline"] = True
    return move_policy(policy, motion_to(policy, target), attractor_pose=target, meta=meta)


class RigidObjectCentricPolicy(PolicyAdapter):
    """Object-centric SE(3) LPV-DS: the nominal policy attached rigidly to the end object.

    Parameters
    ----------
    policy : Se3Policy
        Certified nominal policy.
    task : Task
        Only the end constraint is used; its nominal end pose must match the policy's
        attractor within ``consistency_tol``.
    workspace, quaternion_tol, consistency_tol, certify_samples, raise_on_failure :
        As for :class:`emp_core.adapt.elastic.ElasticMotionPolicy`.
    """

    def __init__(
        self,
        policy: Se3Policy,
        task: Task,
        *,
        workspace: Any = DEFAULT_WORKSPACE,
        quaternion_tol: float = DEFAULT_QUATERNION_TOL,
        consistency_tol: tuple[float, float] = DEFAULT_CONSISTENCY_TOL,
        certify_samples: int = DEFAULT_CERTIFY_SAMPLES,
        raise_on_failure: bool = False,
    ) -> None:
        if not isinstance(policy, Se3Policy):
            raise InvalidInputError(f"Expected an Se3Policy, got {type(policy).__name__}")
        if not isinstance(task, Task):
            raise InvalidInputError(f"Expected a Task, got {type(task).__name__}")
        self.task = task
        self.validator = PoseValidator(workspace, quaternion_tol)
        self.certify_samples = int(certify_samples)
        self.raise_on_failure = bool(raise_on_failure)
        self._nominal = policy
        self._current = policy
        self._version = 0
        self._att_pose = np.asarray(policy.attractor_pose, dtype=float)
        check_consistency("end", task.nominal_end_pose(), self._att_pose, consistency_tol)
        self._joints = joints_from_mixture(policy.position.mixture)

    def _target_and_start(self, object_poses, robot_pose):
        """(None, the validated target end-effector pose (7,)): the start is not constrained."""
        poses = self.validator.object_poses(object_poses, (self.task.end.object,))
        target = self.task.end_pose(poses)
        self.validator.position(target[:3], "target end-effector pose")
        return None, target

    def _adapt(self, object_poses, robot_pose, stages):
        """Move the nominal policy rigidly with the end object (``robot_pose`` is ignored)."""
        t0 = time.perf_counter()
        _, target = self._target_and_start(object_poses, robot_pose)
        stages["validate"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        policy = rigid_transform_policy(self._nominal, target)
        stages["transform"] = time.perf_counter() - t1
        t2 = time.perf_counter()
        cert = certify(policy, n_samples=self.certify_samples)
        stages["certify"] = time.perf_counter() - t2
        if not cert.ok:
            raise AdaptationError("rigidly moved policy failed its certificate: " + cert.summary())
        _, R = rotation_delta(target[3:], self._att_pose[3:])
        moved = (self._joints - self._att_pose[:3]) @ R.T + target[:3]
        zeros = np.zeros(self._joints.shape[0])
        return policy, {
            "target_pose": np.asarray(policy.attractor_pose),
            "joint_displacement": np.linalg.norm(moved - self._joints, axis=1),
            "elastic_displacement": zeros,
            "shape_error": 0.0,
            "orientation_joint_displacement": zeros.copy(),
            "orientation_shape_error": 0.0,
            "target_error": (
                float(np.linalg.norm(policy.position.attractor - target[:3])),
                float(quaternion_distance(policy.orientation.attractor, target[3:])),
            ),
            "certificate": cert,
            "joint_positions": moved,
        }

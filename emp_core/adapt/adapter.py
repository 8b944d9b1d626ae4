"""The base class of the adapters: the nominal and the last valid policy, and failure handling.

An adapter turns object poses into a certified policy (:meth:`PolicyAdapter.adapt`). A
failure -- bad poses, a solver error, a failed certificate -- never raises (unless
``raise_on_failure``): the result carries the last valid policy and a report with
``ok=False`` and the reason, so a caller always has a policy it may serve.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.ds.certificate import certify
from emp_core.ds.policy import Se3Policy
from emp_core.exceptions import AdaptationError, EmpError
from emp_core.geometry.rotations import quaternion_distance

from .laplacian import joints_from_mixture
from .report import AdaptationReport, AdaptationResult
from .rigid import RigidMotion, move_policy

__all__ = ["PolicyAdapter", "DEFAULT_CERTIFY_SAMPLES", "MOVED_INPUT_TOL"]

#: Random states per DS in the certificate of an adapted policy.
DEFAULT_CERTIFY_SAMPLES = 100

#: [m] and [rad]: how closely an update's start and target must be a base result's moved by
#: one rigid motion for :meth:`PolicyAdapter.adapt_moved` (rounding of pose compositions is
#: ~1e-15).
MOVED_INPUT_TOL = 1e-9


class PolicyAdapter:
    """What the elastic policy and the rigid baseline share: the nominal and the last valid
    policy, the count of successful adaptations, and :meth:`adapt`'s failure handling.

    A subclass sets ``_nominal``, ``_current``, ``_version`` and ``raise_on_failure`` and
    implements ``_adapt(object_poses, robot_pose, stages) -> (policy, report fields)``,
    raising on failure (``stages``: name -> latency [s], filled as it goes).
    """

    _nominal: Se3Policy
    _current: Se3Policy
    _version: int
    raise_on_failure: bool

    @property
    def nominal_policy(self) -> Se3Policy:
        return self._nominal

    @property
    def current_policy(self) -> Se3Policy:
        """The last valid (certified) policy: the nominal one until an adaptation succeeds."""
        return self._current

    @property
    def version(self) -> int:
        """Number of successful adaptations so far."""
        return self._version

    def _adapt(self, object_poses, robot_pose, stages) -> tuple[Se3Policy, dict[str, Any]]:
        raise NotImplementedError

    def adapt(
        self, object_poses: Mapping[str, npt.ArrayLike], robot_pose: npt.ArrayLike | None = None
    ) -> AdaptationResult:
        """Adapt the nominal policy to ``object_poses`` (name -> ``object2base`` pose (7,)).

        Parameters
        ----------
        object_poses : mapping str -> (7,)
            Current poses of (at least) the task's objects, base frame.
        robot_pose : (7,), optional
            Current end-effector pose (base frame); what it is used for depends on the
            adapter (see its class).

        Returns
        -------
        AdaptationResult
            The new certified policy and the report, or (``report.ok`` False) the last
            valid policy and why the adaptation failed.
        """
        return self._run(lambda stages: self._adapt(object_poses, robot_pose, stages))

    def _target_and_start(self, object_poses, robot_pose):
        """(start (7,) or None, target (7,)): the validated constraints of an update (a
        subclass's; raises on bad poses)."""
        raise NotImplementedError

    def adapt_moved(
        self,
        base: AdaptationResult,
        motion: RigidMotion,
        object_poses: Mapping[str, npt.ArrayLike],
        robot_pose: npt.ArrayLike | None = None,
    ) -> AdaptationResult:
        """``base`` moved by ``motion``, for inputs that are those of ``base`` moved by it.

        The shortcut for an update whose constraints all moved by one rigid motion since
        the successful adaptation ``base`` of this adapter (:mod:`emp_core.adapt.rigid`: the
        adaptation is equivariant, so its result is ``base.policy`` moved, to the solver's
        tolerance). The inputs are validated as by :meth:`adapt`, and the start and target
        they give must be those of ``base`` moved by ``motion`` (within 1e-9 m / 1e-9 rad);
        the moved policy is certified like any other (``certify_samples``). The report is
        ``base``'s with the moved poses (start, target, joint positions), the joint
        displacements from the nominal joints recomputed and the rest carried over (the
        shape errors, elastic displacements and orientation joint angles are invariant);
        ``stage_latency_s`` has ``validate``, ``rigid_motion`` and ``certify``.

        Returns like :meth:`adapt`: ``ok`` False (and the last valid policy) when the
        inputs are invalid, are not ``base``'s moved, ``base`` is not a successful
        adaptation with joint positions, or the certificate fails.
        """
        return self._run(
            lambda stages: self._adapt_moved(base, motion, object_poses, robot_pose, stages)
        )

    def _adapt_moved(self, base, motion, object_poses, robot_pose, stages):
        t = time.perf_counter()
        rep = getattr(base, "report", None)
        policy = getattr(base, "policy", None)
        if not isinstance(policy, Se3Policy) or rep is None or not getattr(rep, "ok", False):
            raise AdaptationError("rigid motion of a result that is not a successful adaptation")
        joints = np.asarray(rep.joint_positions, dtype=float)
        if rep.target_pose is None or joints.shape != (self._nominal_joints().shape[0], 3):
            raise AdaptationError("rigid motion of a result without its target and joints")
        start, target = self._target_and_start(object_poses, robot_pose)
        tol = (MOVED_INPUT_TOL, MOVED_INPUT_TOL)
        if not motion.takes(rep.target_pose, target, tol) or (
            start is not None
            and (rep.start_pose is None or not motion.takes(rep.start_pose, start, tol))
        ):
            raise AdaptationError("the update's constraints are not the base result's moved")
        stages["validate"] = time.perf_counter() - t
        t = time.perf_counter()
        meta = dict(policy.meta)
        meta.update({"adapted": True, "version": self._version + 1})
        if target[6] < 0.0:
            target = np.concatenate([target[:3], -target[3:]])
        moved = move_policy(policy, motion, attractor_pose=target, meta=meta)
        moved_joints = joints @ motion.R.T + motion.t
        stages["rigid_motion"] = time.perf_counter() - t
        t = time.perf_counter()
        cert = certify(moved, n_samples=self.certify_samples)
        stages["certify"] = time.perf_counter() - t
        if not cert.ok:
            raise AdaptationError("moved policy failed its certificate: " + cert.summary())
        att = moved.position.attractor
        q_att = moved.orientation.attractor
        return moved, {
            "start_pose": start,
            "target_pose": np.concatenate([att, q_att]),
            "joint_displacement": np.linalg.norm(moved_joints - self._nominal_joints(), axis=1),
            "elastic_displacement": rep.elastic_displacement,
            "shape_error": rep.shape_error,
            "orientation_joint_displacement": rep.orientation_joint_displacement,
            "orientation_shape_error": rep.orientation_shape_error,
            "target_error": (
                float(np.linalg.norm(att - target[:3])),
                float(quaternion_distance(q_att, target[3:])),
            ),
            "certificate": cert,
            "joint_positions": moved_joints,
        }

    def _nominal_joints(self) -> NDArray[np.float64]:
        """(K-1, 3) [m] joints of the nominal position mixture (computed once)."""
        joints = getattr(self, "_nominal_joints_cache", None)
        if joints is None:
            joints = joints_from_mixture(self._nominal.position.mixture)
            self._nominal_joints_cache = joints
        return joints

    def _run(self, body) -> AdaptationResult:
        """``body(stages) -> (policy, report fields)`` with :meth:`adapt`'s failure handling."""
        t0 = time.perf_counter()
        stages: dict[str, float] = {}
        try:
            policy, report_fields = body(stages)
        except (EmpError, ValueError, np.linalg.LinAlgError, ArithmeticError) as exc:
            latency = time.perf_counter() - t0
            reason = str(exc) if isinstance(exc, EmpError) else f"{type(exc).__name__}: {exc}"
            if self.raise_on_failure:
                raise AdaptationError(reason) from exc
            return AdaptationResult(
                self._current,
                AdaptationReport(
                    ok=False, reason=reason, latency_s=latency, stage_latency_s=dict(stages)
                ),
            )
        latency = time.perf_counter() - t0
        self._current = policy
        self._version += 1
        return AdaptationResult(
            policy,
            AdaptationReport(
                ok=True, latency_s=latency, stage_latency_s=dict(stages), **report_fields
            ),
        )

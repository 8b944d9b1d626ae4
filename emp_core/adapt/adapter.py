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

from emp_core.ds.policy import Se3Policy
from emp_core.exceptions import AdaptationError, EmpError

from .report import AdaptationReport, AdaptationResult

__all__ = ["PolicyAdapter", "DEFAULT_CERTIFY_SAMPLES"]

#: Random states per DS in the certificate of an adapted policy.
DEFAULT_CERTIFY_SAMPLES = 100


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
        t0 = time.perf_counter()
        stages: dict[str, float] = {}
        try:
            policy, report_fields = self._adapt(object_poses, robot_pose, stages)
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

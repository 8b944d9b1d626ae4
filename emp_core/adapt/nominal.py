"""The adapter that never adapts: it serves the nominal policy whatever the object poses.

The control arm of the experiments (method ``"nominal"`` of a task file): the same interface
as the elastic policy and the rigid baseline (``adapt(object_poses, robot_pose=None)``,
``current_policy``, ``nominal_policy``), every call an ``ok`` result with the nominal policy.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from emp_core.ds.policy import Se3Policy

from .report import AdaptationReport, AdaptationResult

__all__ = ["NominalAdapter"]


class NominalAdapter:
    """Adapter that ignores object poses and always serves the nominal policy (a control arm)."""

    def __init__(self, policy: Se3Policy) -> None:
        self._policy = policy

    @property
    def current_policy(self) -> Se3Policy:
        return self._policy

    @property
    def nominal_policy(self) -> Se3Policy:
        return self._policy

    def adapt(self, object_poses: Mapping[str, Any], robot_pose: Any = None) -> AdaptationResult:
        """The nominal policy, with an ``ok`` report (no certificate: nothing was re-learned)."""
        return AdaptationResult(self._policy, AdaptationReport(ok=True))

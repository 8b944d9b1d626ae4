"""What an adaptation returns: the policy to serve and a report of what was done.

Every adapter (:class:`~emp_core.adapt.elastic.ElasticMotionPolicy`, the rigid baseline
:class:`~emp_core.adapt.baseline.RigidObjectCentricPolicy`, the runtime's servers and the
multi-step sequencer) hands out an :class:`AdaptationResult`: the certified policy to serve
and an :class:`AdaptationReport`. A failed adaptation carries the last valid policy and a
report with ``ok=False`` and the reason.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from emp_core.ds.certificate import CertificateReport
from emp_core.ds.policy import Se3Policy

__all__ = ["AdaptationReport", "AdaptationResult"]


@dataclass(frozen=True)
class AdaptationReport:
    """What one adaptation did, and how long it took.

    Attributes
    ----------
    ok : bool
        True when a new certified policy was produced.
    reason : str
        Why not (empty when ``ok``).
    start_pose, target_pose : (7,) or None
        New start and target end-effector poses (base frame), None if validation failed.
    joint_displacement : (K-1,) [m]
        Distance each position joint moved from its nominal place.
    elastic_displacement : (K-1,) [m]
        Distance of each position joint from where the rigid (end-object-centric)
        transform would put it: the elastic part of the motion.
    shape_error : float
        Relative Laplacian residual of the position chain
        ``|L p' - R Delta| / |Delta|`` (0 for a rigid motion).
    orientation_joint_displacement : (K-1,) [rad]
        Rotation angle between each orientation joint and its rigidly moved nominal.
    orientation_shape_error : float
        Relative Laplacian residual of the orientation chain (chart).
    target_error : (float, float)
        Distance [m] and angle [rad] between the new attractor and the task target (0
        up to rounding).
    certificate : CertificateReport or None
    joint_positions : (K-1, 3) [m]
        Where the position joints are (base frame): the edited chain's; empty when the
        adapter does not say.
    latency_s : float
        Wall-clock time of the whole call [s].
    stage_latency_s : mapping stage -> [s]
        Time of each stage of the adapter (the elastic policy's are
        :data:`emp_core.adapt.elastic.STAGES`).
    """

    ok: bool
    reason: str = ""
    start_pose: NDArray[np.float64] | None = None
    target_pose: NDArray[np.float64] | None = None
    joint_displacement: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    elastic_displacement: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    shape_error: float = float("nan")
    orientation_joint_displacement: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    orientation_shape_error: float = float("nan")
    target_error: tuple[float, float] = (float("nan"), float("nan"))
    certificate: CertificateReport | None = None
    joint_positions: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    latency_s: float = 0.0
    stage_latency_s: Mapping[str, float] = field(default_factory=dict)

    def summary(self) -> str:
        if not self.ok:
            return f"adaptation FAILED ({self.latency_s * 1e3:.2f} ms): {self.reason}"
        jd = float(np.max(self.joint_displacement)) if self.joint_displacement.size else 0.0
        return (
            f"adapted in {self.latency_s * 1e3:.2f} ms: max joint displacement {jd * 1e3:.1f} mm, "
            f"shape error {self.shape_error:.3g} (orientation {self.orientation_shape_error:.3g})"
        )


@dataclass(frozen=True, eq=False)
class AdaptationResult:
    """``policy``: the certified policy to serve (the last valid one if ``report.ok`` is False).

    (An entry of :meth:`emp_core.tasks.sequencer.SegmentAdapters.adapt`, a
    :class:`~emp_core.tasks.sequencer.SegmentResult`, has a None ``policy`` when its adapter
    raised instead of reporting: nothing to serve.)
    """

    policy: Se3Policy | None
    report: AdaptationReport

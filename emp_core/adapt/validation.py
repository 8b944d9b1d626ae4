"""Checks of the poses an adapter is given, and of a task against the policy it adapts.

:class:`PoseValidator` checks externally supplied poses (object poses from perception, the
robot's pose) at the boundary of an adaptation and raises
:class:`~emp_core.exceptions.AdaptationError` with a clear reason, which the adapter turns
into a failure report. :func:`check_consistency` checks, once at construction, that a task
and a policy describe the same motion.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from emp_core.exceptions import AdaptationError, InvalidInputError
from emp_core.geometry.rotations import quaternion_distance

__all__ = [
    "PoseValidator",
    "check_consistency",
    "DEFAULT_WORKSPACE",
    "DEFAULT_QUATERNION_TOL",
    "DEFAULT_CONSISTENCY_TOL",
]

#: Default workspace box [m] (base frame, lower and upper corners) for object poses and
#: the derived start / target end-effector positions. A Franka reaches ~0.86 m; the box
#: is generous on purpose (it catches unit errors and garbage, not reachability).
DEFAULT_WORKSPACE = ((-1.5, -1.5, -1.0), (1.5, 1.5, 2.0))
#: Accepted deviation of an input quaternion's norm from 1 (then renormalised).
DEFAULT_QUATERNION_TOL = 1e-3
#: Tolerance [m] / [rad] between the task's nominal start/end and the policy's.
DEFAULT_CONSISTENCY_TOL = (1e-3, np.deg2rad(0.5))


class PoseValidator:
    """Checks of externally supplied poses (shared by the EMP and the rigid baseline).

    Parameters
    ----------
    workspace : ((3,), (3,))
        Lower and upper corners [m] of the accepted box (base frame).
    quaternion_tol : float
        Accepted ``| |q| - 1 |``; within it the quaternion is normalised.
    """

    def __init__(
        self, workspace: Any = DEFAULT_WORKSPACE, quaternion_tol: float = DEFAULT_QUATERNION_TOL
    ):
        box = np.asarray(workspace, dtype=float)
        if box.shape != (2, 3) or not np.all(np.isfinite(box)) or np.any(box[0] >= box[1]):
            raise InvalidInputError(
                f"Expected workspace ((xmin, ymin, zmin), (xmax, ymax, zmax)), got {workspace}"
            )
        tol = float(quaternion_tol)
        if not np.isfinite(tol) or tol <= 0.0 or tol >= 1.0:
            raise InvalidInputError(f"Expected 0 < quaternion_tol < 1, got {quaternion_tol}")
        self.workspace = box
        self.quaternion_tol = tol

    def pose(self, value: Any, name: str) -> NDArray[np.float64]:
        """Checked copy (7,) with unit quaternion; raises AdaptationError with a clear reason."""
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError) as exc:
            raise AdaptationError(f"{name}: not a numeric pose ({exc})") from exc
        if arr.shape != (7,):
            raise AdaptationError(
                f"{name}: expected a pose with shape (7,) (x, y, z, qx, qy, qz, qw), "
                f"got shape {arr.shape}"
            )
        if not np.isfinite(arr).all():
            raise AdaptationError(f"{name}: pose contains NaN/inf: {arr}")
        q = arr[3:]
        n = math.sqrt(float(q.dot(q)))  # = np.linalg.norm(q)
        if abs(n - 1.0) > self.quaternion_tol:
            raise AdaptationError(
                f"{name}: quaternion norm {n:.6g} is not 1 (tolerance {self.quaternion_tol:g})"
            )
        arr[3:] /= n
        self.position(arr[:3], name)
        return arr

    def position(self, x: NDArray[np.float64], name: str) -> None:
        """Raise AdaptationError unless the position ``x`` (3,) [m] is inside the workspace."""
        lo, hi = self.workspace
        # on floats (the same comparisons as (x < lo).any() or (x > hi).any())
        xs = x.tolist()
        if any(v < a for v, a in zip(xs, lo.tolist(), strict=True)) or any(
            v > b for v, b in zip(xs, hi.tolist(), strict=True)
        ):
            raise AdaptationError(
                f"{name}: position {np.round(x, 4).tolist()} m is outside the workspace box "
                f"{lo.tolist()} .. {hi.tolist()} m"
            )

    def object_poses(
        self, object_poses: Any, names: tuple[str, ...]
    ) -> dict[str, NDArray[np.float64]]:
        """Checked copies of the poses of the objects ``names`` (extra entries are ignored)."""
        if not isinstance(object_poses, Mapping):
            raise AdaptationError(
                "object_poses must be a mapping name -> pose (7,), "
                f"got {type(object_poses).__name__}"
            )
        out = {}
        for nm in names:
            if nm not in object_poses:
                raise AdaptationError(
                    f"no pose given for object {nm!r} (the task needs {list(names)})"
                )
            out[nm] = self.pose(object_poses[nm], f"pose of object {nm!r}")
        return out


def check_consistency(
    name: str, a: NDArray[np.float64], b: NDArray[np.float64], tol: tuple[float, float]
) -> None:
    """Raise InvalidInputError if the task's nominal ``name`` ("start"/"end") pose ``a`` (7,)
    and the policy's ``b`` (7,) differ by more than ``tol`` = ([m], [rad])."""
    dp = float(np.linalg.norm(a[:3] - b[:3]))
    da = float(quaternion_distance(a[3:], b[3:]))
    if dp > tol[0] or da > tol[1]:
        raise InvalidInputError(
            f"The task's nominal {name} pose differs from the policy's by {dp * 1e3:.3g} mm / "
            f"{np.rad2deg(da):.3g} deg (tolerance {tol[0] * 1e3:g} mm / "
            f"{np.rad2deg(tol[1]):g} deg): "
            "build the task from the same demonstration / attractor as the policy"
        )

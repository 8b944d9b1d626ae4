"""Demonstrations: the typed value object and its preprocessing.

A :class:`Demonstration` is one recorded end-effector trajectory:

* ``t`` (N,) [s], strictly increasing,
* ``positions`` (N, 3) [m], in the robot base frame ``fr3_link0``,
* ``quaternions`` (N, 4), unit (x, y, z, w), base frame,
* ``gripper`` (N,) bool or None (True = closed).

Loaders for the public data sets live in :mod:`emp_core.data.datasets`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core._validate import readonly
from emp_core.exceptions import DemonstrationError
from emp_core.geometry.rotations import (
    check_quaternions,
    quat_conjugate,
    quat_multiply,
    quaternion_distance,
    rotvec_from_quaternion,
)

__all__ = ["Demonstration"]

MIN_SAMPLES = 10


@dataclass(frozen=True)
class Demonstration:
    """One end-effector demonstration (see module docstring for shapes and units).

    Inputs are validated and copied; stored arrays are read-only. Positional dimension
    may be 2 for planar data sets (LASA), in which case ``quaternions`` are identity.
    """

    t: NDArray[np.float64]
    positions: NDArray[np.float64]
    quaternions: NDArray[np.float64]
    gripper: NDArray[np.bool_] | None = None
    name: str = ""
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        x = np.asarray(self.positions, dtype=float)
        q = np.asarray(self.quaternions, dtype=float)
        if t.ndim != 1:
            raise DemonstrationError(f"Expected t with shape (N,), got {t.shape}")
        n = t.shape[0]
        if n < MIN_SAMPLES:
            raise DemonstrationError(f"Demonstration too short: {n} samples, need >= {MIN_SAMPLES}")
        if x.ndim != 2 or x.shape[0] != n or x.shape[1] not in (2, 3):
            raise DemonstrationError(f"Expected positions with shape ({n}, 3), got {x.shape}")
        if q.shape != (n, 4):
            raise DemonstrationError(f"Expected quaternions with shape ({n}, 4), got {q.shape}")
        for nm, a in (("t", t), ("positions", x), ("quaternions", q)):
            if not np.all(np.isfinite(a)):
                bad = int(np.argwhere(~np.isfinite(a.reshape(n, -1)))[0, 0])
                raise DemonstrationError(
                    f"Demonstration {nm} contains NaN/inf (first at sample {bad})"
                )
        if np.any(np.diff(t) <= 0.0):
            i = int(np.argmax(np.diff(t) <= 0.0))
            raise DemonstrationError(
                f"Time stamps must be strictly increasing (violated at sample {i + 1})"
            )
        try:
            q = check_quaternions(q)
        except ValueError as exc:
            raise DemonstrationError(str(exc)) from exc
        g = None
        if self.gripper is not None:
            g = np.asarray(self.gripper).astype(bool)
            if g.shape != (n,):
                raise DemonstrationError(f"Expected gripper with shape ({n},), got {g.shape}")
        object.__setattr__(self, "t", readonly(t))
        object.__setattr__(self, "positions", readonly(x))
        object.__setattr__(self, "quaternions", readonly(q))
        object.__setattr__(self, "gripper", None if g is None else readonly(g))

    @property
    def n_samples(self) -> int:
        return int(self.t.shape[0])

    @property
    def dim(self) -> int:
        """Position dimension (3, or 2 for planar data)."""
        return int(self.positions.shape[1])

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def poses(self) -> NDArray[np.float64]:
        """(N, 7) poses (x, y, z, qx, qy, qz, qw). Only for 3D demonstrations."""
        if self.dim != 3:
            raise DemonstrationError("poses are defined for 3D demonstrations only")
        return np.hstack([self.positions, self.quaternions])

    def velocities(self) -> NDArray[np.float64]:
        """(N, d) linear velocities [m/s] by central finite differences (one-sided at the ends)."""
        return np.gradient(self.positions, self.t, axis=0)

    def angular_velocities(self) -> NDArray[np.float64]:
        """(N, 3) angular velocities [rad/s] in the base (world) frame, by finite differences.

        Central differences ``rotvec(q_{i+1} q_{i-1}^*) / (t_{i+1} - t_{i-1})`` inside,
        one-sided at the ends; independent of the quaternions' signs.
        """
        q = self.quaternions
        t = self.t
        lo = np.concatenate([[0], np.arange(self.n_samples - 2), [self.n_samples - 2]])
        hi = np.concatenate([[1], np.arange(2, self.n_samples), [self.n_samples - 1]])
        rv = rotvec_from_quaternion(quat_multiply(q[hi], quat_conjugate(q[lo])))
        return rv / (t[hi] - t[lo])[:, None]

    def path_length(self) -> float:
        """Length [m] of the piecewise-linear position path."""
        return float(np.sum(np.linalg.norm(np.diff(self.positions, axis=0), axis=1)))

    def rotation_angle(self) -> float:
        """Rotation angle [rad] between the first and the last orientation, in [0, pi]."""
        return float(quaternion_distance(self.quaternions[0], self.quaternions[-1]))

    @classmethod
    def from_arrays(
        cls,
        t: npt.ArrayLike,
        positions: npt.ArrayLike,
        quaternions: npt.ArrayLike | None = None,
        gripper: npt.ArrayLike | None = None,
        name: str = "",
    ) -> Demonstration:
        """Build a demonstration; ``quaternions=None`` means identity orientation throughout."""
        x = np.asarray(positions, dtype=float)
        if quaternions is None:
            quaternions = np.tile([0.0, 0.0, 0.0, 1.0], (len(x), 1))
        return cls(
            t=np.asarray(t, dtype=float),
            positions=x,
            quaternions=np.asarray(quaternions),
            gripper=None if gripper is None else np.asarray(gripper),
            name=name,
        )

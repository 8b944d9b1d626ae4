"""A recorded demonstration as the extraction reads it: time-stamped pose and gripper tracks.

A :class:`DemoRecording` holds the demonstration gripper's tag-body poses as the tracker
published them (base frame), the gripper's opening (:class:`GripperTrack`: width or
open/closed, with the gripper events the extraction cuts at) and every tracked object's poses
(:class:`PoseTrack`), each with its own time stamps. :func:`emp_ros.extract.read_demo_bag`
reads a rosbag2 bag into one.

Poses are (7,) = (x, y, z, qx, qy, qz, qw) [m], scalar-last unit quaternions; times [s].
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core._validate import readonly
from emp_core.exceptions import DemonstrationError, InvalidInputError
from emp_core.robot.fr3 import BASE_FRAME

__all__ = ["DemoRecording", "ExtractionError", "GripperTrack", "PoseTrack"]


class ExtractionError(DemonstrationError):
    """A recording cannot be turned into a task (missing topics, too short, no motion, ...)."""


@dataclass(frozen=True)
class PoseTrack:
    """Time-stamped poses of one body.

    Attributes
    ----------
    t : (N,) stamps [s], non-decreasing.
    poses : (N, 7) body frame in the base frame.
    """

    t: NDArray[np.float64]
    poses: NDArray[np.float64]

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        p = np.asarray(self.poses, dtype=float)
        if t.ndim != 1:
            raise InvalidInputError(f"Expected stamps with shape (N,), got {t.shape}")
        if p.shape != (t.size, 7):
            raise InvalidInputError(f"Expected poses with shape ({t.size}, 7), got {p.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
            raise InvalidInputError("PoseTrack: stamps and poses must be finite")
        if t.size and np.any(np.diff(t) < 0.0):
            raise InvalidInputError("PoseTrack: stamps must be non-decreasing (sort them first)")
        n = np.linalg.norm(p[:, 3:], axis=1)
        if np.any(np.abs(n - 1.0) > 1e-3):
            raise InvalidInputError("PoseTrack: quaternions must have unit norm (within 1e-3)")
        p = p.copy()
        p[:, 3:] /= n[:, None]
        object.__setattr__(self, "t", readonly(t, float))
        object.__setattr__(self, "poses", readonly(p, float))

    @property
    def n(self) -> int:
        return int(self.t.size)


@dataclass(frozen=True)
class GripperTrack:
    """Time-stamped gripper state.

    Attributes
    ----------
    t : (M,) stamps [s], non-decreasing.
    closed : (M,) bool, True = closed.
    width : (M,) opening [m], or None when only open/closed is known.
    """

    t: NDArray[np.float64]
    closed: NDArray[np.bool_]
    width: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        c = np.asarray(self.closed).astype(bool)
        if t.ndim != 1 or c.shape != t.shape:
            raise InvalidInputError(
                f"Expected t and closed with equal shapes (M,), got {t.shape}, {c.shape}"
            )
        if not np.all(np.isfinite(t)) or (t.size and np.any(np.diff(t) < 0.0)):
            raise InvalidInputError("GripperTrack: stamps must be finite and non-decreasing")
        object.__setattr__(self, "t", readonly(t, float))
        object.__setattr__(self, "closed", readonly(c, bool))
        if self.width is not None:
            w = np.asarray(self.width, dtype=float)
            if w.shape != t.shape or not np.all(np.isfinite(w)):
                raise InvalidInputError(
                    f"Expected finite widths with shape {t.shape}, got {w.shape}"
                )
            object.__setattr__(self, "width", readonly(w, float))

    @classmethod
    def from_widths(
        cls, t: npt.ArrayLike, width: npt.ArrayLike, closed_below: float
    ) -> GripperTrack:
        """A track from widths [m]: closed where ``width < closed_below`` [m]."""
        w = np.asarray(width, dtype=float)
        return cls(t=t, closed=w < float(closed_below), width=w)

    def closed_at(self, t: npt.ArrayLike) -> NDArray[np.bool_]:
        """State at times ``t`` (the last sample at or before each; the first one before it)."""
        idx = np.searchsorted(self.t, np.asarray(t, dtype=float), side="right") - 1
        return self.closed[np.clip(idx, 0, self.t.size - 1)]

    def opening_start(self, k: int) -> float:
        """When the opening that crosses to "open" at sample ``k`` began [s].

        With a width signal: the last sample before ``k`` from which the width rose
        monotonically (the gripper started opening before it crossed the threshold).
        """
        if self.width is None:
            return float(self.t[k])
        j = k
        while j > 0 and self.width[j - 1] < self.width[j] - 1e-6:
            j -= 1
        return float(self.t[j])

    def width_at(self, t: float) -> float | None:
        if self.width is None:
            return None
        i = int(np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.t.size - 1))
        return float(self.width[i])


@dataclass(frozen=True)
class DemoRecording:
    """One recorded demonstration (see the module docstring).

    Attributes
    ----------
    gripper : PoseTrack
        The demonstration gripper's tag-body frame in the base frame.
    objects : mapping name -> PoseTrack
        Tracked objects (their frames in the base frame).
    gripper_state : GripperTrack or None
    base_frame : str
    source : str
        Where it came from (bag path), for reports.
    """

    gripper: PoseTrack
    objects: Mapping[str, PoseTrack] = field(default_factory=dict)
    gripper_state: GripperTrack | None = None
    base_frame: str = BASE_FRAME
    source: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.gripper, PoseTrack):
            raise InvalidInputError("DemoRecording.gripper must be a PoseTrack")
        if self.gripper_state is not None and not isinstance(self.gripper_state, GripperTrack):
            raise InvalidInputError("DemoRecording.gripper_state must be a GripperTrack or None")
        objs = dict(self.objects)
        for k, v in objs.items():
            if not isinstance(v, PoseTrack):
                raise InvalidInputError(f"DemoRecording.objects[{k!r}] must be a PoseTrack")
        object.__setattr__(self, "objects", objs)

"""What the simulator node accepts from its subscriptions (ROS-free): torque tags, inputs.

Torque commands may carry the stamp of the joint state they answer (the tag: ``layout.dim[0]``
of the Float64MultiArray with label :data:`STAMP_TAG`, ``size`` = seconds, ``stride`` =
nanoseconds). :class:`CommandGate` decides whether a tagged command is applied:

* lockstep (exact matching): only an answer to the state just published, stamp ``t_k``;
  tagged answers to another stamp are dropped as stale (``lockstep_stale``).
* realtime: a tag ``t_c`` is accepted at simulated time ``t`` if ``t - max_age <= t_c <= t``,
  i.e. it answers a state already published and not older than ``command_max_age_s``;
  otherwise it is dropped as stale (a tag from the future -- e.g. a controller still answering
  a previous simulator run -- also counts in ``future``). The ages of the accepted tags are
  kept (the last :data:`AGES_KEPT`) for the status.

An untagged command is always current. :class:`BrakeWatch` says when the brake's release
and a new command timeout are worth a log line. The input checks (:func:`gripper_width_command`,
:func:`wrench_in_base`, :func:`set_pose_in_base`) say what the node does with the gripper,
wrench and set-pose messages. Times [ns] of simulated time, widths [m], wrenches (6,) = force
[N], torque [N m], poses (7,) = (x, y, z, qx, qy, qz, qw) in ``fr3_link0``.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import check_pose, matrix_from_quaternion
from emp_core.robot.fr3 import BASE_FRAME, TCP_FRAME

from ..robot import GRIPPER_WIDTH_MAX

__all__ = [
    "STAMP_TAG",
    "AGES_KEPT",
    "CommandGate",
    "BrakeWatch",
    "WRENCH_FRAMES",
    "gripper_width_command",
    "wrench_in_base",
    "set_pose_in_base",
]

#: Label of the layout dimension that tags a torque command with the stamp it answers.
STAMP_TAG = "stamp"
#: How many ages of accepted tags the gate keeps (realtime).
AGES_KEPT = 1000
#: Frames a wrench may be given in ("" = the base frame).
WRENCH_FRAMES = ("", BASE_FRAME, TCP_FRAME)


class CommandGate:
    """Accepts or drops tagged torque commands (module docstring) and counts the drops.

    Parameters
    ----------
    lockstep : bool
        Exact matching (lockstep mode) or the realtime age window.
    max_age_s : float
        Realtime: the oldest accepted tag [s] of simulated time (``command_max_age_s``).

    Attributes
    ----------
    stale : int
        Tagged commands dropped (both modes); ``lockstep_stale`` of them in lockstep,
        ``future`` of them tagged after the simulated time of their arrival (realtime).
    max_age_ns : int
        The realtime age window [ns] (changeable at runtime with :meth:`set_max_age`).
    """

    def __init__(self, lockstep: bool, max_age_s: float) -> None:
        self.lockstep = bool(lockstep)
        self.max_age_ns = 0
        self.set_max_age(max_age_s)
        self.stale = 0
        self.lockstep_stale = 0
        self.future = 0
        self._ages_ns = np.zeros(AGES_KEPT, dtype=np.int64)
        self._n_ages = 0

    def set_max_age(self, max_age_s: float) -> None:
        """Set the realtime age window [s]."""
        self.max_age_ns = int(round(max_age_s * 1e9))

    def accept(self, tag_ns: int, pending_ns: int, t_ns: int) -> bool:
        """True if a command tagged ``tag_ns`` is applied; False (counted) if it is dropped.

        ``pending_ns``: stamp of the state last published (lockstep); ``t_ns``: the simulated
        time of the arrival (realtime) [ns].
        """
        if self.lockstep:
            if tag_ns != pending_ns:  # exact matching: answers another state
                self.stale += 1
                self.lockstep_stale += 1
                return False
            return True
        if tag_ns > t_ns or t_ns - tag_ns > self.max_age_ns:
            self.stale += 1
            if tag_ns > t_ns:
                self.future += 1
            return False
        ages = self._ages_ns
        ages[self._n_ages % ages.size] = t_ns - tag_ns
        self._n_ages += 1
        return True

    def ages_ns(self) -> NDArray[np.int64]:
        """Ages [ns] of the last accepted tags (at most :data:`AGES_KEPT`; a view, unordered)."""
        return self._ages_ns[: min(self._n_ages, self._ages_ns.size)]


class BrakeWatch:
    """The brake as the node reports it: released by a valid command, engaged again by a
    rejected command or a command timeout; and when the last valid command came.

    Parameters
    ----------
    now : float
        Wall time [s] at start (the node starts braked, as if a command had just come).
    """

    def __init__(self, now: float) -> None:
        self.last_valid_wall = now
        self._was_braking = True
        self._seen_timeouts = 0

    def rejected(self) -> None:
        """A rejected command engaged the brake."""
        self._was_braking = True

    def valid(self, now: float) -> bool:
        """A valid command came at wall time ``now`` [s]; True if it released the brake."""
        self.last_valid_wall = now
        released = self._was_braking
        self._was_braking = False
        return released

    def braked(self, timeouts: int) -> bool:
        """Physics steps braked; ``timeouts``: the simulator's command timeouts so far. True if
        one of them is new."""
        self._was_braking = True
        if timeouts > self._seen_timeouts:
            self._seen_timeouts = timeouts
            return True
        return False


def gripper_width_command(width: float) -> float | None:
    """The commanded gripper width [m] clamped to [0, ``GRIPPER_WIDTH_MAX``]; None if not
    finite (rejected)."""
    w = float(width)
    if not math.isfinite(w):
        return None
    return min(max(w, 0.0), GRIPPER_WIDTH_MAX)


def wrench_in_base(
    wrench: npt.ArrayLike, frame: str, tcp2base_quat: npt.ArrayLike | None = None
) -> NDArray[np.float64] | None:
    """The wrench (6,) in ``fr3_link0``; None if it is not finite or ``frame`` is not one of
    :data:`WRENCH_FRAMES` (rejected).

    A wrench in the TCP frame is rotated by the TCP orientation ``tcp2base_quat`` (4,) (xyzw;
    required for that frame).
    """
    w = np.asarray(wrench, dtype=float)
    if not np.all(np.isfinite(w)) or frame not in WRENCH_FRAMES:
        return None
    if frame == TCP_FRAME:
        R = matrix_from_quaternion(tcp2base_quat)
        w = np.concatenate([R @ w[:3], R @ w[3:]])
    return w


def set_pose_in_base(pose: npt.ArrayLike, frame: str) -> NDArray[np.float64]:
    """The checked pose (7,) of a set-pose request given in ``frame`` ("" or ``fr3_link0``).

    Raises
    ------
    InvalidInputError
        Another frame, or not a pose (the message says why).
    """
    if frame not in ("", BASE_FRAME):
        raise InvalidInputError(f"frame {frame!r} is not {BASE_FRAME!r}")
    return check_pose(pose)

"""Which segments of a multi-step task a pose update re-morphs (logic of
:class:`~emp_core.tasks.sequencer.SegmentAdapters`).

A segment's morph is a function of its *inputs* alone (the elastic and rigid adapters are
deterministic; ``warm_start`` is off by default): the ``object2base`` poses (7,) of the objects
its task names (:attr:`emp_core.tasks.task.Task.objects`: the end object, and the start object
of an object start) and, for a robot start, the start pose (7,) passed to the adapter (the
robot pose for the active segment, the previous segment's served attractor for one to come).
A segment whose inputs did not change keeps the policy it serves instead of being solved
again for the same answer.

Snapping
--------
Each object pose (and the robot pose) is kept at the value of its last *change*
(:class:`PoseSnapper`): a new measurement replaces it only when it moved at least
``min_change = (metres, radians)`` from it (position distance, or rotation angle; the rule of
:func:`emp_core.control.policy_serving.poses_moved`). Every segment reads the one snapped
pose of an object, so the chain stays exact: segment i starts in the frame of segment i-1's
end object, and both are computed from the same pose of it, whichever of the two was
re-morphed. A segment is re-morphed when its snapped inputs differ, bit for bit, from those of
the morph it serves (:func:`same_inputs`); otherwise that policy is reused. Hence:

* the first call has no morph to compare with: every segment morphs;
* when every input moved, every snapped value is the new measurement and every segment morphs
  with exactly the inputs of an unconditional re-morph: the results are identical;
* a failed morph leaves the segment's record alone: it serves its last certified policy and is
  morphed again at the next update (its inputs still differ from the served morph's);
* ``min_change=None``: no snapping and no reuse (every segment morphs at every update, the
  behaviour before reuse existed); ``(0, 0)``: reuse only for bit-identical inputs.

Rigid moves: when a segment's snapped inputs are its last morph's all moved by one rigid
motion (:func:`common_motion`, to 1e-9 m / rad), :class:`~emp_core.tasks.sequencer.SegmentAdapters`
serves that morph moved by it instead of morphing (certified; equal to the morph to the
solver's tolerance, not bit for bit: :mod:`emp_core.adapt.rigid`). The two bullets above that
say "identical" hold for the segments that are morphed.

The default, :data:`DEFAULT_MIN_CHANGE` = 1 mm / 0.5 deg
-------------------------------------------------------
* Below the tracker's accuracy (``benchmarks.tracking``: published tag poses within
  1.4-1.9 mm / 0.6 deg of the truth at 0.5-1.0 m): a smaller move cannot be told from the
  measurement error, and re-morphing for it chases noise.
* A reused segment's goal is off the goal at the newest poses by at most
  ``1 mm + r * 8.7e-3`` (r: the keypose's distance from its object's origin; at most 0.17 m in
  the pick and place, the retreat above the box: 2.5 mm) and 0.5 deg, a quarter of the
  sequencer's 1 cm completion tolerance and a tenth of its 5 deg: a robot at a reused attractor
  still completes at the newest goal
  (:meth:`~emp_core.tasks.sequencer.TaskSequencer.set_object_poses`).
* The pose gate (:class:`emp_core.control.pose_gate.PoseGate`) lets single steps of up to
  0.15 m / 0.8 rad through (and confirmed jumps beyond): every such step is 150x / 90x this
  threshold and re-morphs. The policy node's ``min_pose_change_m`` / ``_rad``
  (0.2 mm / 1e-3 rad) decide whether a pose set is submitted at all; a submitted set whose
  moves are all below this threshold re-morphs nothing (microseconds).

Object symmetries: the poses compared are those the policy is adapted to -- for an object with
a symmetry group, the equivalent chosen by the caller
(:class:`emp_core.control.policy_serving.ObjectSymmetries`, with its hysteresis). A measurement
turned by a symmetry of the object maps to the same canonical pose and re-morphs nothing; a
switch to another equivalent changes the grasp and re-morphs the segments that use the object.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from emp_core.adapt.adapter import MOVED_INPUT_TOL
from emp_core.adapt.rigid import RigidMotion
from emp_core.exceptions import InvalidInputError

__all__ = [
    "DEFAULT_MIN_CHANGE",
    "check_min_change",
    "PoseSnapper",
    "same_inputs",
    "common_motion",
]

#: Default re-morph threshold ([m], [rad]) of a segment's inputs (module docstring).
DEFAULT_MIN_CHANGE = (1e-3, float(np.deg2rad(0.5)))


def check_min_change(value: Any) -> tuple[float, float] | None:
    """``min_change`` as (metres >= 0, radians >= 0), or None (no reuse).

    Raises InvalidInputError for anything else.
    """
    if value is None:
        return None
    arr = np.asarray(value, dtype=float) if not isinstance(value, str) else np.zeros(0)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
        raise InvalidInputError(
            f"Expected min_change = (metres >= 0, radians >= 0) or None, got {value!r}"
        )
    return float(arr[0]), float(arr[1])


def _valid_pose(value: Any) -> NDArray[np.float64] | None:
    """``value`` as a float (7,) array if finite with a non-zero quaternion, else None."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        return None
    if arr.shape != (7,):
        return None
    v = arr.tolist()  # the checks on floats (~5x cheaper than numpy's for 7 numbers)
    if not all(map(math.isfinite, v)):
        return None
    if not math.sqrt(v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]) > 0.0:
        return None
    return arr


class PoseSnapper:
    """Poses kept at the value of their last change of at least ``min_change`` (module docstring).

    Parameters
    ----------
    min_change : (float, float)
        [m], [rad]: a pose replaces the kept one when it moved at least this far or turned at
        least this much from it.
    """

    def __init__(self, min_change: tuple[float, float]) -> None:
        self.min_change = min_change
        # name -> (kept pose, its position and unit quaternion as floats)
        self._kept: dict[str, tuple[NDArray[np.float64], list[float], tuple[float, ...]]] = {}

    def snap(self, name: str, value: Any) -> Any:
        """The pose to use for ``name`` given the measurement ``value`` (7,).

        The kept pose (a read-only (7,) array) when ``value`` is within ``min_change`` of it,
        else ``value`` itself (a read-only copy, kept from now on). A malformed ``value``
        (wrong shape, non-finite, zero quaternion) is returned as given and forgets the kept
        pose: the adapter reports it, and the next valid pose counts as a change.
        """
        pose = _valid_pose(value)
        if pose is None:
            self._kept.pop(name, None)
            return value
        v = pose.tolist()
        x, q = v[:3], _unit(v[3:])
        kept = self._kept.get(name)
        if kept is not None and not self._moved(x, q, kept[1], kept[2]):
            return kept[0]
        pose.setflags(write=False)
        self._kept[name] = (pose, x, q)
        return pose

    def _moved(self, x: list[float], q: tuple[float, ...], kx: list[float], kq) -> bool:
        """Whether position ``x`` / unit quaternion ``q`` (floats) moved at least
        ``min_change`` from the kept ``kx`` / ``kq``: the position distance, then the
        rotation angle ``2 acos(|q . kq|)`` (:func:`~emp_core.geometry.rotations.quaternion_distance`)."""
        dm, dr = self.min_change
        d0, d1, d2 = x[0] - kx[0], x[1] - kx[1], x[2] - kx[2]
        if math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) >= dm:
            return True
        dot = abs(q[0] * kq[0] + q[1] * kq[1] + q[2] * kq[2] + q[3] * kq[3])
        return 2.0 * math.acos(min(dot, 1.0)) >= dr

    def clear(self) -> None:
        """Forget every kept pose (the next measurement of each counts as a change)."""
        self._kept.clear()


def _unit(q: list[float]) -> tuple[float, ...]:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def same_inputs(a: Sequence[Any] | None, b: Sequence[Any] | None) -> bool:
    """True when two segments' input tuples are equal bit for bit.

    Entries are (7,) float arrays, None (no robot start pose) or strings (names); anything
    else (a missing object, a malformed pose) never compares equal, so such a segment is
    always re-morphed (and its adapter reports the problem).
    """
    if a is None or b is None or len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        if (x is None and y is None) or (isinstance(x, str) and isinstance(y, str) and x == y):
            continue
        if not (
            isinstance(x, np.ndarray)
            and isinstance(y, np.ndarray)
            and x.dtype == np.float64
            and y.dtype == np.float64
            and x.shape == y.shape == (7,)
            # = np.array_equal on floats: -0.0 == 0.0, NaN never equal (tolist makes a new
            # float object per entry, so list equality's identity shortcut never applies)
            and x.tolist() == y.tolist()
        ):
            return False
    return True


def common_motion(old: Sequence[Any] | None, new: Sequence[Any] | None) -> RigidMotion | None:
    """The one rigid motion ``T`` that takes every pose of input tuple ``old`` to the same
    entry of ``new`` (within ``MOVED_INPUT_TOL``, 1e-9 m / 1e-9 rad), or None.

    Entries as for :func:`same_inputs`; names and Nones must be equal, and there must be at
    least one pose (finite, non-zero quaternion). A segment whose objects all moved together
    (in the pick and place the segments in the box's frame alone, when the box moved) is the
    morph it serves moved by ``T`` (:meth:`emp_core.adapt.adapter.PolicyAdapter.adapt_moved`).
    """
    if old is None or new is None or len(old) != len(new):
        return None
    pairs: list[tuple[list[float], list[float]]] = []
    for x, y in zip(old, new, strict=True):
        if (x is None and y is None) or (isinstance(x, str) and isinstance(y, str) and x == y):
            continue
        a, b = _pose_floats(x), _pose_floats(y)
        if a is None or b is None:
            return None
        pairs.append((a, b))
    if not pairs:
        return None
    still = [a == b for a, b in pairs]
    if any(still) and not all(still):
        return None  # one pose stayed, another moved: no common motion (the common case)
    first = pairs[0]
    motion = RigidMotion.between(np.array(first[0]), np.array(first[1]))
    tol = (MOVED_INPUT_TOL, MOVED_INPUT_TOL)
    for a, b in pairs[1:]:
        if not motion.takes(np.array(a), np.array(b), tol):
            return None
    return motion


def _pose_floats(value: Any) -> list[float] | None:
    """A float64 (7,) pose as 7 floats with a unit quaternion, or None (anything else,
    non-finite, zero quaternion)."""
    if not (isinstance(value, np.ndarray) and value.shape == (7,) and value.dtype == np.float64):
        return None
    v = value.tolist()
    if not all(math.isfinite(c) for c in v):
        return None
    n = math.sqrt(v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6])
    if not n > 0.0:
        return None
    return v[:3] + [c / n for c in v[3:]]

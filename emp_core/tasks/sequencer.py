"""Multi-step tasks: one elastic policy per segment, activated one at a time.

A multi-step task (e.g. pick and place) is a chain of goal-directed segments (see
:mod:`emp_core.data.segmentation` and :mod:`emp_core.tasks.taskfile`), each with its own certified
SE(3) policy whose attractor is the segment's sub-goal. As in the EMP paper, the
activation is one-hot: segment i drives the robot until the end-effector reaches its
attractor (position error below ``position_tol`` [m] AND orientation error below
``orientation_tol`` [rad]); then segment i's gripper command (``gripper_after``, a width
[m]) fires -- only then -- and segment i + 1 becomes active. After the last segment the
sequencer is *finished* and keeps serving the last policy (which holds the robot at the
final goal).

Two halves, so that a control loop and an adaptation worker (thread or child process) can
share the work:

* :class:`SegmentAdapters` (adaptation side, may live in a child process):
  ``adapt(object_poses, robot_pose, first_segment=i)`` brings segments ``i .. n-1`` up to
  date with the object poses and returns one :class:`SegmentResult` per segment: re-morphed
  if the segment's inputs changed, else its served policy reused (see "Re-morphing only what
  changed" below). Finished segments (``< i``) are left alone.
* :class:`TaskSequencer` (control side): holds the served policy of every segment (only
  certified ones are ever installed), the activation state and the hand-over rule.
  :meth:`TaskSequencer.step` is cheap (two distances) and is meant for the control path;
  :meth:`TaskSequencer.adapt` has the adapter interface of
  :class:`~emp_core.adapt.runtime.AdaptiveServer` (``adapt(object_poses, robot_pose=None)``
  returning an object with ``policy`` and ``report``) and forwards to the adaptation side
  with the currently active segment, then installs the certified results for the segments
  still active or to come. The returned ``policy`` is the active segment's.

Start of segment i + 1
----------------------
A segment's start is given by its :class:`~emp_core.tasks.task.Task`:

* ``{"type": "object", ...}`` (what :func:`emp_core.tasks.multistep.learn_multistep_task`
  writes for i > 0: the previous segment's keypose in the previous segment's end-object
  frame). The start moves with that object, i.e. it is the previous segment's *target*;
  the robot is within the activation tolerances of it when the segment activates.
* ``{"type": "robot"}``: for the active segment the robot pose passed to :meth:`adapt` is
  used -- the node passes the robot pose *at activation* (:attr:`TaskSequencer.activation_pose`;
  for segment 0 the robot's start pose); for a segment still to come the previous
  segment's adapted target pose stands in for it (where the robot will be).

Either way the served DS is globally convergent to its attractor, so the start only shapes
the path; a robot that is off the previous goal (e.g. pushed away) still converges.

Completion against the newest object poses
------------------------------------------
A served policy lags the object poses by one adaptation (milliseconds when warm, longer
while the adaptation worker starts up or the machine is loaded). Its attractor alone must
therefore not decide that a segment is done: a gripper that opens at the attractor of a
policy adapted to where the box WAS drops the cube beside it. With
:meth:`TaskSequencer.set_object_poses` (the node calls it with every accepted pose set)
a segment completes only when the robot is within the tolerances of BOTH its served
attractor and its goal computed from the newest poses (``task.end_pose``). A robot that
reached a stale attractor waits there (still converged, zero velocity) until the
adaptation to the new poses is installed, then moves on and completes. Without object
poses (or for the ``nominal`` method, which never adapts) the attractor alone decides.

Re-morphing only what changed
-----------------------------
A segment's morph depends only on the poses of the objects its task names and, for a robot
start, its start pose. :class:`SegmentAdapters` keeps every pose at the value of its last
change of at least ``min_change`` (default 1 mm / 0.5 deg, :data:`DEFAULT_MIN_CHANGE`) and
re-morphs a segment only when these inputs differ from those of the morph it serves; the
others keep their policy (``SegmentResult.reused``; :attr:`SequencerReport.reused`). In the
6-segment pick and place (robot -> cube_a -> box -> box -> cube_b -> box -> box) a move of
``cube_a`` re-morphs segments 0 and 1, of ``cube_b`` 3 and 4, of the box 1-5, a new robot
start segment 0 only. Every segment reads the same kept pose of an object, so a segment's
start (in the previous segment's end frame) and the previous segment's end stay computed from
one pose of that object. When every input moved, every segment is re-morphed with exactly the
inputs of an unconditional re-morph (``min_change=None``): the same policies.

A segment whose inputs all moved by ONE rigid motion since its last morph -- in the pick and
place, segments 2 and 5 (in the box's frame alone) when the box moves -- is not morphed
again: it is served that morph moved by the motion (``rigid_moves``,
:meth:`~emp_core.adapt.adapter.PolicyAdapter.adapt_moved`, certified like a morph;
``SegmentResult.moved``, :attr:`SequencerReport.moved`). The morph is equivariant, so this is
its result to the solver's tolerance (:mod:`emp_core.adapt.rigid`); a box move then morphs 3
segments, not 5. A move is always made from the last real morph, so none accumulates. The
rules, the first call, failures and object symmetries: :mod:`emp_core.tasks.remorph`.

Gripper events are returned by :meth:`TaskSequencer.step` as :class:`GripperEvent` s
(segment index, width [m], time); after an event the next segment waits ``dwell_s`` [s]
(the completed segment keeps the robot at its goal while the gripper moves).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.adapt.report import AdaptationReport
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import check_pose, quaternion_distance

from .remorph import (
    DEFAULT_MIN_CHANGE,
    PoseSnapper,
    check_min_change,
    common_motion,
    same_inputs,
)

# a segment's (inputs, result) pair
_Served = tuple[tuple[Any, ...], "SegmentResult"]

__all__ = [
    "DEFAULT_POSITION_TOL",
    "DEFAULT_ORIENTATION_TOL",
    "DEFAULT_DWELL_S",
    "DEFAULT_MIN_CHANGE",
    "GripperEvent",
    "StepResult",
    "SequencerReport",
    "SequencerResult",
    "SegmentResult",
    "SegmentAdapters",
    "TaskSequencer",
]

#: Default activation tolerances: position [m] and orientation [rad] error to the attractor.
DEFAULT_POSITION_TOL = 0.01
DEFAULT_ORIENTATION_TOL = float(np.deg2rad(5.0))
#: Default wait [s] after a gripper event before the next segment activates.
DEFAULT_DWELL_S = 0.5


@dataclass(frozen=True)
class GripperEvent:
    """A gripper command fired when ``segment`` completed: ``width`` [m] at time ``t`` [s]."""

    segment: int
    width: float
    t: float


@dataclass(frozen=True)
class StepResult:
    """What :meth:`TaskSequencer.step` did.

    active_segment : index of the segment active after the call
    switched : True when a segment completed in this call
    finished : True once the last segment has completed
    events : gripper commands to send now (in order)
    position_error, orientation_error : [m], [rad] to the active attractor before the call
    """

    active_segment: int
    switched: bool
    finished: bool
    events: tuple[GripperEvent, ...] = ()
    position_error: float = float("nan")
    orientation_error: float = float("nan")


@dataclass(frozen=True)
class SequencerReport:
    """Report of one :meth:`TaskSequencer.adapt` call (AdaptiveServer reads ``ok``/``reason``).

    ok : every re-morphed segment produced a certified policy
    reason : why not (the first failing segment's reason)
    active_segment : the active segment when the adaptation started
    adapted : indices of the segments re-morphed, whose new policy was installed
    moved : those of ``adapted`` whose new policy is their served morph moved rigidly
    reused : indices of the segments whose inputs had not changed: their served policy stays
    failed : indices of the segments re-morphed without success: they keep their last valid
        policy
    certificate : the active segment's certificate report (None if it failed or was finished)
    latency_s : wall time of the call [s]
    segment_reports : index -> the segment adapter's report (for a reused segment: that of the
        morph it serves)

    Every segment still active or to come is in exactly one of ``adapted``, ``reused`` and
    ``failed``.
    """

    ok: bool
    reason: str = ""
    active_segment: int = 0
    adapted: tuple[int, ...] = ()
    failed: tuple[int, ...] = ()
    certificate: Any = None
    latency_s: float = 0.0
    segment_reports: Mapping[int, Any] = field(default_factory=dict)
    reused: tuple[int, ...] = ()
    moved: tuple[int, ...] = ()


@dataclass(frozen=True, eq=False)
class SequencerResult:
    """``policy``: the active segment's certified policy; ``policies``: every segment's."""

    policy: Any
    report: SequencerReport
    policies: tuple[Any, ...] = ()


@dataclass(frozen=True, eq=False)
class SegmentResult:
    """One segment's entry of :meth:`SegmentAdapters.adapt`.

    policy : the policy to serve -- the adapter's result (the last valid policy if the morph
        failed), or for a reused segment the policy it serves; None only when the adapter
        raised (nothing to serve)
    report : the adapter's report (``ok``, ``reason``, ``certificate``, ``latency_s``); for a
        reused segment that of the morph that made ``policy``
    reused : True when the segment was not re-morphed (its inputs had not changed)
    moved : True when the segment's new policy is the morph it served moved rigidly (its
        inputs had all moved by one rigid motion; :meth:`SegmentAdapters.adapt`)
    served_id : which served result this is (a number unique within its SegmentAdapters; a
        reused entry carries that of the result it reuses); 0 for a failed morph
    """

    policy: Any
    report: Any
    reused: bool = False
    moved: bool = False
    served_id: int = 0


def _check_index(value: Any, n: int, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not 0 <= value < n:
        raise InvalidInputError(f"Expected {name} in 0..{n - 1}, got {value!r}")
    return int(value)


class SegmentAdapters:
    """Adaptation side: one adapter per segment (see the module docstring).

    Parameters
    ----------
    adapters : sequence of adapters
        ``adapt(object_poses, robot_pose=None)`` -> result with ``policy`` and ``report``
        (:class:`~emp_core.adapt.elastic.ElasticMotionPolicy`, the rigid baseline, ...), one per
        segment, in order.
    segments : sequence of TaskSegment, optional
        Their tasks say which segments start at the robot (``task.start.type == "robot"``) and
        which objects each segment depends on (``task.objects``); without them every segment
        is treated as having an object start and depending on every object passed.
    min_change : (float, float) or None
        [m], [rad]: a segment is re-morphed only when one of its inputs moved at least this far
        or turned at least this much since the morph it serves (default
        :data:`DEFAULT_MIN_CHANGE`, 1 mm / 0.5 deg; :mod:`emp_core.tasks.remorph`). None:
        every segment is re-morphed at every call.
    rigid_moves : bool
        With ``min_change``: a segment whose inputs all moved by one rigid motion since the
        last morph it served (e.g. a segment in the box's frame alone, when the box moved) is
        served that morph moved by it (``adapter.adapt_moved``, certified; equal to a morph to
        the solver's tolerance, :mod:`emp_core.adapt.rigid`) instead of being morphed again;
        False: morphed. Adapters without ``adapt_moved`` are always morphed.
    """

    def __init__(
        self,
        adapters: Sequence[Any],
        segments: Sequence[Any] | None = None,
        *,
        min_change: tuple[float, float] | None = DEFAULT_MIN_CHANGE,
        rigid_moves: bool = True,
    ) -> None:
        ads = tuple(adapters)
        if not ads:
            raise InvalidInputError("Expected at least one segment adapter")
        for k, a in enumerate(ads):
            if not callable(getattr(a, "adapt", None)):
                raise InvalidInputError(f"Segment adapter {k} has no adapt() method")
        if segments is not None and len(segments) != len(ads):
            raise InvalidInputError(
                f"Expected one segment per adapter ({len(ads)}), got {len(segments)}"
            )
        self._adapters = ads
        self._robot_start = tuple(
            False if segments is None else segments[k].task.start.type == "robot"
            for k in range(len(ads))
        )
        # the objects each segment's morph depends on (None: every object passed)
        self._objects: tuple[tuple[str, ...] | None, ...] = tuple(
            None if segments is None else tuple(segments[k].task.objects)
            for k in range(len(ads))
        )
        self.min_change = check_min_change(min_change)
        self._objects_kept = None if self.min_change is None else PoseSnapper(self.min_change)
        self._robot_kept = None if self.min_change is None else PoseSnapper(self.min_change)
        self.rigid_moves = bool(rigid_moves)
        self._served_ids = 0  # the last served_id handed out
        # per segment: (inputs, result) of the policy it serves, and (inputs, result) of the
        # last morph (the base of a rigid move; the same pair when the policy is that morph)
        self._served: list[tuple[_Served, _Served] | None] = [None] * len(ads)

    @property
    def n_segments(self) -> int:
        return len(self._adapters)

    @property
    def adapters(self) -> tuple[Any, ...]:
        return self._adapters

    def initial_policies(self) -> tuple[Any, ...]:
        """Each adapter's current (certified) policy."""
        return tuple(a.current_policy for a in self._adapters)

    def forget(self) -> None:
        """Forget the served morphs and kept poses: the next call re-morphs every segment."""
        self._served = [None] * self.n_segments
        for kept in (self._objects_kept, self._robot_kept):
            if kept is not None:
                kept.clear()

    def _inputs(self, k: int, poses: Mapping[str, Any], start: Any) -> tuple[Any, ...]:
        """Segment ``k``'s inputs: its objects' poses (task order; without tasks the names
        passed, then their poses), then its start pose for a robot start; a missing object is
        ``()`` (never equal: re-morphed, its adapter reports it)."""
        names = self._objects[k]
        vals: list[Any]
        if names is None:
            names = tuple(sorted(poses))
            vals = [",".join(names), *(poses[n] for n in names)]
        else:
            vals = [poses.get(n, ()) for n in names]
        if self._robot_start[k]:
            vals.append(start)
        return tuple(vals)

    def adapt(
        self,
        object_poses: Mapping[str, npt.ArrayLike],
        robot_pose: npt.ArrayLike | None = None,
        *,
        first_segment: int = 0,
        send_reused: bool = True,
    ) -> dict[int, SegmentResult]:
        """Bring segments ``first_segment .. n-1`` up to date; returns index -> SegmentResult.

        ``robot_pose`` (7,) is the start of ``first_segment`` if it has a robot start; a
        later robot-start segment starts at the previous segment's served target (the
        attractor of its result). A segment whose inputs have not changed since the morph it
        serves is not re-morphed (``reused``; see ``min_change``). An adapter that raises gives
        a result-less entry (``None`` policy, report with ``ok=False``) instead of
        propagating; a failed morph is tried again at the next call.

        ``send_reused=False``: a reused entry carries no policy and no report
        (``SegmentResult(None, None, reused=True)``), for a caller in another process that
        keeps the results it received (:class:`CachedSegmentResults`): only what changed is
        pickled.
        """
        first = _check_index(first_segment, self.n_segments, "first_segment")
        out: dict[int, SegmentResult] = {}
        poses: Mapping[str, Any] = object_poses
        start: Any = None if robot_pose is None else np.array(robot_pose, dtype=float)
        if self._objects_kept is not None and self._robot_kept is not None:
            kept = self._objects_kept
            poses = {str(n): kept.snap(str(n), v) for n, v in object_poses.items()}
            if start is not None:
                start = self._robot_kept.snap("robot", start)
        for k in range(first, self.n_segments):
            rp = start if self._robot_start[k] else None
            served = self._served[k]
            inputs = self._inputs(k, poses, rp) if self.min_change is not None else ()
            if served is not None and same_inputs(served[0][0], inputs):
                last = served[0][1]
                res = SegmentResult(last.policy, last.report, reused=True, served_id=last.served_id)
                out[k] = (
                    res
                    if send_reused
                    else SegmentResult(None, None, reused=True, served_id=last.served_id)
                )
                start = np.asarray(res.policy.attractor_pose, dtype=float)
                continue
            moved = self._move(k, served, inputs, poses, rp) if served is not None else None
            res = self._morph(k, poses, rp) if moved is None else moved
            rep = res.report
            if res.policy is not None and rep is not None and getattr(rep, "ok", False):
                self._served_ids += 1
                res = dataclasses.replace(res, served_id=self._served_ids)
                if self.min_change is not None:
                    base = served[1] if res.moved and served is not None else (inputs, res)
                    self._served[k] = ((inputs, res), base)
            out[k] = res
            pol = res.policy
            start = None if pol is None else np.asarray(pol.attractor_pose, dtype=float)
        return out

    def _move(self, k, served, inputs, poses, rp) -> SegmentResult | None:
        """Segment ``k``'s last morph moved rigidly, if its inputs are that morph's moved by
        one rigid motion and the move succeeds; else None (morph it)."""
        move = getattr(self._adapters[k], "adapt_moved", None)
        if not self.rigid_moves or not callable(move):
            return None
        base_inputs, base = served[1]
        motion = common_motion(base_inputs, inputs)
        if motion is None:
            return None
        try:
            res = move(base, motion, poses, robot_pose=rp)
        except Exception:  # noqa: BLE001 - the morph decides, and reports
            return None
        rep = getattr(res, "report", None)
        if rep is None or not getattr(rep, "ok", False):
            return None  # e.g. a certificate that fails: the morph reports it
        return SegmentResult(res.policy, rep, moved=True)

    def _morph(self, k: int, poses: Mapping[str, Any], rp: Any) -> SegmentResult:
        try:
            res = self._adapters[k].adapt(poses, robot_pose=rp)
        except Exception as exc:  # noqa: BLE001 - reported, never served
            rep = AdaptationReport(ok=False, reason=f"{type(exc).__name__}: {exc}")
            return SegmentResult(None, rep)
        return SegmentResult(getattr(res, "policy", None), getattr(res, "report", None))


class CachedSegmentResults:
    """The calling side of a :class:`SegmentAdapters` in another process (e.g. through a
    :class:`~emp_core.adapt.runtime.ProcessAdapter`): asks for results without the reused
    segments' policies (``send_reused=False``) and fills those in from the results it received
    before, so that an update pickles only the segments that changed (a whole pick and place's
    results are ~49 kB, ~1.7 ms to pickle and ~1.1 ms to unpickle here).

    ``remote.adapt(object_poses, robot_pose, first_segment=i, send_reused=...)`` is the
    SegmentAdapters call; ``n_segments`` its segment count. A reused entry names the result
    it reuses (``served_id``); one this side does not hold (it never received it) is asked for
    again in full, so a policy is never filled in from another result.
    """

    def __init__(self, remote: Any, n_segments: int) -> None:
        self._remote = remote
        self._n = int(n_segments)
        self._last: dict[int, SegmentResult] = {}

    @property
    def n_segments(self) -> int:
        return self._n

    def adapt(
        self,
        object_poses: Mapping[str, npt.ArrayLike],
        robot_pose: npt.ArrayLike | None = None,
        *,
        first_segment: int = 0,
    ) -> dict[int, Any]:
        """:meth:`SegmentAdapters.adapt` of the remote side, reused entries filled in."""
        res = self._remote.adapt(
            object_poses, robot_pose, first_segment=first_segment, send_reused=False
        )
        missing = [
            k
            for k, r in res.items()
            if r.reused and (k not in self._last or self._last[k].served_id != r.served_id)
        ]
        if missing:  # nothing here to fill them with: the same call in full (all reused now)
            full = self._remote.adapt(object_poses, robot_pose, first_segment=first_segment)
            res = {k: full[k] if k in missing else r for k, r in res.items()}
        out: dict[int, Any] = {}
        for k, r in res.items():
            if r.reused and r.policy is None:
                last = self._last[k]
                r = SegmentResult(last.policy, last.report, reused=True, served_id=last.served_id)
            elif r.policy is not None and getattr(r.report, "ok", False):
                self._last[k] = r
            out[k] = r
        return out

    def close(self) -> None:
        close = getattr(self._remote, "close", None)
        if callable(close):
            close()


class TaskSequencer:
    """Control side of a multi-step task (see the module docstring).

    Parameters
    ----------
    adapters : sequence of per-segment adapters, or a :class:`SegmentAdapters`-like object
        Either one adapter per segment (wrapped in a :class:`SegmentAdapters` here), or an
        object whose ``adapt(object_poses, robot_pose=None, first_segment=i)`` returns
        index -> result (a :class:`SegmentAdapters`, or a
        :class:`~emp_core.adapt.runtime.ProcessAdapter` running one in a child process).
    segments : sequence of TaskSegment
        The segments (nominal policies, tasks, ``gripper_after`` widths [m] or None).
    position_tol : float
        [m] activation tolerance on the distance to the active attractor (default 0.01).
    orientation_tol : float
        [rad] activation tolerance on the angle to the active attractor (default 5 deg).
    dwell_s : float
        [s] wait after a gripper event before the next segment activates (default 0.5).
    min_change : (float, float) or None
        [m], [rad]: the re-morph threshold of the :class:`SegmentAdapters` built here from a
        sequence of adapters (default :data:`DEFAULT_MIN_CHANGE`; None: re-morph every
        remaining segment at every call). A :class:`SegmentAdapters`-like ``adapters`` has its
        own.
    """

    def __init__(
        self,
        adapters: Any,
        segments: Sequence[Any],
        *,
        position_tol: float = DEFAULT_POSITION_TOL,
        orientation_tol: float = DEFAULT_ORIENTATION_TOL,
        dwell_s: float = DEFAULT_DWELL_S,
        min_change: tuple[float, float] | None = DEFAULT_MIN_CHANGE,
    ) -> None:
        segs = tuple(segments)
        if not segs:
            raise InvalidInputError("Expected at least one segment")
        if isinstance(adapters, Sequence) and not isinstance(adapters, str | bytes):
            adapters = SegmentAdapters(adapters, segs, min_change=min_change)
        if not callable(getattr(adapters, "adapt", None)):
            raise InvalidInputError("Expected segment adapters with an adapt() method")
        n_ad = getattr(adapters, "n_segments", len(segs))
        if n_ad != len(segs):
            raise InvalidInputError(f"Expected {len(segs)} segment adapters, got {n_ad}")
        for name, val in (("position_tol", position_tol), ("orientation_tol", orientation_tol)):
            if not np.isfinite(float(val)) or float(val) <= 0.0:
                raise InvalidInputError(f"Expected {name} > 0, got {val}")
        if not np.isfinite(float(dwell_s)) or float(dwell_s) < 0.0:
            raise InvalidInputError(f"Expected dwell_s >= 0 [s], got {dwell_s}")
        self._adapter = adapters
        self._segments = segs
        self.position_tol = float(position_tol)
        self.orientation_tol = float(orientation_tol)
        self.dwell_s = float(dwell_s)
        # the served policies: a tuple replaced as a whole (atomic for readers)
        self._policies: tuple[Any, ...] = tuple(s.policy for s in segs)
        self._active = 0
        self._finished = False
        self._wait_until = -np.inf  # dwell after a gripper event
        self._activation_pose: NDArray[np.float64] | None = None
        self._activation_time: float | None = None
        self._lock = threading.Lock()  # serialises installs against activation changes
        self._attractors = tuple(self._attractor(p) for p in self._policies)
        # goals from the newest object poses (None: unknown, the attractor alone decides)
        self._goals: tuple[tuple[NDArray[np.float64], NDArray[np.float64]] | None, ...]
        self._goals = (None,) * len(segs)

    @staticmethod
    def _attractor(policy: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        a = np.asarray(policy.attractor_pose, dtype=float)
        return a[:3].copy(), a[3:].copy()

    # ------------------------------------------------------------------ state
    @property
    def n_segments(self) -> int:
        return len(self._segments)

    @property
    def segments(self) -> tuple[Any, ...]:
        return self._segments

    @property
    def active_segment(self) -> int:
        """Index of the active segment (the last one once finished)."""
        return self._active

    @property
    def finished(self) -> bool:
        """True once the last segment has reached its goal."""
        return self._finished

    @property
    def waiting(self) -> bool:
        """True while the next segment waits for a gripper event to complete (dwell)."""
        return np.isfinite(self._wait_until)

    @property
    def current_policy(self) -> Any:
        """The active segment's certified policy (what the control path evaluates)."""
        return self._policies[self._active]

    @property
    def policies(self) -> tuple[Any, ...]:
        """The served policy of every segment (certified; the nominal one until adapted)."""
        return self._policies

    @property
    def activation_pose(self) -> NDArray[np.float64] | None:
        """(7,) robot pose when the active segment activated (None before the first step)."""
        return None if self._activation_pose is None else self._activation_pose.copy()

    @property
    def goals(self) -> tuple[NDArray[np.float64] | None, ...]:
        """Per segment, the (7,) goal from the newest :meth:`set_object_poses` (None: unknown)."""
        return tuple(None if g is None else np.concatenate(g) for g in self._goals)

    def set_object_poses(self, object_poses: Mapping[str, npt.ArrayLike] | None) -> None:
        """Newest ``object2base`` poses (name -> (7,)): the goals completion is checked against.

        Each segment's goal is its ``task.end_pose`` at these poses; a segment whose end
        object is missing keeps no goal (its attractor alone decides). ``None`` clears all
        goals. Cheap (one pose product per segment); safe to call from any thread.
        """
        if object_poses is None:
            self._goals = (None,) * self.n_segments
            return
        poses = {str(k): check_pose(v, name=f"object pose '{k}'") for k, v in object_poses.items()}
        goals: list[tuple[NDArray[np.float64], NDArray[np.float64]] | None] = []
        for seg in self._segments:
            task = getattr(seg, "task", None)
            if task is None or task.end.object not in poses:
                goals.append(None)
                continue
            g = task.end_pose(poses)
            goals.append((g[:3].copy(), g[3:].copy()))
        self._goals = tuple(goals)

    def reset(self) -> None:
        """Back to segment 0 (policies kept)."""
        with self._lock:
            self._active = 0
            self._finished = False
            self._wait_until = -np.inf
            self._activation_pose = None
            self._activation_time = None

    # ------------------------------------------------------------------ control path
    def errors(self, ee_pose: npt.ArrayLike) -> tuple[float, float]:
        """Position [m] and orientation [rad] error of ``ee_pose`` (7,) to the active attractor."""
        p = check_pose(ee_pose, name="ee_pose")
        return self._errors(p)

    def _errors(self, p: NDArray[np.float64]) -> tuple[float, float]:
        x, q = self._attractors[self._active]
        return float(np.linalg.norm(p[:3] - x)), float(quaternion_distance(p[3:], q))

    def step(self, ee_pose: npt.ArrayLike, t: float | None = None) -> StepResult:
        """Advance the activation with the measured end-effector pose (7,) at time ``t`` [s].

        Cheap (for the control path): two distances, at most one hand-over. ``t`` defaults
        to ``time.monotonic()``; it times the dwell after gripper events. Returns the
        gripper commands to send now (only when a segment completes).
        """
        p = check_pose(ee_pose, name="ee_pose")
        return self.step_impl(p, time.monotonic() if t is None else float(t))

    def step_impl(self, p: NDArray[np.float64], t: float) -> StepResult:
        """Unchecked :meth:`step` (p: (7,) float array with unit quaternion)."""
        if self._activation_pose is None:
            self._activation_pose = p.copy()
            self._activation_time = t
        dx, da = self._errors(p)
        if self._finished:
            return StepResult(self._active, False, True, (), dx, da)
        if np.isfinite(self._wait_until):
            if t < self._wait_until:
                return StepResult(self._active, False, False, (), dx, da)
            with self._lock:
                self._wait_until = -np.inf
                self._activate(self._active + 1, p, t)
            return StepResult(self._active, True, False, (), dx, da)
        if dx > self.position_tol or da > self.orientation_tol:
            return StepResult(self._active, False, False, (), dx, da)
        goal = self._goals[self._active]
        if goal is not None and (
            np.linalg.norm(p[:3] - goal[0]) > self.position_tol
            or quaternion_distance(p[3:], goal[1]) > self.orientation_tol
        ):
            # at the served attractor, but the objects moved since it was adapted: wait
            # for the adaptation to the newest poses (module docstring)
            return StepResult(self._active, False, False, (), dx, da)
        # the active segment reached its goal
        k = self._active
        width = self._segments[k].gripper_after
        events = () if width is None else (GripperEvent(k, float(width), t),)
        with self._lock:
            if k == self.n_segments - 1:
                self._finished = True
            elif events and self.dwell_s > 0.0:
                self._wait_until = t + self.dwell_s
            else:
                self._activate(k + 1, p, t)
        return StepResult(self._active, True, self._finished, events, dx, da)

    def _activate(self, k: int, p: NDArray[np.float64], t: float) -> None:
        self._active = k
        self._activation_pose = p.copy()
        self._activation_time = t

    # ------------------------------------------------------------------ adaptation
    def adapt(
        self, object_poses: Mapping[str, npt.ArrayLike], robot_pose: npt.ArrayLike | None = None
    ) -> SequencerResult:
        """Bring the active segment and the ones to come up to date with ``object_poses``.

        Segments whose inputs changed are re-morphed, the others keep their policy
        (:class:`SegmentAdapters`, ``min_change``).

        Parameters
        ----------
        object_poses : mapping name -> (7,)
            ``object2base`` poses of (at least) the objects the remaining segments use.
        robot_pose : (7,), optional
            Start of the active segment if it has a robot start (pass
            :attr:`activation_pose`); default: the activation pose, if known.

        Returns
        -------
        SequencerResult
            ``policy`` = the active segment's (certified) policy after the install;
            ``report.ok`` False if any re-morphed segment failed (it keeps its last valid
            policy; the others are installed anyway); ``report.adapted`` / ``reused`` /
            ``failed``: which segment was re-morphed, kept or failed.
        """
        t0 = time.perf_counter()
        first = self._active
        if robot_pose is None:
            robot_pose = self.activation_pose
        results = self._adapter.adapt(object_poses, robot_pose, first_segment=first)
        adapted: list[int] = []
        moved: list[int] = []
        reused: list[int] = []
        failed: list[int] = []
        reports: dict[int, Any] = {}
        reason = ""
        with self._lock:
            pols = list(self._policies)
            for k, res in sorted(results.items()):
                rep = getattr(res, "report", None)
                reports[k] = rep
                pol = getattr(res, "policy", None)
                if k < self._active:
                    continue  # finished while we adapted: left alone
                if pol is None or rep is None or not getattr(rep, "ok", False):
                    failed.append(k)
                    if not reason:
                        why = getattr(rep, "reason", "") or "not certified"
                        reason = f"segment {k}: {why}"
                    continue
                # a reused policy is the one served (in this process, the same object)
                pols[k] = pol
                (reused if getattr(res, "reused", False) else adapted).append(k)
                if getattr(res, "moved", False):
                    moved.append(k)
            self._policies = tuple(pols)
            self._attractors = tuple(self._attractor(p) for p in self._policies)
            active = self._active
            policy = self._policies[active]
        installed = active in adapted or active in reused
        cert = getattr(reports.get(active), "certificate", None) if installed else None
        report = SequencerReport(
            ok=not failed,
            reason=reason,
            active_segment=first,
            adapted=tuple(adapted),
            failed=tuple(failed),
            certificate=cert,
            latency_s=time.perf_counter() - t0,
            segment_reports=reports,
            reused=tuple(reused),
            moved=tuple(moved),
        )
        return SequencerResult(policy, report, self._policies)

    def close(self) -> None:
        """Close the adaptation side if it has a ``close`` (e.g. a ProcessAdapter)."""
        close = getattr(self._adapter, "close", None)
        if callable(close):
            close()

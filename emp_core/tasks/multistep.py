"""Learning a multi-segment task from one long demonstration (or a few of the same task).

The command line is :mod:`emp_ros.learn_multistep`.

Steps (:func:`learn_multistep_task`):

1. Segmentation (:func:`emp_core.data.segmentation.segment_demonstration`): the demonstration
   is cut at every gripper event, then UVD finds the sub-goals inside each
   gripper-constant chunk.
2. One certified :class:`~emp_core.ds.policy.Se3Policy` per segment (its sub-demonstration,
   attractor = the segment's final pose), with at least one Gaussian per
   ``max_path_per_component`` (0.1 m) of the segment's path (sampled every 0.1 s): the
   elastic adaptation bends the policy by moving its Gaussians, so one Gaussian stretched
   over 15-20 cm of a reach cannot follow a turned target. (The clustering's automatic K
   follows the changes of the velocity's direction, so a smooth, camera-tracked reach gets
   fewer Gaussians than the same reach with the hand's tremor in it; the floor makes K a
   matter of path length.)
3. The segment's *relevant object*: the object nearest (position) to the segment's final
   end-effector pose, excluding an object held in the hand during the segment (the object
   nearest the end-effector when the gripper closed, until it opens: its frame moves with
   the hand, a goal in it would run away with the robot). The keypose is the final pose
   (the policy's attractor) in that object's frame.
4. Start constraint: segment 0 starts at the robot (``{"type": "robot"}``); segment i > 0
   starts at its first demonstrated pose (= the previous segment's goal, the shared
   boundary frame) expressed in the previous segment's end-object frame, so it moves with
   the previous goal.
5. ``gripper_after`` [m]: ``closed_width`` / ``open_width`` at segments that end with a
   gripper event (the new state), None elsewhere: the sequencer commands the gripper only
   where the demonstrator did.

Objects are given as name -> ``object2base`` pose (7,) = (x, y, z, qx, qy, qz, qw) at
demonstration time (static).

Several demonstrations of the task: each is segmented on its own (steps 1 and 3); they must
give the same number of segments with the same relevant objects (else InvalidInputError
naming the demonstration). Segment k is then learned from the k-th segments of all of them
(:func:`emp_core.tasks.learning.fit_policy_and_labels` on their
:func:`~emp_core.data.demo_set.make_demo_set`: each expressed in the first demonstration's
layout through its own pose of the segment's end object, goals within 5 cm / 25 deg), and
the task's nominal object poses, start keyposes and gripper events are the first
demonstration's. ``objects`` is then one mapping (all recorded in one layout) or one per
demonstration.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "learn_multistep_task",
    "relevant_objects",
    "OPEN_WIDTH",
    "CLOSED_WIDTH",
    "MAX_PATH_PER_COMPONENT",
]

#: Gripper widths [m] commanded after an "open" / "close" event.
OPEN_WIDTH = 0.08
CLOSED_WIDTH = 0.0
#: [m] of a segment's path per Gaussian at most (the floor on the automatic K; step 2).
MAX_PATH_PER_COMPONENT = 0.1


#: [s] sample spacing of the path length the K floor is computed from (step 2)
PATH_STEP_S = 0.1


def _coarse_path_length(demo) -> float:
    """Path length [m] of ``demo``'s positions taken every :data:`PATH_STEP_S` (and the last):
    a hand's tremor or tracking noise at 100 Hz adds 5-50 % to the 10 ms path, not to this."""
    X = np.asarray(demo.positions)
    dt = float(np.median(np.diff(np.asarray(demo.t))))
    n = max(1, int(round(PATH_STEP_S / dt)))
    Y = np.vstack([X[::n], X[-1:]])
    return float(np.sum(np.linalg.norm(np.diff(Y, axis=0), axis=1)))


def _held_objects(demo, positions: Mapping[str, np.ndarray]) -> list[str | None]:
    """Per frame: the object held in the hand (None when the gripper is open)."""
    n = demo.n_samples
    held: list[str | None] = [None] * n
    if demo.gripper is None or not positions:
        return held
    g = np.asarray(demo.gripper, dtype=bool)
    current = None
    for i in range(n):
        if g[i] and (i == 0 or not g[i - 1]):
            x = np.asarray(demo.positions[i])
            current = min(positions, key=lambda k: float(np.linalg.norm(positions[k] - x)))
        elif not g[i]:
            current = None
        held[i] = current
    return held


def relevant_objects(demo, segments, objects: Mapping[str, Any]) -> list[str]:
    """Name of the relevant object of each segment (see the module docstring, step 3)."""
    from emp_core.exceptions import InvalidInputError
    from emp_core.geometry.rotations import check_pose

    if not objects:
        raise InvalidInputError("Expected at least one object (name -> pose (7,))")
    positions = {
        str(k): check_pose(v, name=f"pose of object {k!r}")[:3] for k, v in objects.items()
    }
    held = _held_objects(demo, positions)
    out = []
    for seg in segments:
        inside = {h for h in held[seg.start + 1 : seg.goal_index + 1] if h is not None}
        cands = [k for k in positions if k not in inside] or list(positions)
        x = np.asarray(demo.positions[seg.goal_index])
        out.append(min(cands, key=lambda k: float(np.linalg.norm(positions[k] - x))))
    return out


def learn_multistep_task(
    demo,
    objects: Mapping[str, Any] | Sequence[Mapping[str, Any]],
    *,
    embedding: Any = "object_relative",
    n_components: int | None = None,
    seed: int = 0,
    open_width: float = OPEN_WIDTH,
    closed_width: float = CLOSED_WIDTH,
    segments: Any = None,
    max_path_per_component: float | None = MAX_PATH_PER_COMPONENT,
    symmetries: Mapping[str, str] | None = None,
    **segment_options: Any,
):
    """Segment ``demo`` and learn one :class:`~emp_core.tasks.taskfile.TaskSegment` per segment.

    Parameters
    ----------
    demo : Demonstration or sequence of Demonstration
        The whole (preprocessed, 10 ms) demonstration, base frame, with a gripper signal
        (True = closed) for gripper cuts; or several of the same task (module docstring).
    objects : mapping name -> (7,), or a sequence of them (one per demonstration)
        Object poses at demonstration time, base frame.
    embedding : segmentation embedding (default ``"object_relative"``)
    n_components : Gaussians per segment policy (None: automatic, checked by reproduction:
        :func:`emp_core.ds.reproduction.fit_reproducing`)
    seed : clustering seed
    open_width, closed_width : [m] gripper widths for "open" / "close" events
    segments : list of Segment, optional
        Use these segments instead of segmenting ``demo`` (e.g. the result of
        :func:`emp_core.data.segmentation.segment_demonstration` with a known sub-goal added);
        with several demonstrations, a list of such lists (one per demonstration).
    max_path_per_component : float or None
        [m] with ``n_components=None``, each segment's K is at least
        ``ceil(path length / max_path_per_component)`` (the path sampled every
        :data:`PATH_STEP_S`; module docstring, step 2); None: no floor.
    symmetries : mapping name -> group, optional
        Symmetry groups of objects (e.g. ``{"cube_b": "cube"}``); each segment's task records
        those of its own objects (:attr:`~emp_core.tasks.task.Task.symmetries`). Names that are
        not in ``objects`` raise InvalidInputError.
    **segment_options : passed to :func:`emp_core.data.segmentation.segment_demonstration`

    Returns
    -------
    list of TaskSegment
        In execution order; names ``"<demo>/segment<k>"`` (the first demonstration's).
    """
    from emp_core.data.demo_set import as_demonstrations, make_demo_set
    from emp_core.data.segmentation import segment_demonstration, split_demonstration
    from emp_core.exceptions import InvalidInputError
    from emp_core.geometry.symmetry import parse_symmetries

    from .learning import fit_policy_and_labels
    from .task import task_from_demo
    from .taskfile import TaskSegment

    demos = as_demonstrations(demo)
    layouts = [objects] * len(demos) if isinstance(objects, Mapping) else list(objects)
    if len(layouts) != len(demos) or not all(isinstance(o, Mapping) for o in layouts):
        raise InvalidInputError(
            f"Expected objects as one mapping name -> pose (7,) or one per demonstration "
            f"({len(demos)})"
        )
    groups = parse_symmetries(symmetries)
    if unknown := sorted(k for k in groups if k not in layouts[0]):
        raise InvalidInputError(f"symmetries name {unknown}, which are not among the objects")
    if max_path_per_component is not None and not (
        np.isfinite(max_path_per_component) and max_path_per_component > 0.0
    ):
        raise InvalidInputError(
            f"max_path_per_component: expected a positive length [m] or None, got "
            f"{max_path_per_component!r}"
        )
    objs_all = [{str(k): np.asarray(v, dtype=float) for k, v in o.items()} for o in layouts]
    objs = objs_all[0]
    if segments is not None and len(demos) > 1:
        segs_all = [list(sg) for sg in segments]
        if len(segs_all) != len(demos):
            raise InvalidInputError("Expected one list of segments per demonstration")
    elif segments is not None:
        segs_all = [list(segments)]
    else:
        segs_all = [
            segment_demonstration(d, embedding=embedding, objects=o, **segment_options)
            for d, o in zip(demos, objs_all, strict=True)
        ]
    parts_all = [split_demonstration(d, sg) for d, sg in zip(demos, segs_all, strict=True)]
    names_all = [
        relevant_objects(d, sg, o) for d, sg, o in zip(demos, segs_all, objs_all, strict=True)
    ]
    for j in range(1, len(demos)):
        if names_all[j] != names_all[0]:
            raise InvalidInputError(
                f"Demonstration {j} ({demos[j].name!r}) segments into {names_all[j]} (end objects), "
                f"demonstration 0 ({demos[0].name!r}) into {names_all[0]}: not the same task steps"
            )
    segments = segs_all[0]
    names = names_all[0]
    out = []
    prev_end: str | None = None
    for k, (seg, obj) in enumerate(zip(segments, names, strict=True)):
        sub = parts_all[0][k]
        k_min = 1
        if max_path_per_component is not None:
            k_min = max(1, int(np.ceil(_coarse_path_length(sub) / float(max_path_per_component))))
        if len(demos) == 1:
            data: Any = sub
            stacked = sub
        else:
            data = make_demo_set(
                [p[k] for p in parts_all], object_poses=[o[obj] for o in objs_all]
            )
            stacked = data.stacked()
        policy, labels = fit_policy_and_labels(data, n_components, seed, min_components=k_min)
        used = {obj: objs[obj]}
        if prev_end is not None:
            used[prev_end] = objs[prev_end]
        task = task_from_demo(
            stacked,
            used,
            end_object=obj,
            start_object=prev_end,
            end_pose=policy.attractor_pose,
            name=sub.name,
            symmetries=groups,
        )
        width = None
        if seg.reason == "gripper" and seg.gripper_after is not None:
            width = closed_width if seg.gripper_after else open_width
        out.append(
            TaskSegment(
                policy=policy,
                demo=stacked,
                task=task,
                labels=labels,
                gripper_after=width,
                name=sub.name,
            )
        )
        prev_end = obj
    return out

"""Learning a single-segment task from one or a few preprocessed demonstrations.

A certified :class:`~emp_core.ds.policy.Se3Policy`, the clustering labels the elastic step edits,
and the :class:`~emp_core.tasks.task.Task` that says which object frame holds the motion's end
(the demo's final pose in the end object's frame). The ``emp-learn`` command line
(:mod:`emp_ros.learn`) wraps :func:`learn_task`.

Several demonstrations (of the same task) are first expressed in one object layout and
brought to one goal (:func:`emp_core.data.demo_set.make_demo_set`; each demonstration's end
object pose, when they were recorded in different layouts); the segment's ``demo`` is then
their stacked form (:meth:`~emp_core.data.demo_set.DemoSet.stacked`), which is what the task
file stores and the elastic step moves, and ``policy.meta["demos"]`` records which
demonstrations the policy came from.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from emp_core.data.demo_set import DemoSet
    from emp_core.data.demonstration import Demonstration
    from emp_core.ds.policy import Se3Policy

__all__ = ["fit_policy_and_labels", "learn_task", "load_any_demo", "load_demos"]


def fit_policy_and_labels(
    demo: Demonstration | Sequence[Demonstration] | DemoSet,
    n_components: int | None = None,
    seed: int = 0,
    min_components: int = 1,
) -> tuple[Se3Policy, NDArray[np.int64]]:
    """A certified :class:`~emp_core.ds.policy.Se3Policy` for ``demo`` and its sample labels (N,).

    ``demo``: one demonstration or several of one task (labels of the stacked samples).

    ``n_components=None`` picks K by reproduction
    (:func:`emp_core.ds.reproduction.fit_reproducing`: the automatic K, at least
    ``min_components``, unless its rollout strays from the demonstrated path, then the first
    larger K that follows it). The labels are those of the clustering the returned policy was
    built from (:meth:`~emp_core.ds.policy.Se3Policy.fit_with_labels`; what the elastic policy
    edits).
    """
    from emp_core.ds.policy import Se3Policy
    from emp_core.ds.reproduction import fit_reproducing

    if n_components is None:
        policy, report = fit_reproducing(demo, seed=seed, min_components=min_components)
        return policy, report.labels
    return Se3Policy.fit_with_labels(demo, n_components=n_components, seed=seed)


def learn_task(
    demo,
    *,
    end_object: str = "target",
    end_object_pose=None,
    start_object: str | None = None,
    start_object_pose=None,
    n_components: int | None = None,
    seed: int = 0,
    symmetries=None,
):
    """Learn a single-segment :class:`~emp_core.tasks.taskfile.TaskSegment` from preprocessed demos.

    ``demo`` is one Demonstration or a sequence of them (the first is the reference: its
    start is the task's start). ``end_object_pose`` is the end object's pose (7,) when all
    were recorded in one layout, or one per demonstration (D, 7) when the object was
    elsewhere each time: they are then expressed in the first one's layout (module
    docstring), which is the task's nominal layout. ``start_object_pose`` likewise ((7,)
    or (D, 7); the reference's is used). ``n_components=None`` picks K by reproduction
    (:func:`fit_policy_and_labels`). ``symmetries`` (object -> group, or ``"name:group,
    ..."``) are recorded in the task (:attr:`~emp_core.tasks.task.Task.symmetries`); they
    may name only the end and start objects.
    """
    from emp_core.data.demo_set import as_demonstrations, make_demo_set
    from emp_core.exceptions import InvalidInputError
    from emp_core.geometry.symmetry import parse_symmetries

    from .task import task_from_demo
    from .taskfile import TaskSegment

    demos = as_demonstrations(demo)
    end_poses = None if end_object_pose is None else np.asarray(end_object_pose, dtype=float)
    layouts = None
    if end_poses is not None and end_poses.ndim == 2:
        if end_poses.shape != (len(demos), 7):
            raise InvalidInputError(
                f"Expected end_object_pose with shape (7,) or ({len(demos)}, 7), got "
                f"{end_poses.shape}"
            )
        layouts = list(end_poses)
    per_demo = layouts is not None
    dset = make_demo_set(demos, object_poses=layouts)
    stacked = dset.stacked()
    policy, labels = fit_policy_and_labels(dset, n_components, seed)
    if end_poses is None:
        end_poses = np.concatenate([dset.goal[:3], [0.0, 0.0, 0.0, 1.0]])
    poses = {end_object: end_poses[0] if per_demo else end_poses}
    if start_object is not None:
        if start_object_pose is None:
            start_object_pose = np.concatenate(
                [np.asarray(stacked.positions[0]), [0.0, 0.0, 0.0, 1.0]]
            )
        sp = np.asarray(start_object_pose, dtype=float)
        poses[start_object] = sp[0] if sp.ndim == 2 else sp
    groups = parse_symmetries(symmetries)
    if unknown := sorted(k for k in groups if k not in poses):
        raise InvalidInputError(f"symmetries name {unknown}, which the task does not use")
    task = task_from_demo(
        stacked,
        poses,
        end_object=end_object,
        start_object=start_object,
        end_pose=policy.attractor_pose,
        name=stacked.name,
        symmetries=groups,
    )
    return TaskSegment(policy=policy, demo=stacked, task=task, labels=labels, name=stacked.name)


def load_any_demo(spec: str, **kwargs):
    """A preprocessed demonstration from a file path or ``builtin:<kind>`` (``kwargs``: those
    of :func:`emp_core.data.datasets.load_demo`, e.g. ``demo_index``, which for a generated
    demonstration is its seed)."""
    from emp_core.data.datasets import load_demo
    from emp_core.data.preprocess import preprocess
    from emp_core.data.synthetic import generate_demo

    if spec.startswith("builtin:"):
        # a generated demonstration's index is its seed
        seed = int(kwargs.pop("demo_index", 0))
        return preprocess(generate_demo(kind=spec.split(":", 1)[1], seed=seed))
    return preprocess(load_demo(spec, **kwargs))


def load_demos(specs: Sequence[str], indices: Sequence[int] | None = None) -> list:
    """Preprocessed demonstrations from files (:func:`load_any_demo`).

    ``indices`` (1-based: ``demo_001`` of an HDF5 file is 1, the first array of a CLFD file
    is 1) picks demonstrations inside each file; None: the first of each file. Each
    demonstration is named ``<file stem>#<index>`` when picked by index.
    """
    from pathlib import Path

    from emp_core.data.demonstration import Demonstration
    from emp_core.exceptions import InvalidInputError

    out = []
    for spec in specs:
        if indices is None:
            out.append(load_any_demo(spec))
            continue
        for i in indices:
            if isinstance(i, bool) or int(i) != i or int(i) < 1:
                raise InvalidInputError(f"Expected demonstration numbers >= 1, got {i!r}")
            d = load_any_demo(spec, demo_index=int(i) - 1)
            out.append(Demonstration(
                t=d.t, positions=d.positions, quaternions=d.quaternions, gripper=d.gripper,
                name=f"{Path(spec.split(':', 1)[-1]).stem}#{int(i)}", meta=d.meta,
            ))  # fmt: skip
    return out

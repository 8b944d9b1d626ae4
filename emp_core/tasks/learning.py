"""Learning a single-segment task from one preprocessed demonstration.

A certified :class:`~emp_core.ds.policy.Se3Policy`, the clustering labels the elastic step edits,
and the :class:`~emp_core.tasks.task.Task` that says which object frame holds the motion's end
(the demo's final pose in the end object's frame). The ``emp-learn`` command line
(:mod:`emp_ros.learn`) wraps :func:`learn_task`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from emp_core.data.demonstration import Demonstration
    from emp_core.ds.policy import Se3Policy

__all__ = ["fit_policy_and_labels", "learn_task", "load_any_demo"]


def fit_policy_and_labels(
    demo: Demonstration, n_components: int | None = None, seed: int = 0, min_components: int = 1
) -> tuple[Se3Policy, NDArray[np.int64]]:
    """A certified :class:`~emp_core.ds.policy.Se3Policy` for ``demo`` and its sample labels (N,).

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
    """Learn a single-segment :class:`~emp_core.tasks.taskfile.TaskSegment` from a preprocessed demo.

    ``n_components=None`` picks K by reproduction (:func:`fit_policy_and_labels`).
    ``symmetries`` (object -> group, or ``"name:group, ..."``) are recorded in the task
    (:attr:`~emp_core.tasks.task.Task.symmetries`); they may name only the end and start objects.
    """
    from emp_core.exceptions import InvalidInputError
    from emp_core.geometry.symmetry import parse_symmetries

    from .task import task_from_demo
    from .taskfile import TaskSegment

    policy, labels = fit_policy_and_labels(demo, n_components, seed)
    if end_object_pose is None:
        end_object_pose = np.concatenate([np.asarray(demo.positions[-1]), [0.0, 0.0, 0.0, 1.0]])
    poses = {end_object: np.asarray(end_object_pose, dtype=float)}
    if start_object is not None:
        if start_object_pose is None:
            start_object_pose = np.concatenate(
                [np.asarray(demo.positions[0]), [0.0, 0.0, 0.0, 1.0]]
            )
        poses[start_object] = np.asarray(start_object_pose, dtype=float)
    groups = parse_symmetries(symmetries)
    if unknown := sorted(k for k in groups if k not in poses):
        raise InvalidInputError(f"symmetries name {unknown}, which the task does not use")
    task = task_from_demo(
        demo,
        poses,
        end_object=end_object,
        start_object=start_object,
        end_pose=policy.attractor_pose,
        name=demo.name,
        symmetries=groups,
    )
    return TaskSegment(policy=policy, demo=demo, task=task, labels=labels, name=demo.name)


def load_any_demo(spec: str):
    """A preprocessed demonstration from a file path or ``builtin:<kind>``."""
    from emp_core.data.datasets import load_demo
    from emp_core.data.preprocess import preprocess
    from emp_core.data.synthetic import generate_demo

    if spec.startswith("builtin:"):
        return preprocess(generate_demo(kind=spec.split(":", 1)[1], seed=0))
    return preprocess(load_demo(spec))

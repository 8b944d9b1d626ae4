"""From an extraction to a certified policy, and a check of that policy against the demonstration.

:func:`fit_task` learns the task's policy (:func:`emp_core.tasks.learning.learn_task`: the
end keypose is the policy's attractor in the end object's frame); :func:`policy_check` rolls
the policy out from the demonstration's start and measures how far it strays from the
demonstrated path.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from emp_core.geometry.rotations import quaternion_distance
from emp_core.tasks.learning import learn_task

from .pipeline import Extraction
from .settings import ROBOT_START

__all__ = ["fit_task", "policy_check"]


def fit_task(extraction: Extraction, *, n_components: int | None = None, seed: int = 0):
    """Learn the certified policy and its task from an extraction.

    Returns
    -------
    emp_core.tasks.taskfile.TaskSegment
        With the extraction's end object / keypose, start object (or robot start) and
        ``gripper_after`` (the width the gripper opened to at the end, if known).
    """
    ex = extraction
    seg = learn_task(
        ex.demo,
        end_object=ex.end_object,
        end_object_pose=ex.end_object_pose,
        start_object=None if ex.start_object == ROBOT_START else ex.start_object,
        start_object_pose=ex.start_object_pose,
        n_components=n_components,
        seed=seed,
    )
    if ex.gripper_after is not None:
        seg = replace(seg, gripper_after=min(max(ex.gripper_after, 0.0), 0.1))
    return seg


def policy_check(
    extraction: Extraction, segment, *, dt: float = 0.01, max_steps: int = 4000
) -> dict:
    """Roll the segment's policy out from the demonstration's start; compare with the demonstration.

    Returns
    -------
    dict
        ``rollout`` (n, 7) poses, ``status``, ``final_error_m`` / ``final_error_rad`` (to the
        demonstration's end pose), ``max_distance_m`` / ``mean_distance_m`` (of the rollout's
        positions from the demonstration's path).
    """
    X = np.asarray(extraction.demo.positions)
    r = segment.policy.rollout(np.asarray(extraction.demo.poses[0]), dt=dt, max_steps=max_steps)
    d = np.min(np.linalg.norm(r.poses[:, None, :3] - X[None, :, :], axis=2), axis=1)
    end = np.asarray(extraction.demo.poses[-1])
    return {
        "rollout": r.poses,
        "status": str(r.status),
        "final_error_m": float(np.linalg.norm(r.poses[-1, :3] - end[:3])),
        "final_error_rad": float(quaternion_distance(r.poses[-1, 3:], end[3:])),
        "max_distance_m": float(d.max()),
        "mean_distance_m": float(d.mean()),
    }

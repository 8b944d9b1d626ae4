"""``emp-learn``: one demonstration file -> a task file the policy node loads.

Usage::

    emp-learn DEMO -o task.npz [--end-object target] [--end-object-pose x y z qx qy qz qw]
              [--start-object NAME --start-object-pose ...] [--n-components K]

``DEMO`` is any file :func:`emp_core.datasets.load_demo` reads, or ``builtin:book_placing``
/ ``builtin:pouring`` for the generated demonstrations. The demonstration is preprocessed
(trim, resample to 10 ms, smooth), a certified :class:`~emp_core.policy.Se3Policy` is
learned, and the task says where the motion ends: the demo's final pose expressed in the
end object's frame. Without ``--end-object-pose`` the end object's nominal pose is the
demo's final position with the identity orientation (recorded files without object
poses); the motion starts at the robot's pose unless a start object is given.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

__all__ = ["fit_policy_and_labels", "learn_task", "main"]


def fit_policy_and_labels(
    demo, n_components: int | None = None, seed: int = 0, min_components: int = 1
):
    """A certified :class:`~emp_core.policy.Se3Policy` for ``demo`` and its sample labels (N,).

    ``n_components=None`` picks K by reproduction
    (:func:`emp_core.reproduction.fit_reproducing`: the automatic K, at least
    ``min_components``, unless its rollout strays from the demonstrated path, then the first
    larger K that follows it). The labels are the clustering's at that K (what the elastic
    policy edits).
    """
    from emp_core.gmm import fit_damm
    from emp_core.policy import Se3Policy
    from emp_core.reproduction import fit_reproducing

    if n_components is None:
        policy, _ = fit_reproducing(demo, seed=seed, min_components=min_components)
    else:
        policy = Se3Policy.fit(demo, n_components=n_components, seed=seed)
    labels = fit_damm(
        np.asarray(demo.positions), demo.velocities(), n_components=policy.n_components, seed=seed
    ).labels
    return policy, labels


def learn_task(
    demo,
    *,
    end_object: str = "target",
    end_object_pose=None,
    start_object: str | None = None,
    start_object_pose=None,
    n_components: int | None = None,
    seed: int = 0,
):
    """Learn a single-segment :class:`~emp_core.taskfile.TaskSegment` from a preprocessed demo.

    ``n_components=None`` picks K by reproduction (:func:`fit_policy_and_labels`).
    """
    from emp_core.task import task_from_demo
    from emp_core.taskfile import TaskSegment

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
    task = task_from_demo(
        demo,
        poses,
        end_object=end_object,
        start_object=start_object,
        end_pose=policy.attractor_pose,
        name=demo.name,
    )
    return TaskSegment(policy=policy, demo=demo, task=task, labels=labels, name=demo.name)


def load_any_demo(spec: str):
    """A preprocessed demonstration from a file path or ``builtin:<kind>``."""
    from emp_core.datasets import load_demo
    from emp_core.preprocess import preprocess
    from emp_core.synthetic import generate_demo

    if spec.startswith("builtin:"):
        return preprocess(generate_demo(kind=spec.split(":", 1)[1], seed=0))
    return preprocess(load_demo(spec))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="emp-learn", description=__doc__.split("\n\n")[0])
    ap.add_argument("demo", help="demonstration file, or builtin:book_placing / builtin:pouring")
    ap.add_argument("-o", "--output", required=True, help="task file to write (.npz)")
    ap.add_argument("--end-object", default="target")
    ap.add_argument("--end-object-pose", type=float, nargs=7, default=None, metavar="V")
    ap.add_argument("--start-object", default=None)
    ap.add_argument("--start-object-pose", type=float, nargs=7, default=None, metavar="V")
    ap.add_argument("--n-components", type=int, default=None)
    args = ap.parse_args(argv)
    from emp_core.exceptions import EmpError
    from emp_core.taskfile import save_task_file

    try:
        demo = load_any_demo(args.demo)
        seg = learn_task(
            demo,
            end_object=args.end_object,
            end_object_pose=args.end_object_pose,
            start_object=args.start_object,
            start_object_pose=args.start_object_pose,
            n_components=args.n_components,
        )
        out = save_task_file(Path(args.output), seg, name=demo.name)
    except (EmpError, OSError, ValueError) as exc:
        print(f"emp-learn: error: {exc}", file=sys.stderr)
        return 1
    print(f"emp-learn: wrote {out} (K={seg.policy.n_components}, objects {list(seg.task.objects)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

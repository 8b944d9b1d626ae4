"""``emp-learn``: one or a few demonstrations -> a task file the policy node loads.

Usage::

    emp-learn DEMO [DEMO ...] -o task.npz [--demos 1,3] [--end-object target]
              [--end-object-pose x y z qx qy qz qw] [--start-object NAME --start-object-pose ...]
              [--n-components K] [--symmetry NAME:GROUP ...]

Several demonstrations of the same task: several files (the first demonstration of each),
or ``--demos 1,3`` to take those demonstrations (1-based: ``demo_001`` of an HDF5 file, the
first array of a CLFD file) of every file given. ``--end-object-pose`` once: all were
recorded with the end object there; once per demonstration (in order): each in its own
layout, expressed in the first one's (:func:`emp_core.tasks.learning.learn_task`). Their goals
must agree (:mod:`emp_core.data.demo_set`: 5 cm, 25 deg); the task file records which
demonstrations the policy came from (``policy.meta["demos"]``).

``DEMO`` is any file :func:`emp_core.data.datasets.load_demo` reads, or ``builtin:book_placing``
/ ``builtin:pouring`` for the generated demonstrations. The demonstration is preprocessed
(trim, resample to 10 ms, smooth), a certified :class:`~emp_core.ds.policy.Se3Policy` is
learned, and the task says where the motion ends: the demo's final pose expressed in the
end object's frame. Without ``--end-object-pose`` the end object's nominal pose is the
demo's final position with the identity orientation (recorded files without object
poses); the motion starts at the robot's pose unless a start object is given.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from emp_core.tasks.learning import learn_task, load_demos

__all__ = ["add_symmetry_argument", "main", "parse_demo_numbers"]


def parse_demo_numbers(text: str | None) -> list[int] | None:
    """``"1,3"`` -> ``[1, 3]`` (the ``--demos`` argument; None stays None); ValueError else."""
    if text is None:
        return None
    try:
        out = [int(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise ValueError(f"--demos: expected numbers like 1,3, got {text!r}") from exc
    if not out or any(i < 1 for i in out):
        raise ValueError(f"--demos: expected numbers >= 1 like 1,3, got {text!r}")
    return out


def add_symmetry_argument(ap: argparse.ArgumentParser) -> None:
    """``--symmetry NAME:GROUP`` (repeatable): an object's symmetry group, kept in the task."""
    ap.add_argument(
        "--symmetry",
        action="append",
        default=[],
        metavar="NAME:GROUP",
        help="an object's symmetry group, recorded in the task (repeatable; e.g. cube:cube)",
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="emp-learn", description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "demo", nargs="+", help="demonstration file(s), or builtin:book_placing / builtin:pouring"
    )
    ap.add_argument("-o", "--output", required=True, help="task file to write (.npz)")
    ap.add_argument(
        "--demos",
        default=None,
        metavar="I,J",
        help="demonstrations to learn from in each file, 1-based (e.g. 1,3); default: the first",
    )
    ap.add_argument("--end-object", default="target")
    ap.add_argument(
        "--end-object-pose",
        type=float,
        nargs=7,
        action="append",
        default=None,
        metavar="V",
        help="end object pose at recording time: once, or once per demonstration",
    )
    ap.add_argument("--start-object", default=None)
    ap.add_argument("--start-object-pose", type=float, nargs=7, default=None, metavar="V")
    ap.add_argument("--n-components", type=int, default=None)
    add_symmetry_argument(ap)
    args = ap.parse_args(argv)
    from emp_core.exceptions import EmpError
    from emp_core.tasks.taskfile import save_task_file

    try:
        demos = load_demos(args.demo, parse_demo_numbers(args.demos))
        end_pose = args.end_object_pose
        if end_pose is not None and len(end_pose) not in (1, len(demos)):
            raise ValueError(
                f"--end-object-pose: give it once or once per demonstration ({len(demos)}), "
                f"got {len(end_pose)}"
            )
        seg = learn_task(
            demos,
            end_object=args.end_object,
            end_object_pose=None if end_pose is None else (
                end_pose[0] if len(end_pose) == 1 else end_pose
            ),
            start_object=args.start_object,
            start_object_pose=args.start_object_pose,
            n_components=args.n_components,
            symmetries=",".join(args.symmetry),
        )
        out = save_task_file(Path(args.output), seg, name=seg.name)
    except (EmpError, OSError, ValueError) as exc:
        print(f"emp-learn: error: {exc}", file=sys.stderr)
        return 1
    n = len(seg.policy.meta.get("demos", [None]))
    print(
        f"emp-learn: wrote {out} (K={seg.policy.n_components}, objects {list(seg.task.objects)}, "
        f"{n} demonstration{'s' if n > 1 else ''})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

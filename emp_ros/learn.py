"""``emp-learn``: one demonstration file -> a task file the policy node loads.

Usage::

    emp-learn DEMO -o task.npz [--end-object target] [--end-object-pose x y z qx qy qz qw]
              [--start-object NAME --start-object-pose ...] [--n-components K]
              [--symmetry NAME:GROUP ...]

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

from emp_core.tasks.learning import learn_task, load_any_demo

__all__ = ["add_symmetry_argument", "main"]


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
    ap.add_argument("demo", help="demonstration file, or builtin:book_placing / builtin:pouring")
    ap.add_argument("-o", "--output", required=True, help="task file to write (.npz)")
    ap.add_argument("--end-object", default="target")
    ap.add_argument("--end-object-pose", type=float, nargs=7, default=None, metavar="V")
    ap.add_argument("--start-object", default=None)
    ap.add_argument("--start-object-pose", type=float, nargs=7, default=None, metavar="V")
    ap.add_argument("--n-components", type=int, default=None)
    add_symmetry_argument(ap)
    args = ap.parse_args(argv)
    from emp_core.exceptions import EmpError
    from emp_core.tasks.taskfile import save_task_file

    try:
        demo = load_any_demo(args.demo)
        seg = learn_task(
            demo,
            end_object=args.end_object,
            end_object_pose=args.end_object_pose,
            start_object=args.start_object,
            start_object_pose=args.start_object_pose,
            n_components=args.n_components,
            symmetries=",".join(args.symmetry),
        )
        out = save_task_file(Path(args.output), seg, name=demo.name)
    except (EmpError, OSError, ValueError) as exc:
        print(f"emp-learn: error: {exc}", file=sys.stderr)
        return 1
    print(f"emp-learn: wrote {out} (K={seg.policy.n_components}, objects {list(seg.task.objects)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

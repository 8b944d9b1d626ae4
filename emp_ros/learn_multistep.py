"""``emp-learn-multistep``: one long demonstration (or a few) -> a multi-segment task file.

Usage::

    python -m emp_ros.learn_multistep DEMO [DEMO ...] -o task.npz [--demos 1,3] \\
        --object cube x y z qx qy qz qw --object box x y z qx qy qz qw \\
        [--embedding object_relative] [--n-components K] [--symmetry cube:cube ...]

Several demonstrations of the task (several files, or ``--demos 1,3`` of each file, 1-based
as for ``emp-learn``), recorded with the objects at the given poses: every segment is
learned from all of them. The steps are documented in :mod:`emp_core.tasks.multistep`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from emp_core.tasks.multistep import learn_multistep_task

from .learn import add_symmetry_argument

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="emp-learn-multistep", description=__doc__.split("\n\n")[0])
    ap.add_argument("demo", nargs="+", help="demonstration file(s) (with a gripper signal)")
    ap.add_argument(
        "--demos", default=None, metavar="I,J", help="demonstrations of each file, 1-based"
    )
    ap.add_argument("-o", "--output", required=True, help="task file to write (.npz)")
    ap.add_argument(
        "--object",
        nargs=8,
        action="append",
        required=True,
        metavar=("NAME", "X", "Y", "Z", "QX", "QY", "QZ", "QW"),
        help="object pose at demonstration time (repeatable)",
    )
    ap.add_argument("--embedding", default="object_relative")
    ap.add_argument("--n-components", type=int, default=None)
    add_symmetry_argument(ap)
    args = ap.parse_args(argv)
    from emp_core.exceptions import EmpError
    from emp_core.tasks.learning import load_demos
    from emp_core.tasks.taskfile import save_task_file

    from .learn import parse_demo_numbers

    try:
        objects = {o[0]: np.array([float(v) for v in o[1:]]) for o in args.object}
        demos = load_demos(args.demo, parse_demo_numbers(args.demos))
        demo = demos[0]
        segs = learn_multistep_task(
            demos if len(demos) > 1 else demo,
            objects,
            embedding=args.embedding,
            n_components=args.n_components,
            symmetries=",".join(args.symmetry),
        )
        out = save_task_file(Path(args.output), segs, name=demo.name)
    except (EmpError, OSError, ValueError) as exc:
        print(f"emp-learn-multistep: error: {exc}", file=sys.stderr)
        return 1
    desc = ", ".join(
        f"{s.task.end.object}"
        + ("" if s.gripper_after is None else f" [gripper {s.gripper_after}]")
        for s in segs
    )
    print(f"emp-learn-multistep: wrote {out} ({len(segs)} segments: {desc})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

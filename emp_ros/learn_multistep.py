"""``emp-learn-multistep``: ONE long demonstration -> a multi-segment task file.

Usage::

    python -m emp_ros.learn_multistep DEMO -o task.npz --object cube x y z qx qy qz qw \\
        --object box x y z qx qy qz qw [--embedding object_relative] [--n-components K] \\
        [--symmetry cube:cube ...]

The steps are documented in :mod:`emp_core.tasks.multistep`.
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
    ap.add_argument("demo", help="demonstration file (with a gripper signal)")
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
    from emp_core.tasks.learning import load_any_demo
    from emp_core.tasks.taskfile import save_task_file

    try:
        objects = {o[0]: np.array([float(v) for v in o[1:]]) for o in args.object}
        demo = load_any_demo(args.demo)
        segs = learn_multistep_task(
            demo,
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

"""Physical validity of a cube-pouring layout: the robot can start there and reach the pot.

A pouring trial starts with the cup in the hand on its stand, the arm at the inverse
kinematics solution of that start pose (:func:`benchmarks.table2.common.ik`, exactly the call
the trial makes), the hand on the cup's -y side. With the pot on the robot's -y side of the
cup (the OOD cell), that start configuration can put the forearm INTO the pot's wall -- not a
scene a real experiment can start from. A layout is valid when

* the start configuration keeps every robot link at least :data:`START_CLEARANCE` [m] from
  the pot (PyBullet closest points, the objects placed, the arm at the IK solution), and
* the pour keypose (the demonstration's tilt pose in the pot frame) has an IK solution
  within the joint limits.

:func:`pouring_layout_problem` returns ``None`` for a valid layout, else the reason; the OOD
generator redraws until valid. One PyBullet (DIRECT) world per process is reused.
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from benchmarks.table2.common import ik, load_task_scene
from benchmarks.table2.demos import learn_pouring

__all__ = ["START_CLEARANCE", "pouring_layout_problem"]

#: [m] smallest distance allowed between the robot at its start configuration and the pot
START_CLEARANCE = 0.01

_WORLD: dict = {}


def _world():
    """(FrankaSim of the pouring scene, RobotModel), created once per process."""
    if not _WORLD:
        from emp_core.robot.model import RobotModel
        from sim.robot import FrankaSim

        _WORLD["sim"] = FrankaSim(load_task_scene("table2_pouring"))
        _WORLD["model"] = RobotModel()
    return _WORLD["sim"], _WORLD["model"]


def _keyposes() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(start TCP pose in the cup frame, pour TCP pose in the pot frame), (7,) each, from the
    learned demonstration exactly as the trial uses them."""
    from emp_core.geometry.poses import relative_pose

    segments, demo, nominal = learn_pouring(0)
    start = relative_pose(np.asarray(demo.poses[0]), nominal["cup"])
    pour = np.asarray(segments[1].task.end.keypose, dtype=float)  # the tilt segment's end
    return start, pour


def pouring_layout_problem(layout: Mapping[str, NDArray[np.float64]]) -> str | None:
    """``None`` when ``layout`` (name -> (7,) pose, base frame) is physically valid (module
    docstring), else why not."""
    from emp_core.exceptions import EmpError
    from emp_core.geometry.poses import compose_poses
    from emp_core.robot.fr3 import Q_HOME

    sim, model = _world()
    start_rel, pour_rel = _keyposes()
    try:
        q0 = ik(model, compose_poses(layout["cup"], start_rel), np.asarray(Q_HOME, dtype=float))
    except EmpError:
        return "no IK solution for the start pose"
    try:
        ik(model, compose_poses(layout["pot"], pour_rel), q0)
    except EmpError:
        return "no IK solution for the pour pose"
    for name, pose in layout.items():
        sim.set_object_pose(name, pose)
    sim.reset_arm(q0)
    pb, c = sim._pb, sim.client
    pts = pb.getClosestPoints(sim.robot, sim._object_id("pot"), START_CLEARANCE,
                              physicsClientId=c)
    if pts:
        d = min(p[8] for p in pts)
        return f"the start configuration comes within {d * 100:.1f} cm of the pot"
    return None

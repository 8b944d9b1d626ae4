"""The three Table II tasks: layouts (ID and OOD), judges, and the registry :data:`TASKS`.

Every task is a :class:`TaskDef`: its scene (``config/scenes/table2_book.yaml``,
``table2_pouring.yaml``, ``pick_and_place.yaml``), how it is learned (:mod:`benchmarks.table2.demos`),
its layouts and its judge (:mod:`sim.judges`).

Judges
    book: :mod:`sim.judges` (book resting in the slot, no book-rack contact before
    insertion, entry through the front opening); grasp: :class:`sim.grasp.RigidGrasp` with a
    12 cm capture radius (TCP to book centre is 8.5 cm). Pouring: >= 80 % of the cubes in the
    pot and the cup upright on its stand; the cup starts in the hand (the arm placed by
    inverse kinematics, the gripper closed, RigidGrasp attached before the clock starts).
    Pick and place: :func:`benchmarks.pick_and_place.in_box` for both cubes.

Layouts (deterministic given the trial's generator): ``ID`` = the demonstration layout
with small noise (+-1 cm in x, y and +-5 deg in yaw per object); ``OOD`` = the ranges in
:data:`OOD_RANGES` (also written into the results). A pouring OOD draw is redrawn until the
stand and the pot stand apart and the layout is physically valid
(:mod:`benchmarks.table2.feasibility`).

Poses are (7,) = (x, y, z, qx, qy, qz, qw) in ``fr3_link0`` [m]; yaws [rad] about the vertical.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from benchmarks.table2.common import load_task_scene, planar_pose, yaw_of
from benchmarks.table2.demos import STAND_H, learn_book, learn_pick_and_place, learn_pouring
from benchmarks.table2.feasibility import pouring_layout_problem

__all__ = [
    "OOD_RANGES",
    "POT_HALF",
    "POUR_CLEARANCE",
    "STAND_HALF",
    "TASKS",
    "TaskDef",
    "get_task",
    "squares_clear",
]

ID_XY = 0.01  # [m] ID noise
ID_YAW = float(np.deg2rad(5.0))  # [rad]
N_CUBES = 8
POUR_MIN_FRACTION = 0.8
STAND_HALF = 0.045  # [m] half side of the stand's square footprint (scene file)
POT_HALF = 0.11  # [m] half side of the pot's square footprint (scene file)
#: [m] free gap required between the stand's and the pot's footprints in an OOD layout
#: (a closer draw is redrawn: a stand inside the pot's wall is not a scene)
POUR_CLEARANCE = 0.03
POUR_MAX_DRAWS = 200  # OOD pouring draws before giving up (about 1 in 4 is valid)

OOD_RANGES = {
    "book": "book x 0.45..0.60, y 0.15..0.35, yaw -30..+30 deg; rack x 0.45..0.55, "
            "y -0.30..-0.20, yaw uniform in -90..+90 deg (nominal -10 deg)",
    "cube_pouring": "cup on its stand x 0.40..0.50, y -0.15..0.0, yaw -20..+20 deg; pot on the "
                    "OTHER side of the start (nominal: +y of the cup, at (0.55, 0.12)): "
                    "x 0.55..0.72, y -0.45..-0.22, yaw -30..0 deg; a draw is redrawn when the "
                    "stand and pot footprints are closer than 3 cm, the arm's start "
                    "configuration comes within 1 cm of the pot, or the pour keypose has no IK "
                    "solution (benchmarks.table2.feasibility; the first range, pot x "
                    "0.45..0.55, y -0.35..-0.25, started every OOD trial with the forearm "
                    "inside the pot's wall)",
    "pick_and_place": "box between the cubes: cube_a (0.45, -0.24) +-3 cm, cube_b (0.50, 0.24) "
                      "+-3 cm, yaws nominal +-20 deg; box (0.50, 0.0) +-2 cm, yaw nominal "
                      "+-15 deg (benchmarks.pick_and_place.ood_layout)",
}


def _book_layout_id(rng, nominal):
    out = {}
    for k, v in nominal.items():
        out[k] = planar_pose(v[0] + rng.uniform(-ID_XY, ID_XY),
                             v[1] + rng.uniform(-ID_XY, ID_XY), v[2],
                             yaw_of(v[3:]) + rng.uniform(-ID_YAW, ID_YAW))
    return out


def _book_layout_ood(rng, nominal):
    return {
        "book": planar_pose(rng.uniform(0.45, 0.60), rng.uniform(0.15, 0.35),
                            nominal["book"][2], np.deg2rad(rng.uniform(-30.0, 30.0))),
        "rack": planar_pose(rng.uniform(0.45, 0.55), rng.uniform(-0.30, -0.20), 0.0,
                            np.deg2rad(rng.uniform(-90.0, 90.0))),
    }


def _book_setup(sim, layout, grasp):
    from sim.judges import BookEntryMonitor

    return BookEntryMonitor(sim)


def _book_judge(sim, layout, grasp, monitor):
    from emp_core.geometry.poses import relative_pose
    from sim.judges import book_in_slot, object_speeds

    book, rack = sim.object_pose("book"), sim.object_pose("rack")
    v = book_in_slot(book, rack, speed=object_speeds(sim, ["book"])["book"],
                     held=grasp.held == "book")
    entry = monitor.verdict()
    reasons = [r for r in (entry.reason, v.reason) if r]
    if not any(e.kind == "attach" for e in grasp.events):
        reasons.insert(0, "book never grasped")
    return (entry.ok and v.ok), reasons, {"book_in_rack_frame":
                                          relative_pose(book, rack).round(4).tolist()}


# ============================================================================ pouring
def _pour_layout_id(rng, nominal):
    out = _book_layout_id(rng, {"stand": nominal["stand"], "pot": nominal["pot"]})
    out["cup"] = _on_stand(out["stand"])
    return out


def _on_stand(stand) -> NDArray[np.float64]:
    cup = np.asarray(stand, dtype=float).copy()
    cup[2] += STAND_H
    return cup


def squares_clear(pose_a, half_a: float, pose_b, half_b: float, gap: float) -> bool:
    """True when two yawed square footprints (centre and yaw of the planar poses (7,), half
    sides [m]) are at least ``gap`` [m] apart: separating-axis test of square a grown by
    ``gap`` on every side (a square, not a rounded, grown footprint: conservative at corners).
    """
    centres = [np.asarray(pose_a[:2], dtype=float), np.asarray(pose_b[:2], dtype=float)]
    axes = []
    for pose in (pose_a, pose_b):
        c, s = np.cos(yaw_of(pose[3:])), np.sin(yaw_of(pose[3:]))
        axes.append(np.array([[c, s], [-s, c]]))  # rows: the square's x and y axes
    halves = (half_a + gap, half_b)
    d = centres[1] - centres[0]
    for axis in np.vstack(axes):
        r = sum(h * float(np.abs(ax @ axis).sum()) for h, ax in zip(halves, axes, strict=True))
        if abs(float(d @ axis)) >= r:
            return True
    return False


def _pour_layout_ood(rng, nominal):
    # redraw until the stand and the pot stand apart (POUR_CLEARANCE) and the layout is
    # physically valid: the arm starts clear of the pot and reaches the pour pose (about a
    # quarter of the draws; benchmarks.table2.feasibility)
    for _ in range(POUR_MAX_DRAWS):
        stand = planar_pose(rng.uniform(0.40, 0.50), rng.uniform(-0.15, 0.0),
                            nominal["stand"][2], np.deg2rad(rng.uniform(-20.0, 20.0)))
        pot = planar_pose(rng.uniform(0.55, 0.72), rng.uniform(-0.45, -0.22), 0.0,
                          np.deg2rad(rng.uniform(-30.0, 0.0)))
        if not squares_clear(stand, STAND_HALF, pot, POT_HALF, POUR_CLEARANCE):
            continue
        layout = {"stand": stand, "cup": _on_stand(stand), "pot": pot}
        if pouring_layout_problem(layout) is None:
            return layout
    raise RuntimeError(f"no valid pouring OOD layout in {POUR_MAX_DRAWS} draws")


@lru_cache(maxsize=1)
def _cubes_in_cup() -> tuple[tuple[str, tuple[float, ...]], ...]:
    """(name, cube pose in the cup frame) of the scene file's cubes."""
    from emp_core.geometry.poses import relative_pose

    scene = load_task_scene("table2_pouring")
    poses = {o.name: np.asarray(o.pose, dtype=float) for o in scene.objects}
    return tuple((n, tuple(relative_pose(p, poses["cup"]).tolist()))
                 for n, p in poses.items() if n.startswith("cube_"))


def _pour_setup(sim, layout, grasp):
    from emp_core.geometry.poses import compose_poses

    for name, rel in _cubes_in_cup():
        sim.set_object_pose(name, compose_poses(layout["cup"], np.asarray(rel)))
    return None


def _pour_judge(sim, layout, grasp, monitor):
    from sim.judges import count_in_pot, cup_at_start, object_speeds

    cubes = [n for n, _ in _cubes_in_cup()]
    n_in = count_in_pot([sim.object_pose(c) for c in cubes], sim.object_pose("pot"))
    cup = sim.object_pose("cup")
    v = cup_at_start(cup, _on_stand(layout["stand"]), speed=object_speeds(sim, ["cup"])["cup"],
                     held=grasp.held == "cup")
    reasons = []
    if n_in < POUR_MIN_FRACTION * len(cubes):
        reasons.append(f"only {n_in}/{len(cubes)} cubes in the pot")
    if not v.ok:
        reasons.append(v.reason)
    return not reasons, reasons, {"cubes_in_pot": n_in, "cup": cup.round(4).tolist()}


# ============================================================================ pick and place
def _pp_layout_id(rng, nominal):
    return _book_layout_id(rng, nominal)


def _pp_layout_ood(rng, nominal):
    from benchmarks.pick_and_place import ood_layout

    return ood_layout(rng, nominal)


def _pp_judge(sim, layout, grasp, monitor):
    from benchmarks.pick_and_place import BOX, CUBES, in_box
    from emp_core.geometry.poses import relative_pose
    from sim.judges import object_speeds

    box = sim.object_pose(BOX)
    grasped = {e.object for e in grasp.events if e.kind == "attach"}
    speeds = object_speeds(sim, CUBES)
    reasons, final = [], {}
    for c in CUBES:
        p = sim.object_pose(c)
        final[c] = relative_pose(p, box).round(4).tolist()
        if not (in_box(p, box) and speeds[c] < 0.01 and grasp.held != c):
            if c not in grasped:
                reasons.append(f"{c} never grasped")
            else:
                where = "held" if grasp.held == c else f"at {np.round(p[:3], 3).tolist()}"
                reasons.append(f"{c} not in the box ({where})")
    return not reasons, reasons, {"cubes_in_box_frame": final}


# ============================================================================ registry
@dataclass(frozen=True)
class TaskDef:
    """One Table II task (see the module docstring).

    ``learn()`` -> (segments, demo, nominal layout); ``layout(kind, rng, nominal)`` -> name
    -> (7,); ``setup(sim, layout, grasp)`` -> monitor or None (called once the objects are
    placed); ``judge(sim, layout, grasp, monitor)`` -> (ok, reasons, final state dict);
    ``start_in_hand``: the cup task starts with ``graspable[0]`` held (IK start);
    ``contact_ok``: objects besides the graspable ones the robot may touch (the cubes in
    the cup), left out of the collision diagnostics. Object symmetries are the learned
    task's (:attr:`emp_core.tasks.task.Task.symmetries`): the poses every method is given are
    the equivalents nearest the demonstration's (both backends).
    """

    name: str
    scene: str
    graspable: tuple[str, ...]
    capture_radius: float
    policy_objects: tuple[str, ...]
    learn: Callable
    id_layout: Callable
    ood_layout: Callable
    judge: Callable
    setup: Callable | None = None
    start_in_hand: bool = False
    t_max: float = 45.0
    monitor_every: int = 10
    contact_ok: tuple[str, ...] = ()
    extra: dict = field(default_factory=dict)

    def layout(self, kind: str, rng, nominal):
        return self.id_layout(rng, nominal) if kind == "ID" else self.ood_layout(rng, nominal)


TASKS: dict[str, TaskDef] = {
    "book": TaskDef(
        name="book", scene="table2_book", graspable=("book",), capture_radius=0.12,
        policy_objects=("book", "rack"), learn=learn_book, id_layout=_book_layout_id,
        ood_layout=_book_layout_ood, judge=_book_judge, setup=_book_setup, t_max=40.0),
    "cube_pouring": TaskDef(
        name="cube_pouring", scene="table2_pouring", graspable=("cup",), capture_radius=0.08,
        policy_objects=("stand", "cup", "pot"), learn=learn_pouring, id_layout=_pour_layout_id,
        ood_layout=_pour_layout_ood, judge=_pour_judge, setup=_pour_setup, start_in_hand=True,
        t_max=40.0, contact_ok=tuple(f"cube_{i}" for i in range(N_CUBES))),
    "pick_and_place": TaskDef(
        name="pick_and_place", scene="pick_and_place", graspable=("cube_a", "cube_b"),
        capture_radius=0.03, policy_objects=("cube_a", "cube_b", "box"),
        learn=learn_pick_and_place, id_layout=_pp_layout_id, ood_layout=_pp_layout_ood, judge=_pp_judge, t_max=45.0),
}


def get_task(name: str) -> TaskDef:
    """The :class:`TaskDef` of ``name`` (a key of :data:`TASKS`)."""
    from emp_core.exceptions import InvalidInputError

    try:
        return TASKS[name]
    except KeyError:
        raise InvalidInputError(f"Unknown task {name!r}; tasks: {list(TASKS)}") from None

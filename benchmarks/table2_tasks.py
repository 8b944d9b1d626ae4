"""The three Table II tasks: scenes, ONE scripted demonstration each, layouts, judges.

Every task is a :class:`TaskDef` (used by :mod:`benchmarks.table2`). Poses are (7,) =
(x, y, z, qx, qy, qz, qw) in ``fr3_link0`` [m]; yaws [rad] about the vertical.

Book placing (``config/scenes/table2_book.yaml``)
    The robot starts at home, grasps the standing book top-down (fingers across its
    thickness, TCP 2.5 cm below its top edge), lifts it 20 cm (above the rack), carries it
    at that height to 17 cm above a point 20 cm in front of the rack's rightmost slot,
    lowers it there (book 2.5 cm above the rack floor), slides it
    straight in through the front opening, opens, and retreats 10 cm up. Judge:
    :mod:`sim.judges` (book resting in the slot, no book-rack contact before insertion,
    entry through the front opening). Grasp: :class:`sim.grasp.RigidGrasp` with a 12 cm
    capture radius (TCP to book centre is 8.5 cm).
Cube pouring (``config/scenes/table2_pouring.yaml``)
    The robot starts holding the cup (8 cubes inside) from the side on its stand (the
    arm placed by inverse kinematics, the gripper closed, RigidGrasp attached before the
    clock starts; TCP z along +y, the hand on the cup's -y side, the fingers closing
    along x), lifts it, carries it beside the pot, rolls it 135 deg about the approach
    axis so that its mouth tips over the pot (towards +x), holds 1.2 s, brings it back upright
    onto the stand (the start constraint), opens and backs off 8 cm (-y). Judge: >= 80 % of the
    cubes in the pot and the cup upright on its stand (:mod:`sim.judges`).
Pick and place (``config/scenes/pick_and_place.yaml``)
    :mod:`benchmarks.pick_and_place` unchanged (its demonstration, learning, OOD layout
    with the box between the cubes, judge :func:`benchmarks.pick_and_place.in_box`).

The book and pouring demonstrations come from :class:`sim.demonstrator.ScriptedDemonstrator`
(via-points, minimum-jerk moves that pass through non-stop via-points, human-like tremor,
drift, bowed reaches, placement and timing errors; seeded), taken directly as the TCP
trajectory, subsampled to 10 ms; the gripper signal is closed while the scripted width is
below 7.5 cm. (``python -m benchmarks.table2 --demo-source camera`` plays the same scripts
through the simulated camera and the tag tracker instead: :mod:`benchmarks.table2_camera`.) Learning:
:func:`emp_ros.learn_multistep.learn_multistep_task` (gripper cuts + UVD, relevant object
per segment; UVD options :data:`SEGMENTATION`), as for pick and place. Segments found:
book: grasp [close] -> carry to the front of the slot (rack) -> slide in [open] (rack) ->
retreat (rack); pouring: carry
upright beside the pot (pot) -> tilt (pot) -> back onto the stand [open] (stand) -> back off
(cup). The tilt must be a segment of its own: the orientation DS of one segment turns the
cup independently of the position (it converges faster), which spills the cubes on the
table when carrying and tilting share a segment (measured: 1/10 ID). UVD finds no sub-goal
at the demonstrator's 0.4 s pause beside the pot (the tilt is mostly a rotation), so that
cut is added from the script's timing (``demo.meta["tilt_start_s"]``) and the segments are
passed to ``learn_multistep_task(segments=...)``.

Layouts (deterministic given the trial's generator): ``ID`` = the demonstration layout
with small noise (+-1 cm in x, y and +-5 deg in yaw per object); ``OOD`` = the ranges in
:data:`OOD_RANGES` (also written into the results).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "TaskDef",
    "TASKS",
    "OOD_RANGES",
    "get_task",
    "book_demo",
    "book_demonstrator",
    "pouring_demo",
    "pouring_demonstrator",
    "pouring_segments",
    "demo_from_demonstrator",
    "yaw_quat",
    "yaw_of",
    "tcp_down",
    "TCP_SIDE",
]

_DOWN = np.array([1.0, 0.0, 0.0, 0.0])  # TCP z pointing down (x, y, z, w)
TCP_SIDE = np.array([-0.5, -0.5, -0.5, 0.5])  # side grasp: TCP z along +y, x up, y along +x
#: UVD options of the book and pouring demonstrations: sub-goals at least 2 s (book) / 1.5 s
#: (pouring) apart, so that the lift after the grasp is not a segment of its own (its goal
#: would live in the rack's or the pot's frame, the held object being excluded from the
#: relevant objects: with the rack turned, that lift goal swings out of reach).
SEGMENTATION = {"gamma": 0.003, "min_segment_s": 1.5}
BOOK_SEGMENTATION = {"gamma": 0.003, "min_segment_s": 2.0}
ID_XY = 0.01  # [m] ID noise
ID_YAW = float(np.deg2rad(5.0))  # [rad]

# ---- book placing geometry (rack frame, see the scene file)
BOOK_GRASP_Z = 0.085  # [m] TCP below the book top: 0.11 - 0.025, book frame
BOOK_LIFT = 0.20  # [m]
BOOK_HOVER = 0.025  # [m] book bottom above the rack floor while sliding in
BOOK_PRE = 0.20  # [m] book centre in front of the front plane before sliding in
BOOK_ABOVE = 0.17  # [m] the book arrives in front of the slot from this much higher
BOOK_IN_X = 0.01  # [m] book centre in the rack frame when inserted
RACK_FLOOR = 0.01  # [m]
RACK_DEPTH = 0.20  # [m]
SLOT_Y = -0.075  # [m] rightmost slot seen from the front

# ---- pouring geometry
CUP_TCP = np.array([0.0, -0.005, 0.06])  # [m] TCP in the cup frame (side grasp from -y)
POUR_ROLL = float(np.deg2rad(135.0))  # [rad] about the TCP z axis: the mouth tips towards +x
N_CUBES = 8
POUR_MIN_FRACTION = 0.8
SET_DOWN_H = 0.005  # [m] the cup is let go this high above the stand (no pressing into it)
PRE_POUR_HOLD_S = 0.4  # [s] the demonstrator pauses beside the pot before tilting
STAND_H = 0.05  # [m] the cup frame is this far above the stand frame at the start
STAND_HALF = 0.045  # [m] half side of the stand's square footprint (scene file)
POT_HALF = 0.11  # [m] half side of the pot's square footprint (scene file)
#: [m] free gap required between the stand's and the pot's footprints in an OOD layout
#: (a draw closer than this is redrawn: the first OOD run drew the stand 2.5 cm INSIDE the
#: pot's wall, a physically impossible scene that both policies "failed")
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
                    "solution (benchmarks.table2_feasibility; the first range, pot x "
                    "0.45..0.55, y -0.35..-0.25, started every OOD trial with the forearm "
                    "inside the pot's wall)",
    "pick_and_place": "box between the cubes: cube_a (0.45, -0.24) +-3 cm, cube_b (0.50, 0.24) "
                      "+-3 cm, yaws nominal +-20 deg; box (0.50, 0.0) +-2 cm, yaw nominal "
                      "+-15 deg (benchmarks.pick_and_place.ood_layout)",
}


def yaw_quat(yaw: float) -> NDArray[np.float64]:
    """(4,) quaternion (x, y, z, w) of a rotation by ``yaw`` [rad] about z."""
    return np.array([0.0, 0.0, np.sin(yaw / 2.0), np.cos(yaw / 2.0)])


def yaw_of(q) -> float:
    """Yaw [rad] of a quaternion (x, y, z, w) that rotates about z only."""
    return float(2.0 * np.arctan2(q[2], q[3]))


def tcp_down(position, yaw: float = 0.0) -> NDArray[np.float64]:
    """(7,) TCP pose pointing down, turned by ``yaw`` [rad] about the vertical."""
    from emp_core.geometry.rotations import quat_multiply

    return np.concatenate([np.asarray(position, dtype=float), quat_multiply(yaw_quat(yaw), _DOWN)])


def _planar(x, y, z, yaw) -> NDArray[np.float64]:
    return np.concatenate([[x, y, z], yaw_quat(yaw)])


def home_tcp_pose() -> NDArray[np.float64]:
    """(7,) TCP pose of the robot's home configuration."""
    from emp_core.robot.fr3 import Q_HOME
    from emp_core.robot.model import RobotModel

    return RobotModel().tcp_pose(np.asarray(Q_HOME, dtype=float))


def demo_from_demonstrator(demonstrator, *, dt: float = 0.01, closed_below: float = 0.075,
                           name: str = ""):
    """:class:`~emp_core.data.demonstration.Demonstration` (10 ms) from a ScriptedDemonstrator's trajectory.

    The gripper is closed (True) while the scripted width is below ``closed_below`` [m].
    """
    from emp_core.data.demonstration import Demonstration
    from emp_core.geometry.rotations import make_sign_continuous

    step = max(1, int(round(dt / demonstrator._dt)))
    P = np.asarray(demonstrator.tcp_poses)[::step]
    w = np.asarray(demonstrator.widths)[::step]
    t = np.arange(len(P)) * dt
    return Demonstration(t=t, positions=P[:, :3].copy(), quaternions=make_sign_continuous(P[:, 3:]),
                         gripper=w < closed_below, name=name)


def _noise():
    from sim.demonstrator import DemoNoise

    # the bowed reach is kept small: the slot leaves 1.75 cm on either side of the book
    return DemoNoise(bulge_m=0.01, placement_m=0.001, placement_rad=0.005)


# ============================================================================ book placing
def book_demo(objects: Mapping[str, NDArray[np.float64]], start_pose, *, seed: int = 0):
    """ONE scripted book-placing demonstration (module docstring) in the layout ``objects``."""
    return demo_from_demonstrator(book_demonstrator(objects, start_pose, seed=seed),
                                  name="scripted/book_placing")


def book_demonstrator(objects: Mapping[str, NDArray[np.float64]], start_pose, *, seed: int = 0):
    """The :class:`~sim.demonstrator.ScriptedDemonstrator` of :func:`book_demo`."""
    from sim.demonstrator import DemonstrationSpec, ScriptedDemonstrator, ViaPoint

    grasp = tcp_down([0.0, 0.0, BOOK_GRASP_Z])  # book frame
    zc = RACK_FLOOR + BOOK_HOVER + 0.11 + BOOK_GRASP_Z  # TCP height in the rack frame
    front = -RACK_DEPTH / 2.0
    vps = (
        ViaPoint(pose=np.asarray(start_pose, dtype=float), hold_s=0.3),
        ViaPoint(frame="book", pose=tcp_down([0.0, 0.0, BOOK_GRASP_Z + 0.08]), duration_s=2.2),
        ViaPoint(frame="book", pose=grasp, duration_s=1.0, hold_s=1.0, gripper_width=0.03,
                 gripper_at_s=0.3),
        ViaPoint(frame="book", pose=tcp_down([0.0, 0.0, BOOK_GRASP_Z + BOOK_LIFT]),
                 duration_s=1.2),
        ViaPoint(frame="rack", pose=tcp_down([front - BOOK_PRE, SLOT_Y, zc + BOOK_ABOVE]),
                 duration_s=2.2),
        ViaPoint(frame="rack", pose=tcp_down([front - BOOK_PRE, SLOT_Y, zc]), duration_s=0.9),
        ViaPoint(frame="rack", pose=tcp_down([BOOK_IN_X, SLOT_Y, zc]), duration_s=1.6,
                 hold_s=1.0, gripper_width=0.08, gripper_at_s=0.3),
        ViaPoint(frame="rack", pose=tcp_down([BOOK_IN_X, SLOT_Y, zc + 0.10]), duration_s=1.0,
                 hold_s=0.3),
    )
    spec = DemonstrationSpec(via_points=vps, noise=_noise(), seed=seed, start="auto")
    return ScriptedDemonstrator(spec, frames=dict(objects), initial_width=0.08)


def _book_layout_id(rng, nominal):
    out = {}
    for k, v in nominal.items():
        out[k] = _planar(v[0] + rng.uniform(-ID_XY, ID_XY), v[1] + rng.uniform(-ID_XY, ID_XY),
                         v[2], yaw_of(v[3:]) + rng.uniform(-ID_YAW, ID_YAW))
    return out


def _book_layout_ood(rng, nominal):
    return {
        "book": _planar(rng.uniform(0.45, 0.60), rng.uniform(0.15, 0.35), nominal["book"][2],
                        np.deg2rad(rng.uniform(-30.0, 30.0))),
        "rack": _planar(rng.uniform(0.45, 0.55), rng.uniform(-0.30, -0.20), 0.0,
                        np.deg2rad(rng.uniform(-90.0, 90.0))),
    }


def _book_setup(sim, layout, grasp):
    from sim.judges import BookEntryMonitor

    return BookEntryMonitor(sim)


def _book_judge(sim, layout, grasp, monitor):
    from emp_core.tasks.task import relative_pose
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
def _cup_tcp(roll: float = 0.0) -> NDArray[np.float64]:
    from emp_core.geometry.rotations import quat_multiply

    return np.concatenate([CUP_TCP, quat_multiply(TCP_SIDE, yaw_quat(roll))])


def pouring_demo(objects: Mapping[str, NDArray[np.float64]], *, seed: int = 0):
    """ONE scripted pouring demonstration (module docstring) in the layout ``objects``."""
    d, tilt_start_s = pouring_demonstrator(objects, seed=seed)
    demo = demo_from_demonstrator(d, name="scripted/cube_pouring")
    demo.meta["tilt_start_s"] = tilt_start_s
    return demo


def pouring_demonstrator(objects: Mapping[str, NDArray[np.float64]], *, seed: int = 0):
    """(:class:`~sim.demonstrator.ScriptedDemonstrator`, script time [s] at which the tilt
    starts: the end of the pause beside the pot) of :func:`pouring_demo`."""
    from sim.demonstrator import DemonstrationSpec, ScriptedDemonstrator, ViaPoint

    start = _cup_tcp()
    start[2] += STAND_H  # stand frame (its bottom face); the cup stands on its top
    up = start.copy()
    up[2] += 0.12
    pre = np.concatenate([[-0.09, 0.0, 0.21], TCP_SIDE])  # pot frame
    pour = np.concatenate([[-0.06, 0.0, 0.19], _cup_tcp(POUR_ROLL)[3:]])
    down = start.copy()
    down[2] += SET_DOWN_H
    back = down.copy()
    back[1] -= 0.08
    vps = (
        ViaPoint(frame="stand", pose=start, hold_s=0.5),
        ViaPoint(frame="stand", pose=up, duration_s=1.0),
        ViaPoint(frame="pot", pose=pre, duration_s=2.2, hold_s=PRE_POUR_HOLD_S),
        ViaPoint(frame="pot", pose=pour, duration_s=1.4, hold_s=1.2),
        ViaPoint(frame="stand", pose=up, duration_s=2.6),
        ViaPoint(frame="stand", pose=down, duration_s=1.0, hold_s=1.0, gripper_width=0.08,
                 gripper_at_s=0.3),
        ViaPoint(frame="stand", pose=back, duration_s=1.0, hold_s=0.3),
    )
    spec = DemonstrationSpec(via_points=vps, noise=_noise(), seed=seed, start="auto")
    d = ScriptedDemonstrator(spec, frames=dict(objects), initial_width=0.055)
    # the end of the pause beside the pot (the tilt starts there) [s]
    return d, float(d.arrival_times[2] + vps[2].hold_s)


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
    from benchmarks.table2_feasibility import pouring_layout_problem

    # redraw until the stand and the pot stand apart (POUR_CLEARANCE) and the layout is
    # physically valid: the arm starts clear of the pot and reaches the pour pose (about a
    # quarter of the draws; benchmarks.table2_feasibility)
    for _ in range(POUR_MAX_DRAWS):
        stand = _planar(rng.uniform(0.40, 0.50), rng.uniform(-0.15, 0.0), nominal["stand"][2],
                        np.deg2rad(rng.uniform(-20.0, 20.0)))
        pot = _planar(rng.uniform(0.55, 0.72), rng.uniform(-0.45, -0.22), 0.0,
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
    from emp_core.tasks.task import relative_pose

    scene = _scene("table2_pouring")
    poses = {o.name: np.asarray(o.pose, dtype=float) for o in scene.objects}
    return tuple((n, tuple(relative_pose(p, poses["cup"]).tolist()))
                 for n, p in poses.items() if n.startswith("cube_"))


def _pour_setup(sim, layout, grasp):
    from emp_core.tasks.task import compose_poses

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
    from emp_core.tasks.task import relative_pose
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
    the cup), left out of the collision diagnostics; ``symmetries``: object -> symmetry
    group (:mod:`emp_core.geometry.symmetry`), the poses every method is given are the equivalents
    nearest the demonstration's (both backends; the policy node's ``object_symmetries``).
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
    symmetries: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def layout(self, kind: str, rng, nominal):
        return self.id_layout(rng, nominal) if kind == "ID" else self.ood_layout(rng, nominal)


@lru_cache(maxsize=4)
def _scene(name: str):
    from sim.scene import load_scene, resolve_scene_path

    return load_scene(resolve_scene_path(name))


def _nominal(scene_name: str, names) -> dict[str, NDArray[np.float64]]:
    scene = _scene(scene_name)
    return {o.name: np.asarray(o.pose, dtype=float).copy()
            for o in scene.objects if o.name in names}


def _learn_book(seed: int = 0):
    from emp_core.tasks.multistep import learn_multistep_task

    nominal = _nominal("table2_book", ("book", "rack"))
    demo = book_demo(nominal, home_tcp_pose(), seed=seed)
    return learn_multistep_task(demo, nominal, seed=seed, **BOOK_SEGMENTATION), demo, nominal


def _learn_pouring(seed: int = 0):
    from emp_core.tasks.multistep import learn_multistep_task

    nominal = _nominal("table2_pouring", ("stand", "cup", "pot"))
    demo = pouring_demo(nominal, seed=seed)
    segments = pouring_segments(demo, nominal, demo.meta["tilt_start_s"])
    return learn_multistep_task(demo, nominal, seed=seed, segments=segments), demo, nominal


def pouring_segments(demo, objects, tilt_start_s: float):
    """The pouring demonstration's segments: UVD (:data:`SEGMENTATION`) plus a cut at
    ``tilt_start_s`` [s of ``demo.t``] (the end of the pause beside the pot, from the
    script's timing: UVD finds no sub-goal there, the tilt being mostly a rotation), so that
    carrying and tilting are separate segments."""
    from emp_core.data.segmentation import Segment, segment_demonstration

    segments = segment_demonstration(demo, objects=objects, **SEGMENTATION)
    cut = int(round((tilt_start_s - float(demo.t[0])) / float(demo.t[1] - demo.t[0])))
    out = []
    for sg in segments:
        if sg.start + 10 < cut < sg.goal_index - 10:
            out.append(Segment(sg.start, cut + 1, cut, "uvd", sg.gripper_after))
            out.append(Segment(cut, sg.stop, sg.goal_index, sg.reason, sg.gripper_after))
        else:
            out.append(sg)
    return out


def _learn_pp(seed: int = 0):
    from benchmarks.pick_and_place import learn

    segments, demo, nominal, _ = learn(seed=seed)
    return segments, demo, nominal


TASKS: dict[str, TaskDef] = {
    "book": TaskDef(
        name="book", scene="table2_book", graspable=("book",), capture_radius=0.12,
        policy_objects=("book", "rack"), learn=_learn_book, id_layout=_book_layout_id,
        ood_layout=_book_layout_ood, judge=_book_judge, setup=_book_setup, t_max=40.0),
    "cube_pouring": TaskDef(
        name="cube_pouring", scene="table2_pouring", graspable=("cup",), capture_radius=0.08,
        policy_objects=("stand", "cup", "pot"), learn=_learn_pouring, id_layout=_pour_layout_id,
        ood_layout=_pour_layout_ood, judge=_pour_judge, setup=_pour_setup, start_in_hand=True,
        t_max=40.0, contact_ok=tuple(f"cube_{i}" for i in range(N_CUBES))),
    "pick_and_place": TaskDef(
        name="pick_and_place", scene="pick_and_place", graspable=("cube_a", "cube_b"),
        capture_radius=0.03, policy_objects=("cube_a", "cube_b", "box"), learn=_learn_pp,
        id_layout=_pp_layout_id, ood_layout=_pp_layout_ood, judge=_pp_judge, t_max=45.0,
        symmetries={"cube_a": "cube", "cube_b": "cube"}),
}


def get_task(name: str) -> TaskDef:
    from emp_core.exceptions import InvalidInputError

    try:
        return TASKS[name]
    except KeyError:
        raise InvalidInputError(f"Unknown task {name!r}; tasks: {list(TASKS)}") from None

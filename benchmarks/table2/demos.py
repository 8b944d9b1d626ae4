"""The ONE scripted demonstration of each Table II task, and the policy learned from it.

Book placing (scene ``table2_book``)
    The robot starts at home, grasps the standing book top-down (fingers across its
    thickness, TCP 2.5 cm below its top edge), lifts it 20 cm (above the rack), carries it
    at that height to 17 cm above a point 20 cm in front of the rack's rightmost slot,
    lowers it there (book 2.5 cm above the rack floor), slides it straight in through the
    front opening, opens, and retreats 10 cm up.
Cube pouring (scene ``table2_pouring``)
    The robot starts holding the cup (8 cubes inside) from the side on its stand (TCP z
    along +y, the hand on the cup's -y side, the fingers closing along x), lifts it, carries
    it beside the pot, rolls it 135 deg about the approach axis so that its mouth tips over
    the pot (towards +x), holds 1.2 s, brings it back upright onto the stand (the start
    constraint), opens and backs off 8 cm (-y).
Pick and place (scene ``pick_and_place``)
    :mod:`benchmarks.pick_and_place` unchanged (its demonstration and learning).

The book and pouring demonstrations come from :class:`sim.demonstrator.ScriptedDemonstrator`
(via-points, minimum-jerk moves that pass through non-stop via-points, human-like tremor,
drift, bowed reaches, placement and timing errors; seeded), taken directly as the TCP
trajectory, subsampled to 10 ms; the gripper signal is closed while the scripted width is
below 7.5 cm (:mod:`benchmarks.table2.camera` plays the same scripts through the simulated
camera and the tag tracker instead).

Learning: :func:`emp_core.tasks.multistep.learn_multistep_task` (gripper cuts + UVD, relevant
object per segment; UVD options :data:`SEGMENTATION`). Segments: book: grasp [close] -> carry
to the front of the slot (rack) -> slide in [open] (rack) -> retreat (rack); pouring: carry
upright beside the pot (pot) -> tilt (pot) -> back onto the stand [open] (stand) -> back off
(cup). The tilt is a segment of its own: the orientation DS of one segment turns the cup
independently of the position (it converges faster), which spills the cubes when carrying
and tilting share a segment. UVD finds no sub-goal at the pause beside the pot (the tilt is
mostly a rotation), so that cut comes from the script's timing (``demo.meta["tilt_start_s"]``,
:func:`pouring_segments`).

Poses are (7,) = (x, y, z, qx, qy, qz, qw) in ``fr3_link0`` [m].
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from benchmarks.table2.common import home_tcp_pose, nominal_poses, tcp_down, yaw_quat

__all__ = [
    "BOOK_SEGMENTATION",
    "SEGMENTATION",
    "STAND_H",
    "TCP_SIDE",
    "book_demo",
    "book_demonstrator",
    "demo_from_demonstrator",
    "learn_book",
    "learn_pick_and_place",
    "learn_pouring",
    "pouring_demo",
    "pouring_demonstrator",
    "pouring_segments",
]

TCP_SIDE = np.array([-0.5, -0.5, -0.5, 0.5])  # side grasp: TCP z along +y, x up, y along +x
#: UVD options of the book and pouring demonstrations: sub-goals at least 2 s (book) / 1.5 s
#: (pouring) apart, so that the lift after the grasp is not a segment of its own (its goal
#: would live in the rack's or the pot's frame, the held object being excluded from the
#: relevant objects: with the rack turned, that lift goal swings out of reach).
SEGMENTATION = {"gamma": 0.003, "min_segment_s": 1.5}
BOOK_SEGMENTATION = {"gamma": 0.003, "min_segment_s": 2.0}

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
SET_DOWN_H = 0.005  # [m] the cup is let go this high above the stand (no pressing into it)
PRE_POUR_HOLD_S = 0.4  # [s] the demonstrator pauses beside the pot before tilting
STAND_H = 0.05  # [m] the cup frame is this far above the stand frame at the start


def demo_from_demonstrator(demonstrator, *, dt: float = 0.01, closed_below: float = 0.075,
                           name: str = ""):
    """:class:`~emp_core.data.demonstration.Demonstration` (10 ms) from a ScriptedDemonstrator's trajectory.

    The gripper is closed (True) while the scripted width is below ``closed_below`` [m].
    """
    from emp_core.data.demonstration import Demonstration
    from emp_core.geometry.rotations import make_sign_continuous

    step = max(1, int(round(dt / (1.0 / demonstrator.spec.rate_hz))))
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


# ============================================================================ learning
def learn_book(seed: int = 0):
    """(segments, demo, nominal layout) of the book task, learned from its scripted demo."""
    from emp_core.tasks.multistep import learn_multistep_task

    nominal = nominal_poses("table2_book", ("book", "rack"))
    demo = book_demo(nominal, home_tcp_pose(), seed=seed)
    return learn_multistep_task(demo, nominal, seed=seed, **BOOK_SEGMENTATION), demo, nominal


@lru_cache(maxsize=2)
def learn_pouring(seed: int = 0):
    """(segments, demo, nominal layout) of the pouring task, learned from its scripted demo
    (cached: the OOD layout check of :mod:`benchmarks.table2.feasibility` uses its keyposes)."""
    from emp_core.tasks.multistep import learn_multistep_task

    nominal = nominal_poses("table2_pouring", ("stand", "cup", "pot"))
    demo = pouring_demo(nominal, seed=seed)
    segments = pouring_segments(demo, nominal, demo.meta["tilt_start_s"])
    return learn_multistep_task(demo, nominal, seed=seed, segments=segments), demo, nominal


def learn_pick_and_place(seed: int = 0):
    """(segments, demo, nominal layout) of :mod:`benchmarks.pick_and_place`."""
    from benchmarks.pick_and_place import learn

    segments, demo, nominal, _ = learn(seed=seed)
    return segments, demo, nominal

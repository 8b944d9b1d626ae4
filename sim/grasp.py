"""Grasp model: a suction-like rigid grasp triggered by a closing gripper around the object.

PyBullet's finger-friction grasps of small rigid boxes are fragile (the grip depends on
contact stiffness, solver iterations and finger force tuning, and objects tend to squirt out
or creep). This model keeps the *decision* physical and makes the *holding* rigid:

Attach (checked by :meth:`RigidGrasp.update`, call it after each physics step or every few):

1. the gripper is closing or squeezing: the commanded width is below the measured width by
   more than ``closing_margin`` [m];
2. the object's centre is within ``capture_radius`` [m] of the TCP (``*_hand_tcp``);
3. both fingers touch the object (PyBullet contact points between each finger link and it).

Then a ``JOINT_FIXED`` constraint is created between the hand link and the object at their
current relative pose (no snapping) with a force limit of ``max_force`` [N]: the object
moves with the hand like a part held by a suction cup, and still collides with the world
(a held cube dragged into a wall is pushed against the constraint, which gives way beyond
``max_force``).

Release: as soon as the commanded width rises above the width commanded at attach time
(the gripper opens), the constraint is removed and the object falls under physics from
where it is.

Only objects listed at construction are graspable (the box and the table never are). At most
one object is held at a time.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.poses import relative_pose

__all__ = [
    "RigidGrasp",
    "GraspEvent",
    "DEFAULT_CAPTURE_RADIUS",
    "DEFAULT_MAX_FORCE",
    "DEFAULT_CLOSING_MARGIN",
]

DEFAULT_CAPTURE_RADIUS = 0.03  # [m] TCP to object centre
DEFAULT_MAX_FORCE = 200.0  # [N] force limit of the fixed constraint
DEFAULT_CLOSING_MARGIN = 1e-3  # [m] commanded width below measured width = closing


@dataclass(frozen=True)
class GraspEvent:
    """``kind`` "attach" or "release" of ``object`` at simulated time ``t`` [s].

    ``distance`` [m]: TCP to object centre at the event.
    """

    kind: str
    object: str
    t: float
    distance: float


class RigidGrasp:
    """Suction-like rigid grasp of :class:`sim.robot.FrankaSim` objects (see module docstring).

    Parameters
    ----------
    sim : FrankaSim
        The simulator (its client, robot, finger and TCP links are used).
    objects : sequence of str
        Names of the graspable scene objects.
    capture_radius : float
        [m] maximum TCP-to-object-centre distance for an attach.
    max_force : float
        [N] force limit of the fixed constraint.
    closing_margin : float
        [m] the gripper counts as closing when ``command < measured width - closing_margin``.
    """

    def __init__(
        self,
        sim,
        objects: Sequence[str],
        *,
        capture_radius: float = DEFAULT_CAPTURE_RADIUS,
        max_force: float = DEFAULT_MAX_FORCE,
        closing_margin: float = DEFAULT_CLOSING_MARGIN,
    ) -> None:
        names = tuple(str(o) for o in objects)
        if not names:
            raise InvalidInputError("Expected at least one graspable object")
        for label, val in (
            ("capture_radius [m]", capture_radius),
            ("max_force [N]", max_force),
            ("closing_margin [m]", closing_margin),
        ):
            if not np.isfinite(float(val)) or float(val) <= 0.0:
                raise InvalidInputError(f"Expected {label} > 0, got {val!r}")
        self._pb = sim._pb
        self._sim = sim
        self._bodies = {n: sim._object_id(n) for n in names}  # raises on unknown names
        self.capture_radius = float(capture_radius)
        self.max_force = float(max_force)
        self.closing_margin = float(closing_margin)
        info = self._pb.getJointInfo(sim.robot, sim.tcp_link, physicsClientId=sim.client)
        self._hand_link = int(info[16])  # the TCP's parent link (the hand)
        self._held: str | None = None
        self._constraint: int | None = None
        self._attach_command = 0.0
        self.events: list[GraspEvent] = []

    @property
    def held(self) -> str | None:
        """Name of the held object (None when nothing is held)."""
        return self._held

    def _distance(self, name: str) -> float:
        tcp = self._sim.ee_pose()[:3]
        return float(np.linalg.norm(self._sim.object_pose(name)[:3] - tcp))

    def _fingers_touch(self, body: int) -> bool:
        pb, s = self._pb, self._sim
        return all(
            len(pb.getContactPoints(s.robot, body, f, -1, physicsClientId=s.client)) > 0
            for f in s.finger_joints
        )

    def update(self) -> GraspEvent | None:
        """Attach or release by the gripper state (see the module docstring); the event or None."""
        s = self._sim
        command = float(s.gripper_command)
        if self._held is not None:
            if command > self._attach_command + 1e-6:
                return self.release()
            return None
        if command >= s.gripper_width - self.closing_margin:
            return None
        best, best_d = None, np.inf
        for name in self._bodies:
            d = self._distance(name)
            if d < best_d:
                best, best_d = name, d
        if best is None or best_d > self.capture_radius:
            return None
        if not self._fingers_touch(self._bodies[best]):
            return None
        self._attach(best, command)
        ev = GraspEvent("attach", best, s.time, best_d)
        self.events.append(ev)
        return ev

    def _attach(self, name: str, command: float) -> None:
        pb, s = self._pb, self._sim
        ls = pb.getLinkState(s.robot, self._hand_link, physicsClientId=s.client)
        obj = s.object_pose(name)
        inv_p, inv_q = pb.invertTransform(ls[0], ls[1])
        rel_p, rel_q = pb.multiplyTransforms(
            inv_p, inv_q, obj[:3].tolist(), obj[3:].tolist()
        )  # object in the hand's inertial frame
        cid = pb.createConstraint(
            s.robot,
            self._hand_link,
            self._bodies[name],
            -1,
            pb.JOINT_FIXED,
            [0.0, 0.0, 0.0],
            rel_p,
            [0.0, 0.0, 0.0],
            parentFrameOrientation=rel_q,
            childFrameOrientation=[0.0, 0.0, 0.0, 1.0],
            physicsClientId=s.client,
        )
        pb.changeConstraint(cid, maxForce=self.max_force, physicsClientId=s.client)
        self._constraint = cid
        self._held = name
        self._attach_command = command

    def release(self) -> GraspEvent | None:
        """Let go of the held object (no-op and None when nothing is held)."""
        if self._held is None or self._constraint is None:
            return None
        s = self._sim
        self._pb.removeConstraint(self._constraint, physicsClientId=s.client)
        ev = GraspEvent("release", self._held, s.time, self._distance(self._held))
        self.events.append(ev)
        self._held = None
        self._constraint = None
        return ev

    def held_object2tcp(self) -> NDArray[np.float64] | None:
        """(7,) pose of the held object in the TCP frame (None when nothing is held)."""
        if self._held is None:
            return None
        return relative_pose(self._sim.object_pose(self._held), self._sim.ee_pose())

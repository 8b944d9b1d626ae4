"""The tagged handheld demonstration gripper drawn in a PyBullet client (visual only).

A tag cube (the tags of a :class:`~emp_perception.bodies.TagBody`, body frame = cube centre), a
palm, a pistol grip and two fingers whose opening follows the gripper width. No mass and no
collision: it never pushes anything; objects it "grasps" are carried kinematically by the
simulator (:meth:`sim.robot.FrankaSim.hold_object`). Poses are (7,) = (x, y, z, qx, qy, qz, qw)
[m] in the PyBullet world frame (``fr3_link0``). The TCP frame is the Franka hand's convention
(``z`` the approach direction, ``y`` the finger closing axis); ``tcp2body`` is the TCP frame in
the tag-cube frame (default :data:`emp_perception.extract.DEFAULT_TCP2GRIPPER`: the cube 0.11 m
behind the TCP, its ``+z`` face pointing away from the fingers, turned by 45 deg about the
approach axis).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.poses import compose_poses, relative_pose
from emp_core.geometry.rotations import check_pose
from emp_perception.extract import DEFAULT_TCP2GRIPPER

__all__ = ["DemoGripperBody"]


class DemoGripperBody:
    """Visual model of the demonstration gripper in a PyBullet client (see the module docstring).

    Parameters
    ----------
    client : int
        PyBullet physics client id.
    tag_body : TagBody
        Tags on the cube (``tag2body`` about the cube centre).
    tcp2body : (7,)
        TCP frame in the cube frame.
    cube_rgba, grip_rgba : (4,)
        Colours.
    tag_kwargs
        Passed to :func:`sim.tags.attach_tags`.
    """

    FINGER_LENGTH = 0.05  # [m] along the TCP z, fingertips 5 mm beyond the TCP
    FINGER_SIZE = (0.018, 0.008)  # [m] along TCP x, along TCP y (thickness)
    PALM_SIZE = (0.03, 0.11, 0.025)  # [m] TCP x, y, z

    def __init__(
        self,
        client: int,
        tag_body,
        tcp2body: npt.ArrayLike = DEFAULT_TCP2GRIPPER,
        *,
        cube_rgba=(0.25, 0.25, 0.28, 1.0),
        grip_rgba=(0.15, 0.15, 0.15, 1.0),
        **tag_kwargs,
    ) -> None:
        import pybullet as pb

        from .tags import attach_tags

        self._pb = pb
        self.client = client
        self.tcp2body = check_pose(tcp2body, name="tcp2body")
        self.tcp2body.setflags(write=False)
        self.body2tcp = relative_pose(np.array([0, 0, 0, 0, 0, 0, 1.0]), self.tcp2body)
        # cube half size: tags sit 0.5 mm outside the cube's faces
        half = min(float(np.max(np.abs(t.tag2body[:3, 3]))) for t in tag_body.tags) - 0.0005
        if not 0.005 < half < 0.5:
            raise InvalidInputError(
                f"tag body {tag_body.name!r}: cannot infer a cube size from its tag offsets"
            )
        self.cube_half = half
        c = client
        far = [0.0, 0.0, -10.0]
        # cube + palm + grip in the cube (body) frame; palm and grip placed through body2tcp
        palm_z_tcp = -self.FINGER_LENGTH + 0.005 - 0.5 * self.PALM_SIZE[2]
        palm_in_body = compose_poses(self.tcp2body, np.array([0.0, 0.0, palm_z_tcp, 0, 0, 0, 1.0]))
        grip_in_body = compose_poses(
            self.tcp2body,
            np.array([-0.06, 0.0, palm_z_tcp - 0.01, 0.0, math.sin(-0.35), 0.0, math.cos(-0.35)]),
        )
        vis = pb.createVisualShapeArray(
            [pb.GEOM_BOX] * 3,
            halfExtents=[[half] * 3, [0.5 * v for v in self.PALM_SIZE], [0.06, 0.014, 0.012]],
            visualFramePositions=[[0, 0, 0], palm_in_body[:3].tolist(), grip_in_body[:3].tolist()],
            visualFrameOrientations=[
                [0, 0, 0, 1],
                palm_in_body[3:].tolist(),
                grip_in_body[3:].tolist(),
            ],
            rgbaColors=[list(cube_rgba), list(grip_rgba), list(grip_rgba)],
            physicsClientId=c,
        )
        self.body_id = pb.createMultiBody(0.0, -1, vis, basePosition=far, physicsClientId=c)
        fvis = pb.createVisualShape(
            pb.GEOM_BOX,
            halfExtents=[
                0.5 * self.FINGER_SIZE[0],
                0.5 * self.FINGER_SIZE[1],
                0.5 * self.FINGER_LENGTH,
            ],
            rgbaColor=list(grip_rgba),
            physicsClientId=c,
        )
        self.finger_ids = [
            pb.createMultiBody(0.0, -1, fvis, basePosition=far, physicsClientId=c) for _ in range(2)
        ]
        self.tags = attach_tags(c, self.body_id, tag_body.tags, **tag_kwargs)
        self.tcp_pose = np.array([0.0, 0.0, -10.0, 0.0, 0.0, 0.0, 1.0])
        self.width = 0.0
        self._dirty = True

    def set_state(self, tcp_pose: npt.ArrayLike, width: float) -> None:
        """Set the TCP pose (7,) in the world and the width [m]; applied lazily by :meth:`apply`."""
        self.tcp_pose = np.array(tcp_pose, dtype=float)
        self.width = float(width)
        self._dirty = True

    def body_pose(self) -> NDArray[np.float64]:
        """(7,) cube (tag body) frame in the world, for the current state."""
        return compose_poses(self.tcp_pose, self.body2tcp)

    def apply(self) -> None:
        """Move the PyBullet bodies and tag plates to the current state (call before rendering)."""
        if not self._dirty:
            return
        pb, c = self._pb, self.client
        body = self.body_pose()
        pb.resetBasePositionAndOrientation(
            self.body_id, body[:3].tolist(), body[3:].tolist(), physicsClientId=c
        )
        for sign, fid in zip((1.0, -1.0), self.finger_ids, strict=True):
            y = sign * (0.5 * self.width + 0.5 * self.FINGER_SIZE[1])
            f = compose_poses(
                self.tcp_pose, np.array([0.0, y, 0.005 - 0.5 * self.FINGER_LENGTH, 0, 0, 0, 1.0])
            )
            pb.resetBasePositionAndOrientation(
                fid, f[:3].tolist(), f[3:].tolist(), physicsClientId=c
            )
        self.tags.sync()
        self._dirty = False

"""Which joints and links of a loaded URDF are the arm's, the fingers' and the TCP (PyBullet).

The simulator accepts the Panda URDF of example-robot-data (``panda_*`` names) or one with FR3
names (``fr3_*``): arm joints ``*_joint1..7``, finger joints ``*_finger_joint1/2``, TCP link
``*_hand_tcp``. Joint limits [rad] are the URDF's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError

__all__ = ["ArmJoints", "find_arm_joints"]

_ARM_NAME_SETS = (
    tuple(f"panda_joint{i}" for i in range(1, 8)),
    tuple(f"fr3_joint{i}" for i in range(1, 8)),
)
_FINGER_NAME_SETS = (
    ("panda_finger_joint1", "panda_finger_joint2"),
    ("fr3_finger_joint1", "fr3_finger_joint2"),
)
_TCP_LINK_NAMES = ("panda_hand_tcp", "fr3_hand_tcp")


@dataclass(frozen=True)
class ArmJoints:
    """PyBullet indices of the robot's joints and links.

    Attributes
    ----------
    urdf_joint_names : (7,) names of the arm joints in the URDF.
    arm : (7,) joint indices of the arm; fingers : (2,) of the finger joints.
    tcp_link : int
        Link index of the TCP.
    q_lower, q_upper : (7,) arm joint position limits [rad].
    dof : joint indices of every movable joint, in PyBullet's dof order (inverse dynamics).
    """

    urdf_joint_names: tuple[str, ...]
    arm: tuple[int, ...]
    fingers: tuple[int, ...]
    tcp_link: int
    q_lower: NDArray[np.float64]
    q_upper: NDArray[np.float64]
    dof: tuple[int, ...]


def find_arm_joints(client: int, robot: int, urdf_path: str | Path) -> ArmJoints:
    """The arm, finger and TCP indices of body ``robot`` in PyBullet client ``client``.

    Raises
    ------
    InvalidInputError
        The URDF (``urdf_path``, for the message) lacks one of the expected joints or links.
    """
    import pybullet as pb

    c = client
    joints: dict[str, int] = {}
    links: dict[str, int] = {}
    lower, upper = {}, {}
    for j in range(pb.getNumJoints(robot, physicsClientId=c)):
        info = pb.getJointInfo(robot, j, physicsClientId=c)
        name = info[1].decode()
        joints[name] = j
        links[info[12].decode()] = j
        lower[name], upper[name] = info[8], info[9]
    arm_names = next((s for s in _ARM_NAME_SETS if all(n in joints for n in s)), None)
    finger_names = next((s for s in _FINGER_NAME_SETS if all(n in joints for n in s)), None)
    tcp = next((links[n] for n in _TCP_LINK_NAMES if n in links), None)
    if arm_names is None or finger_names is None or tcp is None:
        raise InvalidInputError(
            f"URDF {urdf_path} lacks the expected joints/links (panda_* or fr3_*: "
            f"joint1..7, "
            f"finger_joint1/2, hand_tcp); it has joints {sorted(joints)}"
        )
    dof = tuple(
        j
        for j in range(pb.getNumJoints(robot, physicsClientId=c))
        if pb.getJointInfo(robot, j, physicsClientId=c)[2] != pb.JOINT_FIXED
    )
    return ArmJoints(
        urdf_joint_names=arm_names,
        arm=tuple(joints[n] for n in arm_names),
        fingers=tuple(joints[n] for n in finger_names),
        tcp_link=tcp,
        q_lower=np.array([lower[n] for n in arm_names]),
        q_upper=np.array([upper[n] for n in arm_names]),
        dof=dof,
    )

"""Franka Research 3 facts used on the ROS side (ROS-free module).

The Panda URDF of ``example-robot-data`` stands in for the FR3: same kinematic chain
(checked on real recorded FR3 data: FK of the recorded joints reproduces ``O_T_EE``
to 0.2 mm / 0.25 deg). ROS-side names are FR3 names; the URDF keeps Panda names.
Limits are Franka's published FR3 values.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

__all__ = [
    "JOINT_NAMES",
    "URDF_JOINT_NAMES",
    "FINGER_JOINT_NAMES",
    "BASE_FRAME",
    "TCP_FRAME",
    "fr3_named_urdf",
    "URDF_TCP_FRAME",
    "Q_LOWER",
    "Q_UPPER",
    "DQ_MAX",
    "TAU_MAX",
    "Q_HOME",
    "default_urdf_path",
    "robot_data_share_dir",
]

JOINT_NAMES: tuple[str, ...] = tuple(f"fr3_joint{i}" for i in range(1, 8))
URDF_JOINT_NAMES: tuple[str, ...] = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINT_NAMES: tuple[str, ...] = ("panda_finger_joint1", "panda_finger_joint2")
BASE_FRAME = "fr3_link0"
TCP_FRAME = "fr3_hand_tcp"
URDF_TCP_FRAME = "panda_hand_tcp"

Q_LOWER = np.array([-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159])  # [rad]
Q_UPPER = np.array([2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159])  # [rad]
DQ_MAX = np.array([2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26])  # [rad/s]
TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])  # [N m]
# Franka's usual "ready" configuration (TCP in front of the base, pointing down).
Q_HOME = np.array([0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398])
for _a in (Q_LOWER, Q_UPPER, DQ_MAX, TAU_MAX, Q_HOME):
    _a.setflags(write=False)


def fr3_named_urdf(urdf_text: str) -> str:
    """The URDF text with its ``panda_*`` link and joint names renamed ``fr3_*``.

    The Panda URDF stands in for the FR3 (same kinematics); ``/joint_states`` and every frame
    here use the FR3 names, so the ``robot_description`` published for RViz / Foxglove must
    too. Only ``name``, ``link``, ``parent``/``child`` and ``joint`` attribute values are
    renamed; mesh file names (``panda_description/...``) are left as they are.
    """
    import re

    return re.sub(r'\b(name|link|joint)="panda_', r'\1="fr3_', urdf_text)


def robot_data_share_dir() -> Path:
    """``<site-packages>/cmeel.prefix/share`` of example-robot-data (pinocchio package dir)."""
    import example_robot_data  # noqa: F401  (only to locate site-packages)

    for entry in map(Path, __import__("sys").path):
        cand = entry / "cmeel.prefix" / "share"
        if (cand / "example-robot-data").is_dir():
            return cand
    raise FileNotFoundError(
        "example-robot-data share directory not found (pip install example-robot-data)"
    )


def default_urdf_path() -> Path:
    """Path of the Panda URDF used as FR3 stand-in; ``EMP_URDF`` overrides it."""
    env = os.environ.get("EMP_URDF")
    if env:
        return Path(env)
    return (
        robot_data_share_dir()
        / "example-robot-data"
        / "robots"
        / "panda_description"
        / "urdf"
        / "panda.urdf"
    )

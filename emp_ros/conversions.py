"""Message <-> array converters (geometry_msgs, builtin_interfaces).

A pose array is (7,) = (x, y, z, qx, qy, qz, qw) [m]; a twist is two (3,) arrays
(linear [m/s], angular [rad/s]) in the message's frame.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "pose_from_msg",
    "fill_pose_msg",
    "fill_twist_msg",
    "twist_from_msg",
    "stamp_to_sec",
    "sec_to_stamp",
]


def pose_from_msg(msg) -> NDArray[np.float64]:
    """(7,) pose from a geometry_msgs/Pose or PoseStamped (no normalisation, no checks)."""
    p = getattr(msg, "pose", msg)
    return np.array([p.position.x, p.position.y, p.position.z,
                     p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w])


def fill_pose_msg(pose_msg, pose: NDArray[np.float64]) -> None:
    """Write a (7,) pose into a geometry_msgs/Pose in place."""
    pose_msg.position.x, pose_msg.position.y, pose_msg.position.z = (float(v) for v in pose[:3])
    (pose_msg.orientation.x, pose_msg.orientation.y,
     pose_msg.orientation.z, pose_msg.orientation.w) = (float(v) for v in pose[3:7])


def fill_twist_msg(twist_msg, linear: NDArray[np.float64], angular: NDArray[np.float64]) -> None:
    """Write linear/angular (3,) arrays into a geometry_msgs/Twist in place."""
    twist_msg.linear.x, twist_msg.linear.y, twist_msg.linear.z = (float(v) for v in linear)
    twist_msg.angular.x, twist_msg.angular.y, twist_msg.angular.z = (float(v) for v in angular)


def twist_from_msg(msg) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(linear (3,), angular (3,)) from a Twist or TwistStamped."""
    t = getattr(msg, "twist", msg)
    return (np.array([t.linear.x, t.linear.y, t.linear.z]),
            np.array([t.angular.x, t.angular.y, t.angular.z]))


def stamp_to_sec(stamp) -> float:
    """builtin_interfaces/Time -> seconds."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def sec_to_stamp(stamp, t: float) -> None:
    """Write seconds into a builtin_interfaces/Time in place."""
    sec = int(np.floor(t))
    stamp.sec = sec
    stamp.nanosec = int(round((t - sec) * 1e9)) % 1_000_000_000

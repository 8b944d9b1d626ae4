"""Demonstration to task: clean a camera-tracked demonstration, find keyposes, fit the policy."""

from __future__ import annotations

__all__ = ["DEFAULT_TCP2GRIPPER"]

#: TCP frame of the bundled demonstration gripper in its tag-cube (body) frame, (7,) =
#: (x, y, z, qx, qy, qz, qw): the TCP lies 0.11 m along the cube's -z, its approach axis z
#: pointing away from the cube's +z face; the cube is mounted turned by 45 deg about that axis
#: (so a camera facing the gripper's side sees two side tags and the top one).
DEFAULT_TCP2GRIPPER = (0.0, 0.0, -0.11, 0.9238795325112867, 0.3826834323650898, 0.0, 0.0)

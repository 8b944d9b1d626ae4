"""RViz / Foxglove markers of a policy: Gaussians (1-sigma ellipsoids), predicted path, attractor."""

from __future__ import annotations

import numpy as np

from emp_core.geometry.rotations import matrix_from_quaternion, quaternion_from_matrix

from .conversions import fill_pose_msg

__all__ = ["policy_markers"]

PATH_DT = 0.05  # [s] coarse integration step of the predicted path
PATH_STEPS = 120


def policy_markers(policy, ee_pose, frame_id: str, stamp, namespace: str = "emp"):
    """visualization_msgs/MarkerArray for ``policy``; the path starts at ``ee_pose`` (7,) if given."""
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray

    arr = MarkerArray()
    clear = Marker()
    clear.action = Marker.DELETEALL
    arr.markers.append(clear)
    mix = policy.position.mixture
    for k in range(mix.n_components):
        w, V = np.linalg.eigh(mix.covariances[k])
        if np.linalg.det(V) < 0:
            V[:, 0] *= -1
        m = Marker()
        m.header.frame_id = frame_id
        m.header.stamp = stamp
        m.ns = f"{namespace}/gaussians"
        m.id = k
        m.type = Marker.SPHERE
        m.action = Marker.ADD
        fill_pose_msg(m.pose, np.concatenate([mix.means[k], quaternion_from_matrix(V)]))
        m.scale.x, m.scale.y, m.scale.z = (float(2.0 * np.sqrt(max(v, 1e-10))) for v in w)
        m.color.r, m.color.g, m.color.b, m.color.a = 1.0, 0.55, 0.0, 0.35
        arr.markers.append(m)
    att = policy.attractor_pose
    R = matrix_from_quaternion(att[3:])
    for i, rgb in enumerate(((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))):
        m = Marker()
        m.header.frame_id = frame_id
        m.header.stamp = stamp
        m.ns = f"{namespace}/attractor"
        m.id = i
        m.type = Marker.ARROW
        m.action = Marker.ADD
        m.points = [
            Point(x=float(att[0]), y=float(att[1]), z=float(att[2])),
            Point(**dict(zip("xyz", (float(v) for v in att[:3] + 0.06 * R[:, i]), strict=True))),
        ]
        m.scale.x, m.scale.y, m.scale.z = 0.006, 0.012, 0.015
        m.color.r, m.color.g, m.color.b = rgb
        m.color.a = 1.0
        m.pose.orientation.w = 1.0
        arr.markers.append(m)
    if ee_pose is not None:
        roll = policy.rollout(
            ee_pose,
            dt=PATH_DT,
            max_steps=PATH_STEPS,
            position_tol=2e-3,
            orientation_tol=np.deg2rad(2.0),
        )
        m = Marker()
        m.header.frame_id = frame_id
        m.header.stamp = stamp
        m.ns = f"{namespace}/predicted_path"
        m.id = 0
        m.type = Marker.LINE_STRIP
        m.action = Marker.ADD
        m.pose.orientation.w = 1.0
        m.scale.x = 0.004
        m.color.r, m.color.g, m.color.b, m.color.a = 0.1, 0.4, 1.0, 0.9
        m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in roll.poses]
        arr.markers.append(m)
    return arr

"""The scene camera as matrices: OpenGL ones for PyBullet's renderer (pinhole intrinsics kept
exact), and the calibration a camera_info message carries.

Frames: the camera pose is ``camera_color_optical_frame`` in ``fr3_link0`` (z forward, x right,
y down), (7,) = (x, y, z, qx, qy, qz, qw); matrices are 16 floats, column-major, as
``pybullet.getCameraImage`` takes them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from emp_core.geometry.rotations import matrix_from_quaternion

from .scene_model import CameraSpec

__all__ = ["opengl_view_matrix", "opengl_projection_matrix", "camera_info_matrices"]


def opengl_view_matrix(camera2base_pose: NDArray[np.float64]) -> list[float]:
    """PyBullet/OpenGL view matrix (16 floats, column-major) of an optical-frame pose (7,).

    The optical frame has z forward, x right, y down; the OpenGL camera looks along -z with
    y up, i.e. it is the optical frame rotated by pi about x.
    """
    R = matrix_from_quaternion(camera2base_pose[3:]) @ np.diag(
        [1.0, -1.0, -1.0]
    )  # gl camera -> base
    t = np.asarray(camera2base_pose[:3], dtype=float)
    base2gl = np.eye(4)
    base2gl[:3, :3] = R.T
    base2gl[:3, 3] = -R.T @ t
    return base2gl.T.reshape(-1).tolist()


def opengl_projection_matrix(camera: CameraSpec) -> list[float]:
    """OpenGL projection (16 floats, column-major) reproducing the pinhole intrinsics.

    Pixel (u, v) of the rendered image (row 0 at the top) shows the point with
    ``u = fx X / Z + cx``, ``v = fy Y / Z + cy`` (optical frame), pixel centres at integer
    coordinates (OpenCV convention). TinyRenderer samples column u at NDC ``x = 2 u / w - 1``
    and, its buffer being flipped vertically, row v at ``y = 1 - 2 (v + 1) / h`` (measured on
    rendered images; the tests check it to a fraction of a pixel).
    """
    w, h, n, f = camera.width, camera.height, camera.near, camera.far
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * camera.fx / w
    P[0, 2] = 1.0 - 2.0 * camera.cx / w
    P[1, 1] = 2.0 * camera.fy / h
    P[1, 2] = 2.0 * (camera.cy + 1.0) / h - 1.0
    P[2, 2] = -(f + n) / (f - n)
    P[2, 3] = -2.0 * f * n / (f - n)
    P[3, 2] = -1.0
    return P.T.reshape(-1).tolist()


def camera_info_matrices(
    camera: CameraSpec,
) -> tuple[list[float], list[float], list[float], list[float]]:
    """(D (5,), K (9,), R (9,), P (12,)), row-major, as a ``sensor_msgs/CameraInfo`` carries
    them: ``plumb_bob`` with zero distortion, the intrinsics K [px], R = identity (no
    rectification), P = [K | 0]."""
    K = camera.K
    P = np.zeros((3, 4))
    P[:, :3] = K
    D = [0.0] * 5
    return D, K.reshape(-1).tolist(), np.eye(3).reshape(-1).tolist(), P.reshape(-1).tolist()

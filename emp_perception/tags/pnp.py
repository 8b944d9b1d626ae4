"""Pose of one square tag from its corners: both IPPE solutions of ``solvePnP``.

:func:`tag_pose_candidates` keeps both solutions of ``SOLVEPNP_IPPE_SQUARE`` (a planar square
is ambiguous when seen small or face-on); the multi-tag fusion decides between them. Also the
conversions between OpenCV's (rvec, tvec) pair and a (4, 4) transform.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError

from .camera import CameraModel

__all__ = ["rvec_tvec_from_transform", "tag_pose_candidates", "transform_from_rvec_tvec"]


def transform_from_rvec_tvec(
    rvec: npt.ArrayLike, tvec: npt.ArrayLike
) -> NDArray[np.float64]:
    """(4, 4) transform from OpenCV's rotation vector (3,) [rad] and translation (3,) [m]."""
    import cv2

    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3))[0]
    T[:3, 3] = np.asarray(tvec, dtype=float).reshape(3)
    return T


def rvec_tvec_from_transform(
    T: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """OpenCV's (rvec (3, 1) [rad], tvec (3, 1) [m]) of a (4, 4) transform (inverse of
    :func:`transform_from_rvec_tvec`)."""
    import cv2

    return cv2.Rodrigues(T[:3, :3])[0].reshape(3, 1), T[:3, 3].reshape(3, 1).copy()


def tag_pose_candidates(
    corners: npt.ArrayLike, size: float, camera: CameraModel
) -> tuple[tuple[NDArray[np.float64], float], ...]:
    """Both IPPE solutions for one square tag, best first.

    Parameters
    ----------
    corners : (4, 2)
        Detected corner pixels (TL, TR, BR, BL; OpenCV convention).
    size : float
        Tag edge [m].
    camera : CameraModel

    Returns
    -------
    tuple of (tag2camera (4, 4), rms_px float)
        Sorted by reprojection RMS [px]; solutions with the tag behind the camera are left out.
    """
    import cv2

    c = np.asarray(corners, dtype=float).reshape(4, 2)
    if not (math.isfinite(size) and size > 0):
        raise InvalidInputError(f"size: expected a positive tag edge [m], got {size!r}")
    h = 0.5 * float(size)
    obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    try:
        n, rvecs, tvecs, errs = cv2.solvePnPGeneric(
            obj, c, camera.K, camera.dist, flags=cv2.SOLVEPNP_IPPE_SQUARE
        )
    except cv2.error:
        return ()
    out = []
    for k in range(int(n)):
        T = transform_from_rvec_tvec(rvecs[k], tvecs[k])
        if T[2, 3] <= 0 or not np.all(np.isfinite(T)):
            continue
        out.append((T, float(np.ravel(errs)[k]) if errs is not None else float("nan")))
    out.sort(key=lambda x: x[1])
    return tuple(out)

"""Pose composition: ``c2b = a2b * c2a`` and its inverse, for (7,) poses.

A pose is (7,) = (x, y, z, qx, qy, qz, qw) [m], unit quaternion scalar last; ``a2b`` is the
pose of frame a in frame b (it maps coordinates in a to coordinates in b). Composition::

    c2b = a2b * c2a:   p_c2b = p_a2b + R(q_a2b) p_c2a,   q_c2b = q_a2b q_c2a / |q_a2b q_c2a|

One operation in three forms, with the same result for the same input:

* :func:`compose_poses` -- one pose (7,), numpy; the form to use by default;
* :func:`compose_poses_batch` -- many poses a2b (n, 7) with one c2a (7,), the same formula
  with the quaternion products vectorised;
* :func:`compose_poses_floats` -- one pose on Python floats, the control-rate path: an
  adaptation composes a handful of single poses, for which numpy's per-call overhead is
  many times the arithmetic. Its rounding may differ from the numpy forms in the last bit.

:func:`relative_pose` is the inverse (``c2a = a2b^-1 * c2b``). The scalar float forms of the
quaternion product and the rotation matrix (:func:`quat_multiply_floats`,
:func:`matrix_from_quaternion_floats`) are the formulas of
:func:`emp_core.geometry.rotations.quat_multiply` and
:func:`~emp_core.geometry.rotations.matrix_from_quaternion` on floats.

All functions here are unchecked: callers validate their poses at the public boundary.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from .rotations import matrix_from_quaternion, quat_conjugate, quat_multiply

__all__ = [
    "compose_poses",
    "compose_poses_batch",
    "compose_poses_floats",
    "relative_pose",
    "rotation_delta",
    "quat_multiply_floats",
    "quat_normalize_floats",
    "matrix_from_quaternion_floats",
]


def compose_poses(a2b: npt.ArrayLike, c2a: npt.ArrayLike) -> NDArray[np.float64]:
    """Pose ``c2b = a2b * c2a`` (7,) of frame c in frame b; inputs (7,) unit quaternions.

    Unchecked; the quaternion of the result is normalised, sign as computed.
    """
    A = np.asarray(a2b, dtype=float)
    C = np.asarray(c2a, dtype=float)
    q = quat_multiply(A[3:], C[3:])
    q = q / np.linalg.norm(q)
    return np.concatenate([A[:3] + matrix_from_quaternion(A[3:]) @ C[:3], q])


def compose_poses_batch(a2b: NDArray[np.float64], c2a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Poses ``c2b = a2b[i] * c2a`` (n, 7) for poses ``a2b`` (n, 7) and one ``c2a`` (7,).

    The batch form of :func:`compose_poses` (the same formula, the quaternions in one
    vectorised product; rows equal to :func:`compose_poses` of each pose). Unchecked: float
    arrays with unit quaternions.
    """
    out = np.empty_like(a2b)
    for i, p in enumerate(a2b):
        out[i, :3] = p[:3] + matrix_from_quaternion(p[3:]) @ c2a[:3]
    q = quat_multiply(a2b[:, 3:], np.broadcast_to(c2a[3:], (a2b.shape[0], 4)))
    out[:, 3:] = q / np.linalg.norm(q, axis=1, keepdims=True)
    return out


def relative_pose(c2b: npt.ArrayLike, a2b: npt.ArrayLike) -> NDArray[np.float64]:
    """Pose ``c2a = a2b^-1 * c2b`` (7,) of frame c in frame a (inverse of :func:`compose_poses`)."""
    Cb = np.asarray(c2b, dtype=float)
    A = np.asarray(a2b, dtype=float)
    qa_inv = quat_conjugate(A[3:])
    q = quat_multiply(qa_inv, Cb[3:])
    q = q / np.linalg.norm(q)
    return np.concatenate([matrix_from_quaternion(A[3:]).T @ (Cb[:3] - A[:3]), q])


# ---------------------------------------------------------------- scalar (float) forms


def quat_multiply_floats(
    a: Sequence[float], b: Sequence[float]
) -> tuple[float, float, float, float]:
    """Hamilton product a * b of two (x, y, z, w) quaternions given as 4 floats."""
    x1, y1, z1, w1 = a
    x2, y2, z2, w2 = b
    return (
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
    )


def quat_normalize_floats(q: Sequence[float]) -> tuple[float, ...]:
    """``q / |q|`` for a quaternion (or any vector) given as floats."""
    if len(q) == 4:  # unrolled: the same sum, in the same order, without a generator
        x, y, z, w = q
        n = math.sqrt(x * x + y * y + z * z + w * w)
        return (x / n, y / n, z / n, w / n)
    n = math.sqrt(sum(v * v for v in q))
    return tuple(v / n for v in q)


def matrix_from_quaternion_floats(q: Sequence[float]) -> list[list[float]]:
    """Rotation matrix (3 rows of 3 floats) of a unit (x, y, z, w) quaternion."""
    x, y, z, w = q
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return [
        [1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)],
        [2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)],
        [2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)],
    ]


def compose_poses_floats(
    a2b: NDArray[np.float64], c2a: NDArray[np.float64] | Sequence[float]
) -> NDArray[np.float64]:
    """:func:`compose_poses` (``c2b = a2b * c2a``, (7,) poses) computed on Python floats.

    The scalar fast path for single poses on the control-rate path; unchecked.
    """
    a = a2b.tolist()
    c = c2a.tolist() if isinstance(c2a, np.ndarray) else list(c2a)
    q = quat_normalize_floats(quat_multiply_floats(a[3:], c[3:]))
    Ra = matrix_from_quaternion_floats(a[3:])
    cx, cy, cz = c[:3]
    return np.array(
        [a[i] + (Ra[i][0] * cx + Ra[i][1] * cy + Ra[i][2] * cz) for i in range(3)] + list(q)
    )


def rotation_delta(
    q_new: NDArray[np.float64], q_old: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(dq (4,), R (3, 3))`` with ``dq = q_new q_old^-1`` (unit, xyzw): the world-frame
    rotation taking orientation ``q_old`` to ``q_new``, and its matrix. Computed on floats."""
    x, y, z, w = q_old.tolist()
    dq = quat_normalize_floats(quat_multiply_floats(q_new.tolist(), (-x, -y, -z, w)))
    return np.array(dq), np.array(matrix_from_quaternion_floats(dq))

"""Rotations, quaternions and rigid transforms.

Conventions (the whole project):

* Quaternions are ``(x, y, z, w)``, scalar last, unit norm. A single quaternion has
  shape ``(4,)``, a batch ``(n, 4)``.
* A pose is ``(7,) = (x, y, z, qx, qy, qz, qw)``: position [m] then orientation.
* A rigid transform is a ``(4, 4)`` homogeneous matrix named by its frames:
  ``object2base`` maps coordinates expressed in the object frame to the base frame.
* Rotation vectors (axis * angle) are ``(3,)`` [rad].

Checked public functions (``check_*``, ``*_from_*``) validate their input; the
underscore versions are unchecked and meant for hot loops.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError

__all__ = [
    "check_quaternion",
    "check_quaternions",
    "check_pose",
    "check_transform",
    "quat_xyzw_from_wxyz",
    "quat_wxyz_from_xyzw",
    "quat_multiply",
    "quat_conjugate",
    "matrix_from_quaternion",
    "quaternion_from_matrix",
    "quaternion_from_rotvec",
    "rotvec_from_quaternion",
    "slerp",
    "make_sign_continuous",
    "quaternion_distance",
    "transform_from_pose",
    "pose_from_transform",
    "invert_transform",
    "orthonormalize_rotation",
]

_NORM_TOL = 1e-6


def check_quaternion(
    q: npt.ArrayLike, *, normalize: bool = True, name: str = "quaternion"
) -> NDArray[np.float64]:
    """Validate one (x, y, z, w) quaternion and return a normalised float copy.

    Parameters
    ----------
    q : array-like, shape (4,)
    normalize : bool
        If True (default) a finite, non-zero quaternion is normalised. If False it must
        already have unit norm (within 1e-6).

    Raises
    ------
    InvalidInputError
        Wrong shape, non-finite, zero norm, or (``normalize=False``) not unit norm.
    """
    arr = np.array(q, dtype=float)
    if arr.shape != (4,):
        raise InvalidInputError(
            f"Expected {name} with shape (4,), got array with shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"Expected a finite {name}, got {arr}")
    n = np.linalg.norm(arr)
    if n < 1e-12:
        raise InvalidInputError(f"Expected a non-zero {name}, got {arr}")
    if not normalize and abs(n - 1.0) > _NORM_TOL:
        raise InvalidInputError(f"Expected a unit {name}, got norm {n:.6g}")
    return arr / n


def check_quaternions(
    Q: npt.ArrayLike, *, normalize: bool = True, name: str = "quaternions"
) -> NDArray[np.float64]:
    """Validate a batch of (x, y, z, w) quaternions, shape (n, 4); return a normalised copy."""
    arr = np.array(Q, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise InvalidInputError(
            f"Expected {name} with shape (n, 4), got array with shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"Expected finite {name}")
    n = np.linalg.norm(arr, axis=1)
    if np.any(n < 1e-12):
        raise InvalidInputError(f"Expected non-zero {name}; row {int(np.argmin(n))} has zero norm")
    if not normalize and np.any(np.abs(n - 1.0) > _NORM_TOL):
        raise InvalidInputError(
            f"Expected unit {name}; max norm error {np.max(np.abs(n - 1.0)):.3g}"
        )
    return arr / n[:, None]


def check_pose(
    pose: npt.ArrayLike, *, normalize: bool = True, name: str = "pose"
) -> NDArray[np.float64]:
    """Validate a pose (7,) = (x, y, z, qx, qy, qz, qw); return a copy with unit quaternion."""
    arr = np.array(pose, dtype=float)
    if arr.shape != (7,):
        raise InvalidInputError(
            f"Expected {name} with shape (7,), got array with shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"Expected a finite {name}, got {arr}")
    arr[3:] = check_quaternion(arr[3:], normalize=normalize, name=f"{name} quaternion")
    return arr


def check_transform(T: npt.ArrayLike, *, name: str = "transform") -> NDArray[np.float64]:
    """Validate a (4, 4) rigid transform (orthonormal rotation, last row 0 0 0 1)."""
    arr = np.array(T, dtype=float)
    if arr.shape != (4, 4):
        raise InvalidInputError(
            f"Expected {name} with shape (4, 4), got array with shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"Expected a finite {name}")
    R = arr[:3, :3]
    if np.max(np.abs(R.T @ R - np.eye(3))) > 1e-5 or np.linalg.det(R) < 0:
        raise InvalidInputError(f"Expected {name} with a proper rotation block")
    if np.max(np.abs(arr[3] - [0, 0, 0, 1])) > 1e-9:
        raise InvalidInputError(f"Expected {name} with last row (0, 0, 0, 1)")
    return arr


def quat_xyzw_from_wxyz(q: npt.ArrayLike) -> NDArray[np.float64]:
    """Reorder scalar-first quaternion(s) (..., 4) to scalar-last. Use only in loaders."""
    arr = np.asarray(q, dtype=float)
    return np.concatenate([arr[..., 1:4], arr[..., :1]], axis=-1)


def quat_wxyz_from_xyzw(q: npt.ArrayLike) -> NDArray[np.float64]:
    """Reorder scalar-last quaternion(s) (..., 4) to scalar-first."""
    arr = np.asarray(q, dtype=float)
    return np.concatenate([arr[..., 3:4], arr[..., :3]], axis=-1)


def quat_multiply(q1: npt.ArrayLike, q2: npt.ArrayLike) -> NDArray[np.float64]:
    """Hamilton product q1 * q2 of (x, y, z, w) quaternions, broadcasting over (..., 4).

    ``matrix_from_quaternion(q1 * q2) == matrix_from_quaternion(q1) @ matrix_from_quaternion(q2)``.
    """
    a = np.asarray(q1, dtype=float)
    b = np.asarray(q2, dtype=float)
    x1, y1, z1, w1 = np.moveaxis(a, -1, 0)
    x2, y2, z2, w2 = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        ],
        axis=-1,
    )


def quat_conjugate(q: npt.ArrayLike) -> NDArray[np.float64]:
    """Conjugate (= inverse for unit quaternions), (..., 4) xyzw."""
    arr = np.array(q, dtype=float)
    arr[..., :3] *= -1.0
    return arr


def matrix_from_quaternion(q: npt.ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix (..., 3, 3) from unit (x, y, z, w) quaternion(s) (..., 4)."""
    arr = np.asarray(q, dtype=float)
    x, y, z, w = np.moveaxis(arr, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    R = np.stack(
        [
            np.stack([1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)], axis=-1),
            np.stack([2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)], axis=-1),
            np.stack([2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)], axis=-1),
        ],
        axis=-2,
    )
    return R


def quaternion_from_matrix(R: npt.ArrayLike) -> NDArray[np.float64]:
    """Unit (x, y, z, w) quaternion(s) with w >= 0 from rotation matrix/matrices (..., 3, 3).

    Shepperd's method (numerically stable for every rotation). The input is first
    projected onto SO(3) (nearest rotation), so slightly non-orthonormal matrices are fine.
    """
    M = orthonormalize_rotation(R)
    single = M.ndim == 2
    M = M.reshape(-1, 3, 3)
    q = np.empty((M.shape[0], 4))
    tr = np.trace(M, axis1=1, axis2=2)
    diag = np.stack([M[:, 0, 0], M[:, 1, 1], M[:, 2, 2], tr], axis=1)
    choice = np.argmax(diag, axis=1)
    for i, c in enumerate(choice):
        m = M[i]
        if c == 3:
            s = 2.0 * np.sqrt(1.0 + tr[i])
            q[i] = [
                (m[2, 1] - m[1, 2]) / s,
                (m[0, 2] - m[2, 0]) / s,
                (m[1, 0] - m[0, 1]) / s,
                0.25 * s,
            ]
        elif c == 0:
            s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
            q[i] = [
                0.25 * s,
                (m[0, 1] + m[1, 0]) / s,
                (m[0, 2] + m[2, 0]) / s,
                (m[2, 1] - m[1, 2]) / s,
            ]
        elif c == 1:
            s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
            q[i] = [
                (m[0, 1] + m[1, 0]) / s,
                0.25 * s,
                (m[1, 2] + m[2, 1]) / s,
                (m[0, 2] - m[2, 0]) / s,
            ]
        else:
            s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
            q[i] = [
                (m[0, 2] + m[2, 0]) / s,
                (m[1, 2] + m[2, 1]) / s,
                0.25 * s,
                (m[1, 0] - m[0, 1]) / s,
            ]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1.0
    return q[0] if single else q.reshape(np.shape(R)[:-2] + (4,))


def orthonormalize_rotation(R: npt.ArrayLike) -> NDArray[np.float64]:
    """Nearest proper rotation matrix (polar decomposition via SVD), (..., 3, 3)."""
    M = np.asarray(R, dtype=float)
    if M.shape[-2:] != (3, 3):
        raise InvalidInputError(f"Expected rotation matrix with shape (..., 3, 3), got {M.shape}")
    if not np.all(np.isfinite(M)):
        raise InvalidInputError("Expected a finite rotation matrix")
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.ones(M.shape[:-2] + (3,))
    D[..., 2] = d
    return (U * D[..., None, :]) @ Vt


def quaternion_from_rotvec(v: npt.ArrayLike) -> NDArray[np.float64]:
    """Unit (x, y, z, w) quaternion(s) from rotation vector(s) (..., 3) [rad]; safe at 0."""
    arr = np.asarray(v, dtype=float)
    theta = np.linalg.norm(arr, axis=-1, keepdims=True)
    half = 0.5 * theta
    # sin(theta/2)/theta with its Taylor series near 0 (no 0/0).
    small = theta < 1e-8
    k = np.where(small, 0.5 - theta**2 / 48.0, np.sin(half) / np.where(small, 1.0, theta))
    return np.concatenate([arr * k, np.cos(half)], axis=-1)


def rotvec_from_quaternion(q: npt.ArrayLike) -> NDArray[np.float64]:
    """Rotation vector(s) (..., 3) [rad], angle in [0, pi], from unit xyzw quaternion(s) (..., 4).

    The sign of q is irrelevant (q and -q give the same rotation vector). Safe at the
    identity (no 0/0).
    """
    arr = np.asarray(q, dtype=float)
    arr = np.where(arr[..., 3:4] < 0, -arr, arr)
    v = arr[..., :3]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    w = np.clip(arr[..., 3:4], -1.0, 1.0)
    angle = 2.0 * np.arctan2(s, w)
    small = s < 1e-8
    # angle / sin(angle/2) -> 2 + angle^2/12 near 0
    k = np.where(small, 2.0 + (2.0 * s) ** 2 / 12.0, angle / np.where(small, 1.0, s))
    return v * k


def slerp(
    q0: npt.ArrayLike, q1: npt.ArrayLike, s: npt.ArrayLike, *, frame: str = "body"
) -> NDArray[np.float64]:
    """Geodesic from q0 to q1 at fractions ``s`` (n,) in [0, 1].

    ``q0``, ``q1`` are unit xyzw quaternions, (4,) or (n, 4) pairwise. The short way round: q1's
    sign is flipped where ``q0 . q1 < 0``. Returns (n, 4), in q0's hemisphere (the rotation
    vector of the relative rotation is taken with ``w >= 0``); unchecked, not renormalised.

    ``frame`` picks the arithmetic of the same curve: ``"body"`` ``q0 * exp(s log(q0^-1 q1))``
    (the relative rotation's axis in q0's frame), ``"world"`` ``exp(s log(q1 q0^-1)) * q0``
    (its axis in the base frame). They agree to rounding; data generated with one form keeps its
    last bits only with that form.
    """
    a = np.asarray(q0, dtype=float)
    b = np.asarray(q1, dtype=float)
    frac = np.asarray(s, dtype=float)
    b = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0.0, -b, b)
    if frame == "body":
        rel = rotvec_from_quaternion(quat_multiply(quat_conjugate(a), b))
        step = quaternion_from_rotvec(frac[:, None] * rel)
        return quat_multiply(np.broadcast_to(a, step.shape[:-1] + (4,)), step)
    if frame == "world":
        rel = rotvec_from_quaternion(quat_multiply(b, quat_conjugate(a)))
        step = quaternion_from_rotvec(frac[:, None] * rel)
        return quat_multiply(step, np.broadcast_to(a, step.shape[:-1] + (4,)))
    raise InvalidInputError(f"Expected frame 'body' or 'world', got {frame!r}")

def make_sign_continuous(Q: npt.ArrayLike) -> NDArray[np.float64]:
    """Flip quaternion signs along a sequence (n, 4) so consecutive rows have q_i . q_{i+1} >= 0.

    The first row keeps its sign. Returns a new array (the input is not modified).
    """
    arr = check_quaternions(Q)
    out = arr.copy()
    for i in range(1, out.shape[0]):
        if np.dot(out[i - 1], out[i]) < 0.0:
            out[i] = -out[i]
    return out


def quaternion_distance(q1: npt.ArrayLike, q2: npt.ArrayLike) -> NDArray[np.float64] | float:
    """Rotation angle [rad] between unit quaternions (..., 4), in [0, pi], sign-invariant."""
    a = np.asarray(q1, dtype=float)
    b = np.asarray(q2, dtype=float)
    d = np.abs(np.sum(a * b, axis=-1))
    ang = 2.0 * np.arccos(np.clip(d, 0.0, 1.0))
    return float(ang) if np.ndim(ang) == 0 else ang


def transform_from_pose(pose: npt.ArrayLike) -> NDArray[np.float64]:
    """(4, 4) homogeneous transform from a pose (7,) = (x, y, z, qx, qy, qz, qw)."""
    p = check_pose(pose)
    T = np.eye(4)
    T[:3, :3] = matrix_from_quaternion(p[3:])
    T[:3, 3] = p[:3]
    return T


def pose_from_transform(T: npt.ArrayLike) -> NDArray[np.float64]:
    """Pose (7,) with quaternion w >= 0 from a (4, 4) homogeneous transform."""
    M = np.asarray(T, dtype=float)
    if M.shape != (4, 4):
        raise InvalidInputError(f"Expected transform with shape (4, 4), got {M.shape}")
    return np.concatenate([M[:3, 3], quaternion_from_matrix(M[:3, :3])])


def invert_transform(T: npt.ArrayLike) -> NDArray[np.float64]:
    """Inverse of a rigid (4, 4) transform (``a2b`` -> ``b2a``)."""
    M = np.asarray(T, dtype=float)
    R = M[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ M[:3, 3]
    return out

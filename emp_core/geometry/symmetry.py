"""Object symmetries: pick, among the poses that look the same, the one a policy expects.

A cube tipped onto another face, or a cylinder turned about its axis, is the same object
for a top-down grasp, but its measured frame has rotated by 90 deg (or by any angle). A
policy adapted to that frame would re-target the grasp to the rotated frame -- for a cube
tipped 90 deg, a side grasp the wrist may not reach -- although the same top-down grasp
still works. :func:`canonical_pose` replaces a measured object pose by the symmetric
equivalent whose orientation is nearest a reference (the object's pose in the
demonstration), so adaptation sees the smallest rotation that explains the measurement.

Groups (:data:`SYMMETRY_GROUPS`), all about the object's own frame origin (the frame must
sit at the object's centre of symmetry):

``"none"``
    no symmetry (the pose is returned unchanged).
``"z2"``, ``"z4"``
    rotations by multiples of 180 deg / 90 deg about the object's z axis (a box with a
    rectangular / square footprint, standing).
``"z"``
    any rotation about the object's z axis (a cylinder or a bowl, standing).
``"cube"``
    the 24 proper rotations of a cube (any face up, any quarter turn).

Poses are (7,) = (x, y, z, qx, qy, qz, qw): position [m] and unit quaternion, scalar last.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError

from .rotations import check_pose, quat_multiply, quaternion_distance, quaternion_from_matrix

__all__ = [
    "SYMMETRY_GROUPS",
    "symmetry_rotations",
    "canonical_pose",
    "canonical_poses",
    "parse_symmetries",
]

SYMMETRY_GROUPS = ("none", "z2", "z4", "z", "cube")


def _about_z(n: int) -> NDArray[np.float64]:
    half = np.pi * np.arange(n) / n  # half angles of the rotations by 2 pi k / n
    return np.column_stack([np.zeros(n), np.zeros(n), np.sin(half), np.cos(half)])


def _cube_rotations() -> NDArray[np.float64]:
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            R = np.zeros((3, 3))
            R[range(3), perm] = signs
            if np.linalg.det(R) > 0.0:
                out.append(quaternion_from_matrix(R))
    return np.array(out)


_FINITE_GROUPS = {
    "none": _about_z(1),
    "z2": _about_z(2),
    "z4": _about_z(4),
    "cube": _cube_rotations(),
}
for _q in _FINITE_GROUPS.values():
    _q.setflags(write=False)


def _check_group(group: str) -> str:
    g = str(group)
    if g not in SYMMETRY_GROUPS:
        raise InvalidInputError(
            f"Unknown symmetry group {group!r}; expected one of {', '.join(SYMMETRY_GROUPS)}"
        )
    return g


def symmetry_rotations(group: str) -> NDArray[np.float64]:
    """The rotations (M, 4) (x, y, z, w), in the object frame, of a finite symmetry group.

    ``"none"``: the identity only; ``"z2"``: 2; ``"z4"``: 4; ``"cube"``: 24. The continuous
    group ``"z"`` has no finite list (:func:`canonical_pose` solves it in closed form).
    """
    g = _check_group(group)
    if g == "z":
        raise InvalidInputError("The symmetry group 'z' is continuous: it has no finite list")
    return _FINITE_GROUPS[g]


def _canonical_quaternion(q: NDArray[np.float64], q_ref: NDArray[np.float64], group: str):
    # d = q_ref^-1 q: the measured orientation in the reference frame
    d = quat_multiply(q_ref * np.array([-1.0, -1.0, -1.0, 1.0]), q)
    if group == "z":
        # q Rz(t) is nearest q_ref when |w of d Rz(t)| = |d_w cos(t/2) - d_z sin(t/2)| is largest
        half = np.arctan2(-d[2], d[3])
        g = np.array([0.0, 0.0, np.sin(half), np.cos(half)])
    else:
        G = _FINITE_GROUPS[group]
        # w of d * g_i for every group element at once
        w = d[3] * G[:, 3] - d[0] * G[:, 0] - d[1] * G[:, 1] - d[2] * G[:, 2]
        g = G[int(np.argmax(np.abs(w)))]
    out = quat_multiply(q, g)
    out /= np.linalg.norm(out)
    return out if np.dot(out, q_ref) >= 0.0 else -out


def canonical_pose(
    pose: npt.ArrayLike,
    reference: npt.ArrayLike,
    group: str,
    *,
    previous: npt.ArrayLike | None = None,
    hysteresis: float = 0.0,
) -> NDArray[np.float64]:
    """The symmetric equivalent of ``pose`` whose orientation is nearest ``reference``'s.

    Parameters
    ----------
    pose : array-like, shape (7,)
        Measured ``object2base`` pose (position [m], unit quaternion x, y, z, w).
    reference : array-like, shape (7,)
        The pose the policy expects the object near (e.g. its pose in the demonstration);
        only its orientation is used.
    group : str
        One of :data:`SYMMETRY_GROUPS`.
    previous : array-like, shape (7,), optional
        The previous result for this object (a pose stream). The equivalent nearest it is
        kept while it is at most ``hysteresis`` [rad] farther from the reference than the
        nearest one: an object measured about half-way between two equivalents (a cube
        turned ~45 deg) does not flip between them from one measurement to the next.
    hysteresis : float
        [rad], >= 0 (default 0: always the nearest to the reference).

    Returns
    -------
    NDArray, shape (7,)
        Same position; orientation ``q g`` with ``g`` the group rotation (object frame)
        minimising the angle to the reference orientation (or, within the hysteresis, to
        ``previous``), sign-aligned with the reference. A new array (the inputs are not
        modified).
    """
    g = _check_group(group)
    p = check_pose(pose, name="object pose")
    ref = check_pose(reference, name="reference pose")[3:]
    h = float(hysteresis)
    if not (np.isfinite(h) and h >= 0.0):
        raise InvalidInputError(f"Expected hysteresis >= 0 [rad], got {hysteresis}")
    if g == "none":
        return p
    best = _canonical_quaternion(p[3:], ref, g)
    if previous is not None and h > 0.0:
        prev = check_pose(previous, name="previous pose")[3:]
        near_prev = _canonical_quaternion(p[3:], prev, g)
        if quaternion_distance(near_prev, ref) <= quaternion_distance(best, ref) + h:
            best = near_prev if np.dot(near_prev, ref) >= 0.0 else -near_prev
    p[3:] = best
    return p


def canonical_poses(
    poses: Mapping[str, npt.ArrayLike],
    references: Mapping[str, npt.ArrayLike],
    symmetries: Mapping[str, str],
) -> dict[str, NDArray[np.float64]]:
    """:func:`canonical_pose` for every object of ``poses`` that has a symmetry and a reference.

    Objects without an entry in ``symmetries`` (or ``"none"``), or without a reference,
    are copied unchanged. Returns a new dict name -> (7,).
    """
    out: dict[str, NDArray[np.float64]] = {}
    for name, pose in poses.items():
        group = symmetries.get(name, "none")
        if group != "none" and name in references:
            out[name] = canonical_pose(pose, references[name], group)
        else:
            out[name] = np.array(pose, dtype=float)
    return out


def parse_symmetries(spec: str | Mapping[str, str] | None) -> dict[str, str]:
    """``"cube_a:cube, cube_b:cube"`` (or a mapping) -> {"cube_a": "cube", "cube_b": "cube"}.

    Empty / ``None`` -> ``{}``. Unknown groups and malformed entries raise
    :class:`~emp_core.exceptions.InvalidInputError`.
    """
    if spec is None:
        return {}
    if isinstance(spec, Mapping):
        items = [(str(k), str(v)) for k, v in spec.items()]
    else:
        items = []
        for entry in str(spec).split(","):
            entry = entry.strip()
            if not entry:
                continue
            name, sep, group = entry.partition(":")
            if not sep or not name.strip() or not group.strip():
                raise InvalidInputError(
                    f"Malformed symmetry entry {entry!r}: expected 'object:group'"
                )
            items.append((name.strip(), group.strip()))
    out: dict[str, str] = {}
    for name, group in items:
        out[name] = _check_group(group)
    return out

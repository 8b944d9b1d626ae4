"""Robust statistics of pose tracks: mean pose, secant speeds, outliers, moving and still runs.

The building blocks of the extraction's cleaning and phase detection; poses (n, 7) =
(x, y, z, qx, qy, qz, qw) [m], scalar-last unit quaternions; times (n,) [s], increasing.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import quaternion_distance

__all__ = ["boolean_runs", "debounce", "drop_outliers", "mean_pose", "quaternion_mean", "secant_speeds"]


def mean_pose(
    poses: npt.ArrayLike, *, reject_m: float = 0.01, reject_rad: float = 0.05
) -> NDArray[np.float64]:
    """Robust mean (7,) of poses (n, 7): samples farther than ``reject_m`` [m] / ``reject_rad``
    [rad] from the median are left out, then positions are averaged and the quaternion is the
    principal eigenvector of ``sum q q^T`` (sign-invariant), returned with ``w >= 0``."""
    P = np.atleast_2d(np.asarray(poses, dtype=float))
    if P.ndim != 2 or P.shape[1] != 7 or P.shape[0] < 1:
        raise InvalidInputError(f"Expected poses with shape (n, 7), n >= 1, got {P.shape}")
    med = np.median(P[:, :3], axis=0)
    q0 = quaternion_mean(P[:, 3:])
    keep = (np.linalg.norm(P[:, :3] - med, axis=1) <= reject_m) & (
        np.asarray(quaternion_distance(P[:, 3:], q0)) <= reject_rad
    )
    if not np.any(keep):
        keep[:] = True
    q = quaternion_mean(P[keep, 3:])
    if q[3] < 0.0:
        q = -q
    return np.concatenate([P[keep, :3].mean(axis=0), q])


def quaternion_mean(Q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Sign-invariant mean (4,) of unit quaternions (n, 4): the principal eigenvector of
    ``sum q q^T``, unit norm, sign as the eigensolver returns it (unchecked)."""
    M = Q.T @ Q
    w, v = np.linalg.eigh(M)
    q = v[:, -1]
    return q / np.linalg.norm(q)


def secant_speeds(
    t: NDArray[np.float64], poses: NDArray[np.float64], half: float
) -> tuple[NDArray, NDArray]:
    """Secant linear [m/s] and angular [rad/s] speeds over [t - half, t + half] (clipped)."""
    lo = np.searchsorted(t, t - half, side="left")
    hi = np.searchsorted(t, t + half, side="right") - 1
    lo = np.minimum(lo, np.arange(t.size))
    hi = np.maximum(hi, np.arange(t.size))
    span = t[hi] - t[lo]
    ok = span > 1e-9
    v = np.zeros(t.size)
    w = np.zeros(t.size)
    d = np.linalg.norm(poses[hi, :3] - poses[lo, :3], axis=1)
    a = np.asarray(quaternion_distance(poses[hi, 3:], poses[lo, 3:]))
    v[ok] = d[ok] / span[ok]
    w[ok] = a[ok] / span[ok]
    return v, w


def drop_outliers(
    t: NDArray, P: NDArray, max_m: float, max_rad: float
) -> tuple[NDArray, NDArray, int]:
    """Drop samples farther than ``max_m`` [m] or ``max_rad`` [rad] from the median of their
    +-2 neighbours; returns the kept stamps (m,), poses (m, 7) and the number dropped (tracks
    shorter than 5 samples are returned as they are)."""
    n = t.size
    if n < 5:
        return t, P, 0
    bad = np.zeros(n, dtype=bool)
    for i in range(n):
        j = [k for k in range(max(0, i - 2), min(n, i + 3)) if k != i]
        med = np.median(P[j, :3], axis=0)
        qm = quaternion_mean(P[j, 3:])
        if np.linalg.norm(P[i, :3] - med) > max_m or quaternion_distance(P[i, 3:], qm) > max_rad:
            bad[i] = True
    return t[~bad], P[~bad], int(bad.sum())


def boolean_runs(mask: NDArray[np.bool_]) -> list[tuple[int, int, bool]]:
    """Maximal runs of equal values: (first index, last index, value)."""
    edges = np.flatnonzero(mask[1:] != mask[:-1]) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges - 1, [mask.size - 1]])
    return [(int(a), int(b), bool(mask[a])) for a, b in zip(starts, ends, strict=True)]


def debounce(mask: NDArray[np.bool_], t: NDArray[np.float64], min_s: float) -> NDArray[np.bool_]:
    """Drop moving runs shorter than ``min_s`` [s] (noise blips), then fill shorter pauses
    between the remaining ones (slow-downs at via-points).

    A run lasts from its first to its last sample; a pause from the last moving sample before
    it to the first one after it.
    """
    out = mask.copy()
    n = out.size
    for a, b, moving in boolean_runs(out):
        if moving and t[b] - t[a] < min_s:
            out[a : b + 1] = False
    for a, b, moving in boolean_runs(out):
        if not moving and a > 0 and b < n - 1 and t[b + 1] - t[a - 1] < min_s:
            out[a : b + 1] = True
    return out

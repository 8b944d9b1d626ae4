"""Demonstration to task: clean a camera-tracked demonstration, find its keyposes, fit the policy.

Input: a :class:`DemoRecording` -- the demonstration gripper's tag-body poses as the tracker
published them (``fr3_link0``), the gripper's opening (width or open/closed) and every
tracked object's poses, each with its own time stamps (a rosbag2 bag is read into one by
:func:`emp_ros.extract.read_demo_bag`). The pipeline of :func:`extract_demonstration`:

1. **TCP track.** ``tcp2base = gripper2base * tcp2gripper`` for every gripper sample
   (``tcp2gripper``: the TCP in the gripper's tag-body frame, default
   :data:`DEFAULT_TCP2GRIPPER`); samples sorted, repeated stamps dropped, quaternions made
   sign-continuous, and outliers -- samples farther than ``outlier_m`` / ``outlier_rad``
   from the median of their +-2 neighbours -- removed (counted).
2. **Motion and still phases.** Speed = secant over +-``speed_window_s``; the demonstration
   moves where the speed exceeds ``still_speed`` [m/s] or the angular speed exceeds
   ``still_angular_speed`` [rad/s] (ignoring blips and pauses shorter than ``min_move_s``).
   It *ends* when the gripper starts opening for the first time after the motion started
   (the release), or at the end of the recording (always with ``end_at_release=False``:
   a multi-step demonstration, every gripper event kept for the segmentation). The
   **start pose** is the robust mean of the still samples before the motion (at most
   ``window_s`` of them), the **end pose** that of the still samples between the end of the
   motion and the end (at most ``window_s``); averaging a still phase beats one frame's
   tracking noise by ~sqrt(n).
3. **Cleaned demonstration.** The still windows replaced by their means, and so is every
   pause inside the motion (a still phase of at least ``min_pause_s``: the hand held at a
   grasp, a release, a via-point), the motion samples in between, then
   :func:`emp_core.data.preprocess.preprocess` (trim, resample to ``dt``, smooth, sign-continuous
   quaternions, attractor at ``w >= 0``); the gripper state (True = closed) at every
   resampled sample, read from the gripper-state track itself (denser than the camera-rate
   poses: events keep their time). The demonstration's last
   sample is the end pose.
4. **Relevant objects.** An object that moved during the demonstration (its position
   spread exceeds ``moved_m`` or its rotation spread ``moved_rad``) was manipulated (carried)
   and cannot anchor the end. The **end object** is the static tracked object whose frame
   origin is nearest the end pose (robust mean of all its samples). The **start object** is
   the object (its pose just before the motion) nearest the start pose if it lies within
   ``start_radius`` [m] and nearer than the robot base (the origin of ``fr3_link0``);
   otherwise the motion starts wherever the robot is (``"robot"``).
5. **Keyposes.** ``end keypose = inv(end object2base) * end pose`` (the final TCP pose in
   the end object's frame), likewise the start keypose.

:func:`fit_task` then learns the certified policy (:func:`emp_ros.learn.learn_task`: the
task's end keypose is the policy's attractor in the end object's frame), and
:func:`write_outputs` writes the task file (:func:`emp_core.tasks.taskfile.save_task_file`, format
``emp-task-file`` version 1), an extraction report (YAML, format ``emp-extraction`` version
1, documented in :func:`write_outputs`) and a PNG summary (:func:`plot_extraction`).

Poses are (7,) = (x, y, z, qx, qy, qz, qw) [m], scalar-last unit quaternions, in the base
frame ``fr3_link0`` unless said otherwise; times [s] (the recording's stamps). Errors:
:class:`ExtractionError` (a :class:`~emp_core.exceptions.DemonstrationError`, so a
``ValueError``) with a one-line message saying what is missing or wrong.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.data.demonstration import MIN_SAMPLES, Demonstration
from emp_core.data.preprocess import preprocess
from emp_core.exceptions import DemonstrationError, InvalidInputError
from emp_core.geometry.rotations import (
    check_pose,
    make_sign_continuous,
    quat_conjugate,
    quat_multiply,
    quaternion_distance,
    rotvec_from_quaternion,
)
from emp_core.tasks.task import relative_pose

__all__ = [
    "DEFAULT_TCP2GRIPPER",
    "EXTRACTION_FORMAT_VERSION",
    "ExtractionError",
    "PoseTrack",
    "GripperTrack",
    "DemoRecording",
    "ExtractionSettings",
    "ObjectSummary",
    "Extraction",
    "mean_pose",
    "extract_demonstration",
    "fit_task",
    "policy_check",
    "extraction_report",
    "plot_extraction",
    "write_outputs",
]

#: TCP frame of the bundled demonstration gripper in its tag-cube (body) frame, (7,) =
#: (x, y, z, qx, qy, qz, qw): the TCP lies 0.11 m along the cube's -z, its approach axis z
#: pointing away from the cube's +z face; the cube is mounted turned by 45 deg about that axis
#: (so a camera facing the gripper's side sees two side tags and the top one).
DEFAULT_TCP2GRIPPER = (0.0, 0.0, -0.11, 0.9238795325112867, 0.3826834323650898, 0.0, 0.0)

EXTRACTION_FORMAT_VERSION = 1
_ROBOT = "robot"


class ExtractionError(DemonstrationError):
    """A recording cannot be turned into a task (missing topics, too short, no motion, ...)."""


def _readonly(a: npt.ArrayLike, dtype=float) -> NDArray:
    arr = np.array(a, dtype=dtype, copy=True)
    arr.setflags(write=False)
    return arr


# ============================================================================ recordings


@dataclass(frozen=True)
class PoseTrack:
    """Time-stamped poses of one body.

    Attributes
    ----------
    t : (N,) stamps [s], non-decreasing.
    poses : (N, 7) body frame in the base frame.
    """

    t: NDArray[np.float64]
    poses: NDArray[np.float64]

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        p = np.asarray(self.poses, dtype=float)
        if t.ndim != 1:
            raise InvalidInputError(f"Expected stamps with shape (N,), got {t.shape}")
        if p.shape != (t.size, 7):
            raise InvalidInputError(f"Expected poses with shape ({t.size}, 7), got {p.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
            raise InvalidInputError("PoseTrack: stamps and poses must be finite")
        if t.size and np.any(np.diff(t) < 0.0):
            raise InvalidInputError("PoseTrack: stamps must be non-decreasing (sort them first)")
        n = np.linalg.norm(p[:, 3:], axis=1)
        if np.any(np.abs(n - 1.0) > 1e-3):
            raise InvalidInputError("PoseTrack: quaternions must have unit norm (within 1e-3)")
        p = p.copy()
        p[:, 3:] /= n[:, None]
        object.__setattr__(self, "t", _readonly(t))
        object.__setattr__(self, "poses", _readonly(p))

    @property
    def n(self) -> int:
        return int(self.t.size)


@dataclass(frozen=True)
class GripperTrack:
    """Time-stamped gripper state.

    Attributes
    ----------
    t : (M,) stamps [s], non-decreasing.
    closed : (M,) bool, True = closed.
    width : (M,) opening [m], or None when only open/closed is known.
    """

    t: NDArray[np.float64]
    closed: NDArray[np.bool_]
    width: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        c = np.asarray(self.closed).astype(bool)
        if t.ndim != 1 or c.shape != t.shape:
            raise InvalidInputError(
                f"Expected t and closed with equal shapes (M,), got {t.shape}, {c.shape}"
            )
        if not np.all(np.isfinite(t)) or (t.size and np.any(np.diff(t) < 0.0)):
            raise InvalidInputError("GripperTrack: stamps must be finite and non-decreasing")
        object.__setattr__(self, "t", _readonly(t))
        object.__setattr__(self, "closed", _readonly(c, bool))
        if self.width is not None:
            w = np.asarray(self.width, dtype=float)
            if w.shape != t.shape or not np.all(np.isfinite(w)):
                raise InvalidInputError(
                    f"Expected finite widths with shape {t.shape}, got {w.shape}"
                )
            object.__setattr__(self, "width", _readonly(w))

    @classmethod
    def from_widths(
        cls, t: npt.ArrayLike, width: npt.ArrayLike, closed_below: float
    ) -> GripperTrack:
        """A track from widths [m]: closed where ``width < closed_below`` [m]."""
        w = np.asarray(width, dtype=float)
        return cls(t=t, closed=w < float(closed_below), width=w)

    def closed_at(self, t: npt.ArrayLike) -> NDArray[np.bool_]:
        """State at times ``t`` (the last sample at or before each; the first one before it)."""
        idx = np.searchsorted(self.t, np.asarray(t, dtype=float), side="right") - 1
        return self.closed[np.clip(idx, 0, self.t.size - 1)]

    def opening_start(self, k: int) -> float:
        """When the opening that crosses to "open" at sample ``k`` began [s].

        With a width signal: the last sample before ``k`` from which the width rose
        monotonically (the gripper started opening before it crossed the threshold).
        """
        if self.width is None:
            return float(self.t[k])
        j = k
        while j > 0 and self.width[j - 1] < self.width[j] - 1e-6:
            j -= 1
        return float(self.t[j])

    def width_at(self, t: float) -> float | None:
        if self.width is None:
            return None
        i = int(np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.t.size - 1))
        return float(self.width[i])


@dataclass(frozen=True)
class DemoRecording:
    """One recorded demonstration (see the module docstring).

    Attributes
    ----------
    gripper : PoseTrack
        The demonstration gripper's tag-body frame in the base frame.
    objects : mapping name -> PoseTrack
        Tracked objects (their frames in the base frame).
    gripper_state : GripperTrack or None
    base_frame : str
    source : str
        Where it came from (bag path), for reports.
    """

    gripper: PoseTrack
    objects: Mapping[str, PoseTrack] = field(default_factory=dict)
    gripper_state: GripperTrack | None = None
    base_frame: str = "fr3_link0"
    source: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.gripper, PoseTrack):
            raise InvalidInputError("DemoRecording.gripper must be a PoseTrack")
        if self.gripper_state is not None and not isinstance(self.gripper_state, GripperTrack):
            raise InvalidInputError("DemoRecording.gripper_state must be a GripperTrack or None")
        objs = dict(self.objects)
        for k, v in objs.items():
            if not isinstance(v, PoseTrack):
                raise InvalidInputError(f"DemoRecording.objects[{k!r}] must be a PoseTrack")
        object.__setattr__(self, "objects", objs)


# ============================================================================ settings


@dataclass(frozen=True)
class ExtractionSettings:
    """Parameters of :func:`extract_demonstration` (documented defaults).

    Attributes
    ----------
    tcp2gripper : (7,)
        TCP frame in the gripper's tag-body frame (default :data:`DEFAULT_TCP2GRIPPER`).
    dt : float
        Sample period of the cleaned demonstration [s] (0.01).
    smooth_window_s : float
        Savitzky-Golay window of the preprocessing [s] (0.2).
    speed_window_s : float
        Half-width of the secant speed estimate [s] (0.25: several samples at tracker rates of
        ~10 Hz, so that 1-2 mm / 0.5 deg of tracking noise stays well below the thresholds).
    still_speed, still_angular_speed : float
        Below both the hand is still [m/s] (0.03), [rad/s] (0.2); a human hand moves at
        0.2-1 m/s, a held one at < 0.01 m/s.
    window_s : float
        Longest still phase averaged into the start / end pose [s] (0.8).
    min_pause_s : float
        A still phase inside the motion (a pause: the hand held at a grasp, a release, a
        via-point) lasting at least this long is replaced by the robust mean of its samples
        [s] (0.3), as the start and end phases are: its tracking noise would otherwise be
        a jitter of a few mm/s around the sub-goal that UVD cuts at (spurious sub-goals)
        and the policy learns as its final approach.
    outlier_m, outlier_rad : float
        A sample this far from the median of its +-2 neighbours is dropped [m] (0.02),
        [rad] (0.2).
    max_gap_s : float
        Longest tolerated gap between gripper samples during the motion [s] (1.0).
    min_duration_s : float
        Shortest usable motion [s] (0.5).
    min_move_s : float
        Moving blips and pauses shorter than this are ignored when finding the motion [s]
        (0.25: tracker noise on a still hand, a slow-down at a via-point).
    min_path_m : float
        Shortest usable path of the TCP [m] (0.03).
    moved_m, moved_rad : float
        An object whose position / rotation spread exceeds these moved during the
        demonstration [m] (0.02), [rad] (0.1).
    start_radius : float
        The start object must lie within this of the start pose [m] (0.15), and nearer
        than the robot base, else the motion starts at the robot (``"robot"``).
    object_window_s : float
        An object's pose at an instant: robust mean of its samples within +- this [s] (0.5).
    end_object, start_object : str or None
        Override the automatic choice (``start_object="robot"``: robot start).
    closed_below : float
        Width below which a width signal counts as closed [m] (0.06; used by readers).
    end_at_release : bool
        True (default, single-step tasks): the demonstration ends when the gripper starts
        opening for the first time after the motion started. False (multi-step tasks, cut
        afterwards by :func:`emp_core.data.segmentation.segment_demonstration`): it runs to the
        end of the recording and keeps every gripper event; the end pose is the still phase
        at the end of the recording.
    """

    tcp2gripper: NDArray[np.float64] = field(default_factory=lambda: np.array(DEFAULT_TCP2GRIPPER))
    dt: float = 0.01
    smooth_window_s: float = 0.2
    speed_window_s: float = 0.25
    still_speed: float = 0.03
    still_angular_speed: float = 0.2
    window_s: float = 0.8
    min_pause_s: float = 0.3
    outlier_m: float = 0.02
    outlier_rad: float = 0.2
    max_gap_s: float = 1.0
    min_duration_s: float = 0.5
    min_move_s: float = 0.25
    min_path_m: float = 0.03
    moved_m: float = 0.02
    moved_rad: float = 0.1
    start_radius: float = 0.15
    object_window_s: float = 0.5
    end_object: str | None = None
    start_object: str | None = None
    closed_below: float = 0.06
    end_at_release: bool = True

    def __post_init__(self) -> None:
        p = check_pose(self.tcp2gripper, name="tcp2gripper")
        p.setflags(write=False)
        object.__setattr__(self, "tcp2gripper", p)
        for name in (
            "dt",
            "smooth_window_s",
            "speed_window_s",
            "still_speed",
            "still_angular_speed",
            "window_s",
            "min_pause_s",
            "outlier_m",
            "outlier_rad",
            "max_gap_s",
            "min_duration_s",
            "min_move_s",
            "min_path_m",
            "moved_m",
            "moved_rad",
            "start_radius",
            "object_window_s",
            "closed_below",
        ):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or not math.isfinite(v)
                or v <= 0
            ):
                raise InvalidInputError(
                    f"ExtractionSettings.{name}: expected a positive number, got {v!r}"
                )
            object.__setattr__(self, name, float(v))
        for name in ("end_object", "start_object"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, str) or not v):
                raise InvalidInputError(
                    f"ExtractionSettings.{name}: expected an object name or None, got {v!r}"
                )
        if not isinstance(self.end_at_release, bool | np.bool_):
            raise InvalidInputError(
                f"ExtractionSettings.end_at_release: expected a bool, got {self.end_at_release!r}"
            )
        object.__setattr__(self, "end_at_release", bool(self.end_at_release))
        if self.end_object == _ROBOT:
            raise InvalidInputError(
                "ExtractionSettings.end_object: the end needs an object, not 'robot'"
            )

    def to_dict(self) -> dict[str, Any]:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["tcp2gripper"] = self.tcp2gripper.tolist()
        return out


# ============================================================================ helpers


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
    q0 = _quat_mean(P[:, 3:])
    keep = (np.linalg.norm(P[:, :3] - med, axis=1) <= reject_m) & (
        np.asarray(quaternion_distance(P[:, 3:], q0)) <= reject_rad
    )
    if not np.any(keep):
        keep[:] = True
    q = _quat_mean(P[keep, 3:])
    if q[3] < 0.0:
        q = -q
    return np.concatenate([P[keep, :3].mean(axis=0), q])


def _quat_mean(Q: NDArray[np.float64]) -> NDArray[np.float64]:
    M = Q.T @ Q
    w, v = np.linalg.eigh(M)
    q = v[:, -1]
    return q / np.linalg.norm(q)


def _compose_batch(a2b: NDArray[np.float64], c2a: NDArray[np.float64]) -> NDArray[np.float64]:
    """``c2b = a2b * c2a`` for poses a2b (n, 7) and one c2a (7,)."""
    from emp_core.geometry.rotations import matrix_from_quaternion

    out = np.empty_like(a2b)
    for i, p in enumerate(a2b):
        out[i, :3] = p[:3] + matrix_from_quaternion(p[3:]) @ c2a[:3]
    q = quat_multiply(a2b[:, 3:], np.broadcast_to(c2a[3:], (a2b.shape[0], 4)))
    out[:, 3:] = q / np.linalg.norm(q, axis=1, keepdims=True)
    return out


def _speeds(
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


def _drop_outliers(
    t: NDArray, P: NDArray, max_m: float, max_rad: float
) -> tuple[NDArray, NDArray, int]:
    n = t.size
    if n < 5:
        return t, P, 0
    bad = np.zeros(n, dtype=bool)
    for i in range(n):
        j = [k for k in range(max(0, i - 2), min(n, i + 3)) if k != i]
        med = np.median(P[j, :3], axis=0)
        qm = _quat_mean(P[j, 3:])
        if np.linalg.norm(P[i, :3] - med) > max_m or quaternion_distance(P[i, 3:], qm) > max_rad:
            bad[i] = True
    return t[~bad], P[~bad], int(bad.sum())


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int, bool]]:
    """Maximal runs of equal values: (first index, last index, value)."""
    edges = np.flatnonzero(mask[1:] != mask[:-1]) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges - 1, [mask.size - 1]])
    return [(int(a), int(b), bool(mask[a])) for a, b in zip(starts, ends, strict=True)]


def _debounce(mask: NDArray[np.bool_], t: NDArray[np.float64], min_s: float) -> NDArray[np.bool_]:
    """Drop moving runs shorter than ``min_s`` [s] (noise blips), then fill shorter pauses
    between the remaining ones (slow-downs at via-points).

    A run lasts from its first to its last sample; a pause from the last moving sample before
    it to the first one after it.
    """
    out = mask.copy()
    n = out.size
    for a, b, moving in _runs(out):
        if moving and t[b] - t[a] < min_s:
            out[a : b + 1] = False
    for a, b, moving in _runs(out):
        if not moving and a > 0 and b < n - 1 and t[b + 1] - t[a - 1] < min_s:
            out[a : b + 1] = True
    return out


def _object_spread(track: PoseTrack) -> tuple[float, float]:
    """(largest distance of a sample from the median position [m], of a rotation from the
    mean rotation [rad])."""
    if track.n == 0:
        return 0.0, 0.0
    med = np.median(track.poses[:, :3], axis=0)
    q = _quat_mean(track.poses[:, 3:])
    return (
        float(np.max(np.linalg.norm(track.poses[:, :3] - med, axis=1))),
        float(np.max(quaternion_distance(track.poses[:, 3:], q))),
    )


def _pose_near(track: PoseTrack, t0: float, t1: float) -> NDArray[np.float64] | None:
    sel = (track.t >= t0) & (track.t <= t1)
    if not np.any(sel):
        return None
    return mean_pose(track.poses[sel])


# ============================================================================ results


@dataclass(frozen=True)
class ObjectSummary:
    """What the extraction found about one tracked object.

    Attributes
    ----------
    name : str
    n_samples : int
    moved : bool
        Its position / rotation spread exceeded the ``moved_*`` thresholds.
    spread_m, spread_rad : float
    pose_start : (7,) or None
        Pose just before the motion (robust mean), None if not seen then.
    pose_end : (7,) or None
        Static objects: robust mean of all samples; moved ones: the mean near the end.
    distance_start, distance_end : float
        Distance [m] of its frame origin from the start / end pose (inf if unknown).
    """

    name: str
    n_samples: int
    moved: bool
    spread_m: float
    spread_rad: float
    pose_start: NDArray[np.float64] | None
    pose_end: NDArray[np.float64] | None
    distance_start: float
    distance_end: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "n_samples": self.n_samples,
            "moved": self.moved,
            "spread_m": self.spread_m,
            "spread_rad": self.spread_rad,
            "pose_start": None if self.pose_start is None else self.pose_start.tolist(),
            "pose_end": None if self.pose_end is None else self.pose_end.tolist(),
            "distance_start_m": _finite_or_none(self.distance_start),
            "distance_end_m": _finite_or_none(self.distance_end),
        }


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@dataclass(frozen=True, eq=False)
class Extraction:
    """Result of :func:`extract_demonstration`.

    Attributes
    ----------
    demo : Demonstration
        The cleaned TCP demonstration (base frame), ending at ``end_pose``.
    tcp_t, tcp_poses : (N,), (N, 7)
        The TCP track after cleaning (before resampling), for plots and checks.
    start_pose, end_pose : (7,)
        Robust means of the still start / end phases (TCP, base frame).
    t_motion : (2,)
        Start and end of the motion [s]; ``t_end``: when the demonstration ends [s].
    end_reason : str
        ``"gripper opened"`` or ``"end of recording"``.
    end_object : str
    end_object_pose : (7,)
    end_keypose : (7,)
        The end pose in the end object's frame.
    start_object : str
        An object name or ``"robot"``.
    start_object_pose, start_keypose : (7,) or None
    objects : mapping name -> ObjectSummary
    gripper_after : float or None
        Width [m] the gripper opened to at the end (None without a width signal / release).
    n_window_start, n_window_end : int
        Samples averaged into the start / end pose.
    outliers : int
        Gripper samples dropped as outliers.
    max_gap_s : float
        Largest gap between gripper samples during the motion [s].
    pauses : tuple of (float, float)
        Still phases inside the motion replaced by their mean pose (first and last sample
        time [s]; ``ExtractionSettings.min_pause_s``).
    timings_s : dict
        Wall time per stage [s].
    warnings : tuple of str
    """

    demo: Demonstration
    tcp_t: NDArray[np.float64]
    tcp_poses: NDArray[np.float64]
    start_pose: NDArray[np.float64]
    end_pose: NDArray[np.float64]
    t_motion: tuple[float, float]
    t_end: float
    end_reason: str
    end_object: str
    end_object_pose: NDArray[np.float64]
    end_keypose: NDArray[np.float64]
    start_object: str
    start_object_pose: NDArray[np.float64] | None
    start_keypose: NDArray[np.float64] | None
    objects: Mapping[str, ObjectSummary]
    gripper_after: float | None
    n_window_start: int
    n_window_end: int
    outliers: int
    max_gap_s: float
    settings: ExtractionSettings
    recording: DemoRecording
    timings_s: dict[str, float] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    pauses: tuple[tuple[float, float], ...] = ()

    @property
    def object_poses(self) -> dict[str, NDArray[np.float64]]:
        """Nominal ``object2base`` poses of the task's objects (end, and start if an object)."""
        out = {self.end_object: np.array(self.end_object_pose)}
        if self.start_object != _ROBOT and self.start_object_pose is not None:
            out.setdefault(self.start_object, np.array(self.start_object_pose))
        return out


# ============================================================================ extraction


def extract_demonstration(
    recording: DemoRecording, settings: ExtractionSettings | None = None
) -> Extraction:
    """Clean a recorded demonstration and find its relevant objects and keyposes.

    Parameters
    ----------
    recording : DemoRecording
    settings : ExtractionSettings, optional

    Returns
    -------
    Extraction

    Raises
    ------
    ExtractionError
        Too few gripper samples, no motion, a too short or too jumpy (gaps) motion, no
        tracked object to anchor the end, an unknown object override.
    """
    if not isinstance(recording, DemoRecording):
        raise InvalidInputError(f"Expected a DemoRecording, got {type(recording).__name__}")
    s = settings or ExtractionSettings()
    if not isinstance(s, ExtractionSettings):
        raise InvalidInputError(f"Expected ExtractionSettings, got {type(s).__name__}")
    timings: dict[str, float] = {}
    warnings: list[str] = []
    clock = time.perf_counter
    t0 = clock()
    g = recording.gripper
    if g.n < MIN_SAMPLES:
        raise ExtractionError(
            f"only {g.n} gripper poses recorded (need >= {MIN_SAMPLES}): was the demonstration "
            "gripper tracked (in view, tags visible)?"
        )
    # ---- 1. TCP track
    t = g.t.copy()
    keep = np.concatenate([[True], np.diff(t) > 1e-9])
    t, P = t[keep], _compose_batch(g.poses[keep], s.tcp2gripper)
    P[:, 3:] = make_sign_continuous(P[:, 3:])
    t, P, n_out = _drop_outliers(t, P, s.outlier_m, s.outlier_rad)
    if n_out:
        warnings.append(f"{n_out} gripper poses dropped as outliers")
    if t.size < MIN_SAMPLES:
        raise ExtractionError(
            f"only {t.size} usable gripper poses after cleaning (need >= {MIN_SAMPLES})"
        )
    timings["clean"] = clock() - t0

    # ---- 2. motion and still phases
    t1 = clock()
    v, w = _speeds(t, P, s.speed_window_s)
    raw_moving = (v > s.still_speed) | (w > s.still_angular_speed)
    if not np.any(raw_moving):
        raise ExtractionError(
            f"the demonstration gripper never moves (peak speed {v.max():.3f} m/s, "
            f"{w.max():.3f} rad/s; still below {s.still_speed} m/s and "
            f"{s.still_angular_speed} rad/s)"
        )
    moving = _debounce(raw_moving, t, s.min_move_s)
    if not np.any(moving):
        raise ExtractionError(
            f"demonstration too short: the gripper moves only in blips shorter than "
            f"{s.min_move_s:g} s (peak speed {v.max():.3f} m/s)"
        )
    i_m0 = int(np.argmax(moving))
    t_end, end_reason = float(t[-1]), "end of recording"
    gs = recording.gripper_state
    if s.end_at_release and gs is not None and gs.t.size:
        opens = [
            k for k in np.flatnonzero(gs.closed[:-1] & ~gs.closed[1:]) + 1 if gs.t[k] > t[i_m0]
        ]
        if opens:
            t_end, end_reason = gs.opening_start(opens[0]), "gripper opened"
    in_demo = t <= t_end + 1e-9
    mov_idx = np.flatnonzero(moving & in_demo)
    if mov_idx.size == 0:
        raise ExtractionError("no motion before the end of the demonstration")
    i_m1 = int(mov_idx[-1])
    i_last = int(np.flatnonzero(in_demo)[-1])
    t_m0, t_m1 = float(t[i_m0]), float(t[i_m1])
    if t_m1 - t_m0 < s.min_duration_s:
        raise ExtractionError(
            f"demonstration too short: it moves for {t_m1 - t_m0:.2f} s "
            f"(need >= {s.min_duration_s:g} s)"
        )
    path = float(np.sum(np.linalg.norm(np.diff(P[i_m0 : i_m1 + 1, :3], axis=0), axis=1)))
    if path < s.min_path_m:
        raise ExtractionError(
            f"demonstration too short: the TCP travels {path * 1e3:.1f} mm "
            f"(need >= {s.min_path_m * 1e3:.0f} mm)"
        )
    gaps = np.diff(t[i_m0 : i_m1 + 1])
    max_gap = float(gaps.max()) if gaps.size else 0.0
    if max_gap > s.max_gap_s:
        k = int(np.argmax(gaps)) + i_m0
        raise ExtractionError(
            f"the gripper was not tracked for {max_gap:.2f} s during the motion "
            f"(from t = {t[k]:.2f} s; max_gap_s = {s.max_gap_s:g}): the demonstration is unreliable"
        )
    # still windows (the samples just before the motion / between its end and the end)
    i_s = np.flatnonzero((t < t_m0) & (t >= t_m0 - s.window_s))
    if i_s.size == 0:
        i_s = np.array([i_m0])
        warnings.append("no still phase before the motion: the start pose is one sample")
    i_e = np.flatnonzero((t > t_m1) & (t <= t_end + 1e-9) & (t >= t_end - s.window_s))
    if i_e.size == 0:
        i_e = np.array([i_last])
        warnings.append("no still phase at the end: the end pose is one sample")
    start_pose = mean_pose(P[i_s])
    end_pose = mean_pose(P[i_e])
    timings["phases"] = clock() - t1

    # ---- 3. cleaned demonstration
    t2 = clock()
    D = P.copy()
    D[i_s] = start_pose
    D[i_e] = end_pose
    pauses = []
    for a, b, is_moving in _runs(moving):
        if (
            not is_moving
            and a > i_m0
            and b < i_m1
            and t[b] <= t_end + 1e-9
            and t[b] - t[a] >= s.min_pause_s
        ):
            D[a : b + 1] = mean_pose(P[a : b + 1])
            pauses.append((float(t[a]), float(t[b])))
    first = int(i_s[0])
    last = int(i_e[-1])
    sel = slice(first, last + 1)
    Dq = make_sign_continuous(D[sel, 3:])
    closed = None if gs is None or gs.t.size == 0 else gs.closed_at(t[sel])
    raw = Demonstration(
        t=t[sel] - t[first],
        positions=D[sel, :3],
        quaternions=Dq,
        gripper=closed,
        name=Path(recording.source).name if recording.source else "demonstration",
        meta={"source": recording.source, "t0": float(t[first])},
    )
    try:
        demo = preprocess(raw, s.dt, smooth_window_s=s.smooth_window_s)
    except DemonstrationError as exc:
        raise ExtractionError(f"demonstration unusable after cleaning: {exc}") from exc
    # The smoothing may move the last sample by a fraction of a millimetre: pin it to the end
    # pose (the attractor) with a blend over the last smoothing window.
    demo = _pin_end(demo, end_pose, s.smooth_window_s)
    if closed is not None:
        # The resampling held the state of the previous gripper-pose sample (camera rate,
        # ~10 Hz); the gripper's own track is denser: label every resampled frame from it,
        # so gripper events (segment cuts) keep their time to within one resampled step.
        demo = replace(demo, gripper=gs.closed_at(demo.t + t[first]))
    timings["demonstration"] = clock() - t2

    # ---- 4. objects
    t3 = clock()
    summaries: dict[str, ObjectSummary] = {}
    for name, track in recording.objects.items():
        spread_m, spread_r = _object_spread(track)
        moved = spread_m > s.moved_m or spread_r > s.moved_rad
        p_start = _pose_near(track, t_m0 - s.window_s - s.object_window_s, t_m0)
        if p_start is None:
            p_start = _pose_near(track, t_m0 - s.object_window_s, t_m0 + s.object_window_s)
        if moved:
            p_end = _pose_near(track, t_end - s.object_window_s, t_end + s.object_window_s)
        else:
            p_end = mean_pose(track.poses) if track.n else None
        summaries[name] = ObjectSummary(
            name=name,
            n_samples=track.n,
            moved=moved,
            spread_m=spread_m,
            spread_rad=spread_r,
            pose_start=None if p_start is None else _readonly(p_start),
            pose_end=None if p_end is None else _readonly(p_end),
            distance_start=math.inf
            if p_start is None
            else float(np.linalg.norm(p_start[:3] - start_pose[:3])),
            distance_end=math.inf
            if p_end is None
            else float(np.linalg.norm(p_end[:3] - end_pose[:3])),
        )
    if s.end_object is not None:
        if s.end_object not in summaries or summaries[s.end_object].pose_end is None:
            raise ExtractionError(
                f"end object {s.end_object!r} was not tracked (tracked: {sorted(summaries)})"
            )
        end_object = s.end_object
        if summaries[end_object].moved:
            warnings.append(f"end object {end_object!r} moved during the demonstration")
    else:
        cands = [o for o in summaries.values() if not o.moved and o.pose_end is not None]
        if not cands:
            moved = [o.name for o in summaries.values() if o.moved]
            raise ExtractionError(
                "no static tracked object to anchor the end of the demonstration "
                f"(tracked: {sorted(summaries) or 'none'}; moved: {moved or 'none'})"
            )
        end_object = min(cands, key=lambda o: o.distance_end).name
    end_object_pose = summaries[end_object].pose_end
    if s.start_object == _ROBOT:
        start_object = _ROBOT
    elif s.start_object is not None:
        if s.start_object not in summaries or summaries[s.start_object].pose_start is None:
            raise ExtractionError(
                f"start object {s.start_object!r} was not tracked before the motion "
                f"(tracked: {sorted(summaries)})"
            )
        start_object = s.start_object
    else:
        cands = [
            o
            for o in summaries.values()
            if o.pose_start is not None and o.distance_start <= s.start_radius
        ]
        base_distance = float(np.linalg.norm(start_pose[:3]))  # the robot base is the origin
        cands = [o for o in cands if o.distance_start < base_distance]
        start_object = min(cands, key=lambda o: o.distance_start).name if cands else _ROBOT
    # ---- 5. keyposes (from the demonstration's own first / last samples: the policy's
    # attractor and start, which the task must match)
    end_keypose = relative_pose(np.asarray(demo.poses[-1]), end_object_pose)
    if start_object == _ROBOT:
        start_object_pose = start_keypose = None
    else:
        start_object_pose = summaries[start_object].pose_start
        start_keypose = relative_pose(np.asarray(demo.poses[0]), start_object_pose)
    gripper_after = None
    if end_reason == "gripper opened" and gs is not None and gs.width is not None:
        after = gs.t >= t_end
        gripper_after = float(np.max(gs.width[after])) if np.any(after) else None
    timings["objects"] = clock() - t3
    return Extraction(
        demo=demo,
        tcp_t=_readonly(t),
        tcp_poses=_readonly(P),
        start_pose=_readonly(start_pose),
        end_pose=_readonly(end_pose),
        t_motion=(t_m0, t_m1),
        t_end=t_end,
        end_reason=end_reason,
        end_object=end_object,
        end_object_pose=_readonly(end_object_pose),
        end_keypose=_readonly(end_keypose),
        start_object=start_object,
        start_object_pose=None if start_object_pose is None else _readonly(start_object_pose),
        start_keypose=None if start_keypose is None else _readonly(start_keypose),
        objects=summaries,
        gripper_after=gripper_after,
        n_window_start=int(i_s.size),
        n_window_end=int(i_e.size),
        outliers=n_out,
        max_gap_s=max_gap,
        settings=s,
        recording=recording,
        timings_s=timings,
        warnings=tuple(warnings),
        pauses=tuple(pauses),
    )


def _pin_end(demo: Demonstration, end_pose: NDArray[np.float64], window_s: float) -> Demonstration:
    """Shift the last ``window_s`` of the demonstration smoothly to end exactly at ``end_pose``."""
    X = np.array(demo.positions)
    Q = np.array(demo.quaternions)
    dx = end_pose[:3] - X[-1]
    q_end = end_pose[3:] if np.dot(end_pose[3:], Q[-1]) >= 0.0 else -end_pose[3:]
    dr = rotvec_from_quaternion(quat_multiply(q_end, quat_conjugate(Q[-1])))
    if np.linalg.norm(dx) < 1e-12 and np.linalg.norm(dr) < 1e-12:
        return demo
    ramp = np.clip((demo.t - (demo.t[-1] - window_s)) / window_s, 0.0, 1.0)
    ramp = ramp**2 * (3.0 - 2.0 * ramp)  # smoothstep: zero slope where the blend starts
    X += ramp[:, None] * dx[None, :]
    from emp_core.geometry.rotations import quaternion_from_rotvec

    Q = quat_multiply(quaternion_from_rotvec(ramp[:, None] * dr[None, :]), Q)
    Q[-1] = q_end
    Q /= np.linalg.norm(Q, axis=1, keepdims=True)
    if Q[-1, 3] < 0.0:
        Q = -Q
    X[-1] = end_pose[:3]
    return Demonstration(
        t=demo.t,
        positions=X,
        quaternions=Q,
        gripper=demo.gripper,
        name=demo.name,
        meta={
            **demo.meta,
            "pinned_end_m": float(np.linalg.norm(dx)),
            "pinned_end_rad": float(np.linalg.norm(dr)),
        },
    )


# ============================================================================ fit and write


def fit_task(extraction: Extraction, *, n_components: int | None = None, seed: int = 0):
    """Learn the certified policy and its task from an extraction.

    Returns
    -------
    emp_core.tasks.taskfile.TaskSegment
        With the extraction's end object / keypose, start object (or robot start) and
        ``gripper_after`` (the width the gripper opened to at the end, if known).
    """
    from emp_core.tasks.learning import learn_task

    ex = extraction
    seg = learn_task(
        ex.demo,
        end_object=ex.end_object,
        end_object_pose=ex.end_object_pose,
        start_object=None if ex.start_object == _ROBOT else ex.start_object,
        start_object_pose=ex.start_object_pose,
        n_components=n_components,
        seed=seed,
    )
    if ex.gripper_after is not None:
        seg = replace(seg, gripper_after=min(max(ex.gripper_after, 0.0), 0.1))
    return seg


def extraction_report(extraction: Extraction, segment=None) -> dict[str, Any]:
    """The extraction report (see :func:`write_outputs`) as a plain mapping."""
    ex = extraction
    rep: dict[str, Any] = {
        "format": "emp-extraction",
        "version": EXTRACTION_FORMAT_VERSION,
        "source": ex.recording.source,
        "base_frame": ex.recording.base_frame,
        "settings": ex.settings.to_dict(),
        "samples": {
            "gripper_poses": ex.recording.gripper.n,
            "used": int(ex.tcp_t.size),
            "outliers": ex.outliers,
            "max_gap_s": ex.max_gap_s,
            "window_start": ex.n_window_start,
            "window_end": ex.n_window_end,
            "demo_samples": ex.demo.n_samples,
            "demo_duration_s": ex.demo.duration,
            "end_pinned_m": float(ex.demo.meta.get("pinned_end_m", 0.0)),
            "end_pinned_rad": float(ex.demo.meta.get("pinned_end_rad", 0.0)),
        },
        "t_motion_s": list(ex.t_motion),
        "t_end_s": ex.t_end,
        "end_reason": ex.end_reason,
        "start_pose": ex.start_pose.tolist(),
        "end_pose": ex.end_pose.tolist(),
        "end": {
            "object": ex.end_object,
            "object_pose": ex.end_object_pose.tolist(),
            "keypose": ex.end_keypose.tolist(),
        },
        "start": (
            {"type": "robot"}
            if ex.start_object == _ROBOT
            else {
                "type": "object",
                "object": ex.start_object,
                "object_pose": ex.start_object_pose.tolist(),
                "keypose": ex.start_keypose.tolist(),
            }
        ),
        "gripper_after": ex.gripper_after,
        "objects": {k: v.to_dict() for k, v in ex.objects.items()},
        "timings_s": dict(ex.timings_s),
        "warnings": list(ex.warnings),
    }
    if segment is not None:
        rep["policy"] = {"n_components": int(segment.policy.n_components)}
    return rep


def policy_check(
    extraction: Extraction, segment, *, dt: float = 0.01, max_steps: int = 4000
) -> dict:
    """Roll the segment's policy out from the demonstration's start; compare with the demonstration.

    Returns
    -------
    dict
        ``rollout`` (n, 7) poses, ``status``, ``final_error_m`` / ``final_error_rad`` (to the
        demonstration's end pose), ``max_distance_m`` / ``mean_distance_m`` (of the rollout's
        positions from the demonstration's path).
    """
    X = np.asarray(extraction.demo.positions)
    r = segment.policy.rollout(np.asarray(extraction.demo.poses[0]), dt=dt, max_steps=max_steps)
    d = np.min(np.linalg.norm(r.poses[:, None, :3] - X[None, :, :], axis=2), axis=1)
    end = np.asarray(extraction.demo.poses[-1])
    return {
        "rollout": r.poses,
        "status": str(r.status),
        "final_error_m": float(np.linalg.norm(r.poses[-1, :3] - end[:3])),
        "final_error_rad": float(quaternion_distance(r.poses[-1, 3:], end[3:])),
        "max_distance_m": float(d.max()),
        "mean_distance_m": float(d.mean()),
    }


def write_outputs(
    path: str | Path, extraction: Extraction, segment, *, plot: bool = True
) -> dict[str, Path]:
    """Write the task file, the extraction report and the PNG summary.

    Files (``<stem>`` = ``path`` without its suffix):

    * ``<stem>.npz`` -- the task file (:func:`emp_core.tasks.taskfile.save_task_file`, format
      ``emp-task-file`` version 1): policy, cleaned demonstration, labels, task (start/end
      constraints with keyposes, nominal object poses), ``gripper_after``;
    * ``<stem>_extraction.yaml`` -- the report, format ``emp-extraction`` version 1: source,
      settings, sample counts, motion times, start/end poses, end object + keypose, start
      constraint, every object's summary (moved?, poses, distances), timings, warnings;
    * ``<stem>_summary.png`` -- :func:`plot_extraction` (unless ``plot=False``).

    Returns
    -------
    dict with keys ``"task"``, ``"report"`` (and ``"summary"``) -> paths written.
    """
    import yaml

    from emp_core.tasks.taskfile import save_task_file

    p = Path(path)
    stem = p.with_suffix("") if p.suffix == ".npz" else p
    t0 = time.perf_counter()
    out = {"task": save_task_file(stem.with_suffix(".npz"), segment, name=segment.name)}
    t_check = time.perf_counter()
    check = policy_check(extraction, segment)
    extraction.timings_s["policy_check"] = time.perf_counter() - t_check
    if plot:
        t1 = time.perf_counter()
        fig = plot_extraction(extraction, segment, rollout=check["rollout"])
        png = stem.parent / f"{stem.name}_summary.png"
        fig.savefig(png, dpi=100, bbox_inches="tight")
        import matplotlib.pyplot as plt

        plt.close(fig)
        out["summary"] = png
        extraction.timings_s["plot"] = time.perf_counter() - t1
    spent = extraction.timings_s.get("plot", 0.0) + extraction.timings_s["policy_check"]
    extraction.timings_s["write"] = time.perf_counter() - t0 - spent
    report = stem.parent / f"{stem.name}_extraction.yaml"
    content = extraction_report(extraction, segment)
    content["policy"]["rollout_from_demo_start"] = {
        k: v for k, v in check.items() if k != "rollout"
    }
    report.write_text(yaml.safe_dump(content, sort_keys=False))
    out["report"] = report
    return out


def _triad(
    ax, pose: NDArray[np.float64], length: float, *, dims=(0, 1, 2), lw: float = 1.5, label=None
) -> None:
    from emp_core.geometry.rotations import matrix_from_quaternion

    R = matrix_from_quaternion(pose[3:])
    o = pose[:3]
    for k, c in enumerate("rgb"):
        e = o + length * R[:, k]
        pts = [[o[d], e[d]] for d in dims]
        ax.plot(*pts, color=c, lw=lw)
    if label:
        ax.text(*[o[d] for d in dims], f" {label}", fontsize=8)


def plot_extraction(extraction: Extraction, segment=None, *, rollout: npt.ArrayLike | None = None):
    """PNG summary figure: 3D view, top view, TCP position vs time, speed vs time.

    Shows the raw tracked TCP samples, the cleaned demonstration, the still windows, the
    gripper state, every tracked object (frame triads; moved ones dashed) and the start / end
    keyposes; with a ``segment``, a rollout (n, 7) of its policy from the demonstration's start
    (``rollout``, or computed here).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ex = extraction
    fig = plt.figure(figsize=(13, 9))
    ax3 = fig.add_subplot(2, 2, 1, projection="3d")
    axt = fig.add_subplot(2, 2, 2)
    axp = fig.add_subplot(2, 2, 3)
    axv = fig.add_subplot(2, 2, 4)
    raw = ex.tcp_poses
    X = np.asarray(ex.demo.positions)
    if rollout is not None:
        rollout = np.asarray(rollout, dtype=float)
    elif segment is not None:
        try:
            rollout = segment.policy.rollout(
                np.asarray(ex.demo.poses[0]), dt=0.01, max_steps=3000
            ).poses
        except Exception:  # noqa: BLE001 - the figure must not fail on a rollout problem
            rollout = None
    for ax, dims in ((ax3, (0, 1, 2)), (axt, (0, 1))):
        ax.plot(*[raw[:, d] for d in dims], ".", color="0.6", ms=4, label="tracked TCP")
        ax.plot(*[X[:, d] for d in dims], "-", color="k", lw=1.5, label="cleaned demonstration")
        if rollout is not None:
            ax.plot(
                *[rollout[:, d] for d in dims],
                "--",
                color="tab:purple",
                lw=1.2,
                label="policy rollout",
            )
        for name, o in ex.objects.items():
            pose = o.pose_end if o.pose_end is not None else o.pose_start
            if pose is None:
                continue
            tag = f"{name}{' (moved)' if o.moved else ''}"
            if name == ex.end_object:
                tag += " [end]"
            if name == ex.start_object:
                tag += " [start]"
            _triad(ax, pose, 0.05, dims=dims, lw=1.0 if o.moved else 2.0, label=tag)
            if o.moved and o.pose_start is not None:
                _triad(ax, o.pose_start, 0.04, dims=dims, lw=0.8)
        _triad(ax, np.asarray(ex.demo.poses[-1]), 0.04, dims=dims, lw=2.5, label="end keypose")
        _triad(ax, np.asarray(ex.demo.poses[0]), 0.04, dims=dims, lw=2.5, label="start")
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    ax3.set_title(f"{ex.recording.source or 'demonstration'}", fontsize=9)
    axt.set_aspect("equal", adjustable="datalim")
    axt.set_xlabel("x [m]")
    axt.set_ylabel("y [m]")
    axt.set_title("top view (fr3_link0)")
    axt.legend(fontsize=7, loc="best")
    t = ex.tcp_t
    t_demo = np.asarray(ex.demo.t) + float(ex.demo.meta.get("t0", t[0]))
    for k, c in enumerate("rgb"):
        axp.plot(t, raw[:, k], ".", color=c, ms=3)
        axp.plot(t_demo, X[:, k], "-", color=c, lw=1.2, label="xyz"[k])
    v, w = _speeds(t, raw, ex.settings.speed_window_s)
    axv.plot(t, v, "-", color="k", label="speed [m/s]")
    axv.plot(t, w, "-", color="tab:orange", label="angular speed [rad/s]")
    axv.axhline(ex.settings.still_speed, color="k", ls=":", lw=0.8)
    axv.axhline(ex.settings.still_angular_speed, color="tab:orange", ls=":", lw=0.8)
    gs = ex.recording.gripper_state
    for ax in (axp, axv):
        ax.axvspan(ex.t_motion[0], ex.t_motion[1], color="tab:green", alpha=0.08, label="motion")
        ax.axvline(ex.t_end, color="tab:red", ls="--", lw=1.0, label=f"end ({ex.end_reason})")
        if gs is not None and gs.t.size:
            closed = gs.closed.astype(float)
            ymax = ax.get_ylim()[1]
            ax.fill_between(
                gs.t, 0, closed * ymax, step="post", color="tab:blue", alpha=0.07, label="closed"
            )
        ax.set_xlabel("t [s]")
        ax.legend(fontsize=7, loc="best")
    axp.set_ylabel("TCP position [m]")
    ek = ex.end_keypose
    start = "robot" if ex.start_object == _ROBOT else ex.start_object
    fig.suptitle(
        f"end object {ex.end_object}: keypose ({ek[0]:.3f}, {ek[1]:.3f}, {ek[2]:.3f}) m; "
        f"start: {start}; "
        f"demo {ex.demo.duration:.2f} s, {ex.recording.gripper.n} gripper poses"
        + (f"; K = {segment.policy.n_components}" if segment is not None else ""),
        fontsize=10,
    )
    fig.tight_layout()
    return fig

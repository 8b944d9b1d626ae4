"""Demonstration to keyposes: clean a camera-tracked demonstration, find its relevant objects.

:func:`extract_demonstration` turns a :class:`~.recording.DemoRecording` into an
:class:`Extraction` (the steps are listed in :mod:`emp_perception.extract`): the TCP track,
the motion and its still phases, the cleaned demonstration, the relevant (end and start)
objects, and the keyposes in their frames.

Poses are (7,) = (x, y, z, qx, qy, qz, qw) [m], scalar-last unit quaternions, in the base
frame unless said otherwise; times [s] (the recording's stamps).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from emp_core._validate import readonly
from emp_core.data.demonstration import MIN_SAMPLES, Demonstration
from emp_core.data.preprocess import preprocess
from emp_core.exceptions import DemonstrationError, InvalidInputError
from emp_core.geometry.poses import compose_poses_batch, relative_pose
from emp_core.geometry.rotations import (
    make_sign_continuous,
    quat_conjugate,
    quat_multiply,
    quaternion_distance,
    quaternion_from_rotvec,
    rotvec_from_quaternion,
)

from .recording import DemoRecording, ExtractionError, PoseTrack
from .robust import (
    boolean_runs,
    debounce,
    drop_outliers,
    mean_pose,
    quaternion_mean,
    secant_speeds,
)
from .settings import ROBOT_START, ExtractionSettings

__all__ = ["Extraction", "ObjectSummary", "extract_demonstration"]


def _object_spread(track: PoseTrack) -> tuple[float, float]:
    """(largest distance of a sample from the median position [m], of a rotation from the
    mean rotation [rad])."""
    if track.n == 0:
        return 0.0, 0.0
    med = np.median(track.poses[:, :3], axis=0)
    q = quaternion_mean(track.poses[:, 3:])
    return (
        float(np.max(np.linalg.norm(track.poses[:, :3] - med, axis=1))),
        float(np.max(quaternion_distance(track.poses[:, 3:], q))),
    )


def _pose_near(track: PoseTrack, t0: float, t1: float) -> NDArray[np.float64] | None:
    sel = (track.t >= t0) & (track.t <= t1)
    if not np.any(sel):
        return None
    return mean_pose(track.poses[sel])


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
        if self.start_object != ROBOT_START and self.start_object_pose is not None:
            out.setdefault(self.start_object, np.array(self.start_object_pose))
        return out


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
    t, P = t[keep], compose_poses_batch(g.poses[keep], s.tcp2gripper)
    P[:, 3:] = make_sign_continuous(P[:, 3:])
    t, P, n_out = drop_outliers(t, P, s.outlier_m, s.outlier_rad)
    if n_out:
        warnings.append(f"{n_out} gripper poses dropped as outliers")
    if t.size < MIN_SAMPLES:
        raise ExtractionError(
            f"only {t.size} usable gripper poses after cleaning (need >= {MIN_SAMPLES})"
        )
    timings["clean"] = clock() - t0

    # ---- 2. motion and still phases
    t1 = clock()
    v, w = secant_speeds(t, P, s.speed_window_s)
    raw_moving = (v > s.still_speed) | (w > s.still_angular_speed)
    if not np.any(raw_moving):
        raise ExtractionError(
            f"the demonstration gripper never moves (peak speed {v.max():.3f} m/s, "
            f"{w.max():.3f} rad/s; still below {s.still_speed} m/s and "
            f"{s.still_angular_speed} rad/s)"
        )
    moving = debounce(raw_moving, t, s.min_move_s)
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
    for a, b, is_moving in boolean_runs(moving):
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
            pose_start=None if p_start is None else readonly(p_start, float),
            pose_end=None if p_end is None else readonly(p_end, float),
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
    if s.start_object == ROBOT_START:
        start_object = ROBOT_START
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
        start_object = min(cands, key=lambda o: o.distance_start).name if cands else ROBOT_START
    # ---- 5. keyposes (from the demonstration's own first / last samples: the policy's
    # attractor and start, which the task must match)
    end_keypose = relative_pose(np.asarray(demo.poses[-1]), end_object_pose)
    if start_object == ROBOT_START:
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
        tcp_t=readonly(t, float),
        tcp_poses=readonly(P, float),
        start_pose=readonly(start_pose, float),
        end_pose=readonly(end_pose, float),
        t_motion=(t_m0, t_m1),
        t_end=t_end,
        end_reason=end_reason,
        end_object=end_object,
        end_object_pose=readonly(end_object_pose, float),
        end_keypose=readonly(end_keypose, float),
        start_object=start_object,
        start_object_pose=(
            None if start_object_pose is None else readonly(start_object_pose, float)
        ),
        start_keypose=None if start_keypose is None else readonly(start_keypose, float),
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

"""The policy node's serving rules without ROS: twist saturation, tick gaps, health, re-morphs.

Used by ``emp_ros.policy_node``, each rule testable without rclpy:

* :func:`saturate_twist`: the desired twist scaled down to the speed limits, direction kept;
* :func:`serve_twist`: one control tick's twist from the served policy (obstacle modulation,
  non-finite refusal, saturation), into a buffer;
* :class:`TickSchedule`: events (control ticks, input polls) at the multiples of a period of
  the node clock, as a timer on that clock fires them;
* :class:`TickGaps`: the gaps between control ticks, on the wall clock (largest since start)
  and on the timer's own clock (simulated time with ``use_sim_time``: recent percentiles, and
  gaps over 2 control periods);
* :class:`PolicyHealth`: the status level and message, every problem found, worst first;
* :class:`ProgressMonitor`: whether the TCP still gets closer to the goal it is driven to (a
  goal out of reach or an arm blocked is reported, not waited on in silence);
* :func:`poses_moved`: whether the object poses moved enough since the last adaptation to
  re-morph the policy;
* :class:`ObjectSymmetries`: objects with a symmetry are adapted to the equivalent pose whose
  orientation is nearest their demonstration pose.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from math import isfinite
from typing import Any

import numpy as np
from numpy.typing import NDArray

from emp_core.control.obstacles import Obstacle, modulate_impl
from emp_core.control.recent import RecentSamples, percentile_sorted
from emp_core.control.status import ERROR, OK, WARN
from emp_core.ds.serve_kernels import twist_into
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import quaternion_distance
from emp_core.geometry.symmetry import canonical_pose, parse_symmetries

__all__ = [
    "saturate_twist",
    "serve_twist",
    "TickSchedule",
    "TickGaps",
    "PolicyHealth",
    "ProgressMonitor",
    "poses_moved",
    "ObjectSymmetries",
]


def saturate_twist(
    v: NDArray[np.float64], w: NDArray[np.float64], max_linear: float, max_angular: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], bool]:
    """(v, w, saturated): v (3,) [m/s] and w (3,) [rad/s] scaled down to ``max_linear`` /
    ``max_angular`` where faster (each keeps its direction); ``saturated`` if either was."""
    # math on the 3 components: np.linalg.norm costs ~5 us a call, this runs every tick
    sv = math.sqrt(float(v[0]) ** 2 + float(v[1]) ** 2 + float(v[2]) ** 2)
    sw = math.sqrt(float(w[0]) ** 2 + float(w[1]) ** 2 + float(w[2]) ** 2)
    saturated = bool(sv > max_linear or sw > max_angular)
    if sv > max_linear:
        v = v * (max_linear / sv)
    if sw > max_angular:
        w = w * (max_angular / sw)
    return v, w, saturated


def serve_twist(
    select_policy: Callable[[], Any],
    pose: NDArray[np.float64],
    obstacles: tuple[Obstacle, ...],
    rho: float,
    max_linear: float,
    max_angular: float,
    out: NDArray[np.float64],
) -> tuple[str, str]:
    """One tick's desired twist into ``out`` (6,) = (v [m/s], w [rad/s]), base frame.

    ``select_policy()`` gives the policy to serve (an ``Se3Policy``; a multi-step task's
    activation step runs in it), evaluated at the TCP ``pose`` (7,) = (x, y, z, qx, qy, qz, qw)
    [m] (:func:`emp_core.ds.serve_kernels.twist_into`: compiled, equal to the policy's
    ``velocity`` up to rounding); the linear part is modulated around ``obstacles``
    (reactivity ``rho``; see :func:`emp_core.control.obstacles.modulate_impl`), then the twist saturated at
    ``max_linear`` [m/s] / ``max_angular`` [rad/s] (:func:`saturate_twist`). Returns
    ``(outcome, error)``: ``"ok"`` or ``"saturated"``; ``"non_finite"`` or ``"failed"`` (an
    exception, its text in ``error``) with a zero twist -- the control path never raises.
    """
    try:
        policy = select_policy()
        twist_into(policy, pose, out)  # compiled (numba) when available, else policy._velocity
        if obstacles:
            out[:3] = modulate_impl(pose[:3], out[:3].copy(), obstacles, rho)
    except Exception as exc:  # noqa: BLE001 - a zero twist, never a dead control path
        out[:] = 0.0
        return "failed", str(exc)
    # on the 6 floats (numpy's isfinite and norms cost ~10 us a tick): the checks and the
    # scaling of saturate_twist, the same operations in the same order
    vx, vy, vz, wx, wy, wz = out.tolist()
    if not (
        isfinite(vx) and isfinite(vy) and isfinite(vz)
        and isfinite(wx) and isfinite(wy) and isfinite(wz)
    ):  # fmt: skip
        out[:] = 0.0
        return "non_finite", ""
    sv = math.sqrt(vx**2 + vy**2 + vz**2)
    sw = math.sqrt(wx**2 + wy**2 + wz**2)
    if sv > max_linear:
        out[:3] *= max_linear / sv
    if sw > max_angular:
        out[3:] *= max_angular / sw
    return ("saturated" if sv > max_linear or sw > max_angular else "ok"), ""


class TickSchedule:
    """Events at the multiples of ``period_ns`` of a clock: :meth:`due` is True at the first
    time seen at or after each multiple (the first call is always due), as a timer on that
    clock fires; missed multiples are skipped, not caught up. A clock that goes back (a
    simulator restarted) starts the schedule again.

    Parameters
    ----------
    period_ns : int
        > 0 [ns].
    """

    def __init__(self, period_ns: int) -> None:
        self.period_ns = int(period_ns)
        if self.period_ns <= 0:
            raise InvalidInputError(f"period_ns must be > 0, got {period_ns}")
        self.next_ns = 0  # [ns] the next event is due at or after this time
        self.last_ns: int | None = None  # [ns] the time of the last event

    def due(self, now_ns: int) -> bool:
        """True if an event is due at ``now_ns`` [ns] (then the next one is scheduled)."""
        if self.last_ns is not None and now_ns < self.last_ns:
            self.next_ns = now_ns
        if now_ns < self.next_ns:
            return False
        self.last_ns = now_ns
        self.next_ns = (now_ns // self.period_ns + 1) * self.period_ns
        return True


class TickGaps:
    """Gaps between control ticks.

    Parameters
    ----------
    period : float
        The control period [s]; a gap over 2 periods (on the timer's clock) is *late*.
    recent : int
        Ticks behind the recent percentiles.
    """

    def __init__(self, period: float, recent: int = 1000) -> None:
        self.period = float(period)
        self.max_wall_gap = 0.0  # [s], since start
        self.last_wall: float | None = None  # wall time [s] of the last tick
        self._last_stamp: float | None = None
        self._recent = RecentSamples(int(recent))

    def tick(self, wall: float, stamp: float) -> bool:
        """Record a tick at ``wall`` [s] (steady clock) and ``stamp`` [s] (the timer's clock);
        True if it came more than 2 periods after the previous one on the timer's clock."""
        if self.last_wall is not None:
            self.max_wall_gap = max(self.max_wall_gap, wall - self.last_wall)
        self.last_wall = wall
        late = False
        if self._last_stamp is not None:
            gap = stamp - self._last_stamp
            self._recent.append(gap)
            late = gap > 2.0 * self.period + 1e-6
        self._last_stamp = stamp
        return late

    def recent_values(self) -> dict[str, str]:
        """``control_gap_ms_p50`` / ``_p99`` / ``_max_recent`` [ms] of the recent gaps (empty
        strings before two ticks)."""
        if not len(self._recent):
            return {f"control_gap_ms_{k}": "" for k in ("p50", "p99", "max_recent")}
        gaps = self._recent.sorted(1e3)  # np.percentile's values, without its overhead
        return {
            "control_gap_ms_p50": f"{percentile_sorted(gaps, 50.0):.2f}",
            "control_gap_ms_p99": f"{percentile_sorted(gaps, 99.0):.2f}",
            "control_gap_ms_max_recent": f"{gaps[-1]:.2f}",
        }


class PolicyHealth:
    """The policy node's status: every problem found, worst first.

    ERROR: no ``/ee_pose`` for ``ee_pose_timeout_s`` of wall time after one was received
    (controller or simulator down), no control tick for ``control_stall_s`` of wall time (its
    clock stopped: a dead simulator with ``use_sim_time``), or ``max_consecutive_failures``
    failed adaptations in a row. WARN: waiting for the first ``/ee_pose``, stale object poses,
    a failed last adaptation, control ticks late (gaps over 2 periods) or pose messages
    rejected since the previous report.

    Parameters
    ----------
    max_consecutive_failures : int
        >= 1.
    control_stall_s : float
        > 0 [s].
    """

    def __init__(self, max_consecutive_failures: int, control_stall_s: float) -> None:
        self.max_consecutive_failures = int(max_consecutive_failures)
        self.control_stall_s = float(control_stall_s)
        if self.max_consecutive_failures < 1 or not self.control_stall_s > 0:
            raise InvalidInputError(
                "max_consecutive_failures must be >= 1 and control_stall_s > 0 [s]"
            )
        self._gaps_reported = 0
        self._rejections_reported: dict[str, int] = {}

    def assess(
        self,
        *,
        ee_age: float | None,
        ee_timeout_s: float,
        tick_age: float | None,
        consecutive_failures: int,
        last_error: str,
        stale: Sequence[str],
        late_ticks: int,
        rejections: Mapping[str, int],
        stalled: str = "",
    ) -> tuple[int, str]:
        """(level, message) of one report; counts (``late_ticks``, ``rejections`` by reason)
        are totals since start, compared with those of the previous report.

        ``ee_age`` / ``tick_age``: wall time [s] since the last ``/ee_pose`` / control tick
        (None before the first). ``stalled``: :attr:`ProgressMonitor.message` (WARN when set).
        """
        problems: list[tuple[int, str]] = []
        if ee_age is None:
            problems.append((WARN, "waiting for /ee_pose"))
        elif ee_age > ee_timeout_s:
            problems.append(
                (ERROR, f"no /ee_pose for {ee_age:.2f} s (controller or simulator down?)")
            )
        if tick_age is not None and tick_age > self.control_stall_s:
            problems.append(
                (ERROR, f"control loop stalled: no tick for {tick_age:.2f} s (its clock stopped?)")
            )
        if consecutive_failures >= self.max_consecutive_failures:
            problems.append(
                (ERROR, f"{consecutive_failures} adaptations failed in a row "
                        f"(serving the last certified policy): {last_error}")
            )
        elif consecutive_failures > 0:
            problems.append((WARN, f"last adaptation failed: {last_error}"))
        if stale:
            problems.append((WARN, f"stale object poses: {stale} (holding the last adaptation)"))
        if stalled:
            problems.append((WARN, stalled))
        if late_ticks > self._gaps_reported:
            problems.append(
                (WARN, f"control loop late: {late_ticks - self._gaps_reported} tick gap(s) "
                       "over 2 periods since the last report")
            )
        new = {k: v - self._rejections_reported.get(k, 0) for k, v in rejections.items()}
        new = {k: v for k, v in new.items() if v > 0}
        if new:
            problems.append((WARN, f"pose messages rejected since the last report: {new}"))
        self._gaps_reported = late_ticks
        self._rejections_reported.update(rejections)
        problems.sort(key=lambda x: -x[0])  # worst first (a stable sort: in order found)
        level = problems[0][0] if problems else OK
        message = "; ".join(m for _, m in problems) if problems else "tracking"
        return level, message


class ProgressMonitor:
    """Whether the TCP still gets closer to the goal (the served policy's attractor).

    Fed at each status report with the node clock, the TCP pose, the goal and whether the
    policy's twist is being served. Progress is a new best distance to the goal, better than
    the previous best by ``min_progress`` (position [m] or angle [rad]). With no progress for
    ``window_s`` while the TCP is farther than ``tolerance`` from the goal, :attr:`message`
    says so: the goal may be out of the arm's reach (a joint limit holds it), or something
    blocks the arm. The record starts again when the goal's ``key`` (e.g. the active segment)
    changes, while no policy twist is served, when the TCP is within ``tolerance`` and when the
    clock goes back.

    Parameters
    ----------
    window_s : float
        > 0 [s] of the node clock.
    min_progress : (float, float)
        (metres > 0, radians > 0).
    tolerance : (float, float)
        (metres >= 0, radians >= 0): at the goal.
    """

    def __init__(
        self, window_s: float, min_progress: tuple[float, float], tolerance: tuple[float, float]
    ) -> None:
        self.window_s = float(window_s)
        self.min_progress = (float(min_progress[0]), float(min_progress[1]))
        self.tolerance = (float(tolerance[0]), float(tolerance[1]))
        if not (
            self.window_s > 0
            and min(self.min_progress) > 0
            and min(self.tolerance) >= 0
            and all(math.isfinite(v) for v in (*self.min_progress, *self.tolerance))
        ):
            raise InvalidInputError(
                "ProgressMonitor: expected window_s > 0, min_progress > 0 and tolerance >= 0, "
                f"got {window_s!r}, {min_progress!r}, {tolerance!r}"
            )
        self._key: Any = None
        self._best = (math.inf, math.inf)
        self._t_best: float | None = None
        self._t_last: float | None = None
        self.distance = (math.nan, math.nan)
        self.stalled_s: float | None = None  # [s] since the last progress; None: not driving

    def update(
        self,
        t: float,
        pose: NDArray[np.float64] | None,
        goal: NDArray[np.float64] | None,
        key: Any,
        driving: bool,
    ) -> None:
        """One observation at node time ``t`` [s]: TCP ``pose`` (7,), ``goal`` (7,) (either
        None: nothing to judge), the goal's ``key``, and whether a policy twist is served."""
        if not driving or pose is None or goal is None or not np.all(np.isfinite(pose)):
            self._restart(None, math.nan, math.nan, None)
            self._t_last = None
            return
        dp = float(np.linalg.norm(np.asarray(pose[:3]) - np.asarray(goal[:3])))
        da = float(quaternion_distance(np.asarray(pose[3:]), np.asarray(goal[3:])))
        self.distance = (dp, da)
        at_goal = dp <= self.tolerance[0] and da <= self.tolerance[1]
        back = self._t_last is not None and t < self._t_last
        self._t_last = t
        if key != self._key or self._t_best is None or back or at_goal:
            self._restart(key, dp, da, t)
            return
        best_p, best_a = self._best
        if dp < best_p - self.min_progress[0]:
            best_p, self._t_best = dp, t
        if da < best_a - self.min_progress[1]:
            best_a, self._t_best = da, t
        self._best = (best_p, best_a)
        self.stalled_s = t - self._t_best

    def _restart(self, key: Any, dp: float, da: float, t: float | None) -> None:
        self._key, self._best, self._t_best = key, (dp, da), t
        self.distance = (dp, da)
        self.stalled_s = None if t is None else 0.0

    @property
    def message(self) -> str:
        """The WARN text while stalled for ``window_s`` or longer, else ""."""
        if self.stalled_s is None or self.stalled_s < self.window_s:
            return ""
        dp, da = self.distance
        return (
            f"no progress toward the goal for {self.stalled_s:.1f} s: the TCP is "
            f"{dp * 100:.1f} cm / {math.degrees(da):.1f} deg from it (out of reach or blocked?)"
        )


def poses_moved(
    poses: Mapping[str, NDArray[np.float64]],
    previous: Mapping[str, NDArray[np.float64]],
    names: Sequence[str],
    min_change_m: float,
    min_change_rad: float,
) -> bool:
    """True if one of the objects ``names`` moved at least ``min_change_m`` [m] or turned at
    least ``min_change_rad`` [rad] from its ``previous`` pose (7,); below both, a re-morph would
    only chase measurement noise.

    Decided on the 7 floats (every accepted object pose comes here: the numpy norms cost
    ~25 us); within ``1e-12`` m / ``1e-6`` rad of a threshold the numpy formulas
    (:func:`_moved_numpy`) decide, as ever -- the two differ by a few rounding units, and
    near zero the angle's ``arccos`` turns one unit of the dot product into ~1e-8 rad."""
    for n in names:
        a, b = poses[n], previous[n]
        if a.shape != (7,) or b.shape != (7,):
            if _moved_numpy(a, b, min_change_m, min_change_rad):
                return True
            continue
        ax, ay, az, aqx, aqy, aqz, aqw = a.tolist()
        bx, by, bz, bqx, bqy, bqz, bqw = b.tolist()
        dm = math.sqrt((ax - bx) ** 2 + (ay - by) ** 2 + (az - bz) ** 2)
        if abs(dm - min_change_m) <= 1e-12:
            moved = _moved_numpy(a, b, min_change_m, min_change_rad)
        elif not dm < min_change_m:
            moved = True
        else:
            d = abs(aqx * bqx + aqy * bqy + aqz * bqz + aqw * bqw)
            angle = 2.0 * math.acos(min(max(d, 0.0), 1.0)) if d == d else math.nan
            if not abs(angle - min_change_rad) > 1e-6:  # near the threshold, or NaN
                moved = _moved_numpy(a, b, min_change_m, min_change_rad)
            else:
                moved = not angle < min_change_rad
        if moved:
            return True
    return False


def _moved_numpy(
    a: NDArray[np.float64], b: NDArray[np.float64], min_change_m: float, min_change_rad: float
) -> bool:
    """:func:`poses_moved`'s rule for one object, with numpy's norm and quaternion angle."""
    return not (
        np.linalg.norm(a[:3] - b[:3]) < min_change_m
        and quaternion_distance(a[3:], b[3:]) < min_change_rad
    )


class ObjectSymmetries:
    """The symmetric equivalent of an object's measured pose that the policy is adapted to.

    A cube tipped onto another face is re-grasped top-down, not from the side its tipped frame
    would ask for: the equivalent whose orientation is nearest the demonstration's is used
    (:func:`emp_core.geometry.symmetry.canonical_pose`). Within ``hysteresis`` [rad] the
    equivalent chosen for the previous pose is kept, so an object half-way between two
    equivalents does not flip between them -- and re-morph -- at every measurement.

    The groups are the task's (:attr:`emp_core.tasks.task.Task.symmetries`, recorded by the
    learner), overridden per object by ``spec`` (the policy node's ``object_symmetries``):
    ``"cube_a:z4"`` replaces the task's group, ``"cube_a:none"`` turns the mapping off.

    Parameters
    ----------
    spec : str
        ``"name:group, ..."`` (e.g. ``"cube_a:cube"``; groups of :mod:`emp_core.geometry.symmetry`).
    object_names : sequence of str
        The task's objects; ``spec`` may name only these.
    references : mapping str -> (7,)
        The demonstration's object poses (of every object with a group).
    hysteresis : float
        [rad], >= 0.
    task_groups : mapping str -> str, optional
        The task's symmetry groups (default: none).
    """

    def __init__(
        self,
        spec: str,
        object_names: Sequence[str],
        references: Mapping[str, NDArray[np.float64]],
        hysteresis: float,
        task_groups: Mapping[str, str] | None = None,
    ) -> None:
        override = parse_symmetries(spec)
        names = list(object_names)
        unknown = sorted(n for n in override if n not in names)
        if unknown:
            raise InvalidInputError(
                f"object_symmetries names {unknown}, which the task does not use; "
                f"its objects: {names}"
            )
        groups = {**parse_symmetries(task_groups), **override}
        self.groups = {n: g for n, g in groups.items() if g != "none"}
        self._refs = {n: np.array(references[n]) for n in self.groups}
        self.hysteresis = float(hysteresis)
        if not (np.isfinite(self.hysteresis) and self.hysteresis >= 0):
            raise InvalidInputError(f"symmetry_hysteresis must be >= 0 [rad], got {self.hysteresis}")
        self._last: dict[str, NDArray[np.float64]] = {}

    def map(self, name: str, pose: NDArray[np.float64]) -> tuple[NDArray[np.float64], bool]:
        """(pose to adapt to (7,), whether it differs from ``pose``) for object ``name``."""
        group = self.groups.get(name)
        if group is None:
            return pose, False
        out = canonical_pose(
            pose, self._refs[name], group, previous=self._last.get(name), hysteresis=self.hysteresis
        )
        self._last[name] = out
        return out, bool(quaternion_distance(out[3:], pose[3:]) > 1e-6)

"""Scripted demonstrator: a tagged handheld "demonstration gripper" moved through via-points.

The paper records demonstrations with a handheld (UMI-style) gripper carrying a tag cube,
seen by a camera. This module provides the simulated counterpart (ROS-free):

* :class:`ScriptedDemonstrator` -- a human-like TCP trajectory through task via-points,
  precomputed from a :class:`~sim.scene_model.DemonstrationSpec`: minimum-jerk moves (quintic
  Hermite segments: the hand stops where it holds or works the gripper, and passes through the
  other via-points without stopping) with a curved (bulging) path, slow drift while moving,
  physiological tremor all the time, via-point placement and timing errors (all seeded),
  and gripper open/close events (width ramps).
* :class:`DemonstrationPlayer` -- plays a demonstrator in a :class:`~sim.robot.FrankaSim`:
  waiting -> running -> done; on a closing event it picks up the nearest object within
  ``grasp_radius`` of the TCP, on an opening event it lets go.

The gripper's visual model is :class:`sim.demo_gripper.DemoGripperBody`; the description of a
demonstration (:class:`DemoNoise`, :class:`ViaPoint`, :class:`DemonstrationSpec`,
:class:`DemoGripperSpec`) lives in :mod:`sim.scene_model` and is re-exported here; a scene
file's ``demo_gripper`` entry is parsed by :func:`sim.scene.demo_gripper_from_dict`.

Frames: every pose is (7,) = (x, y, z, qx, qy, qz, qw) [m], scalar-last quaternion, in
``fr3_link0`` unless a via-point names an object frame (then its pose is expressed in that
object's frame at the object's *initial* scene pose). The TCP frame is the Franka hand's
convention: ``z`` the approach direction (out between the fingertips), ``y`` the finger
closing axis.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.data.synthetic import minimum_jerk
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.poses import compose_poses, relative_pose
from emp_core.geometry.rotations import (
    check_pose,
    quat_multiply,
    quaternion_from_rotvec,
    slerp,
)
from emp_core.robot.fr3 import BASE_FRAME

from .scene_model import (
    MAX_DEMO_GRIPPER_WIDTH,
    START_MODES,
    DemoGripperSpec,
    DemoNoise,
    DemonstrationSpec,
    ViaPoint,
)

__all__ = [
    "DemoNoise",
    "ViaPoint",
    "DemonstrationSpec",
    "DemoGripperSpec",
    "GripperEvent",
    "ScriptedDemonstrator",
    "DemonstrationPlayer",
    "START_MODES",
    "MAX_DEMO_GRIPPER_WIDTH",
]


@dataclass(frozen=True)
class GripperEvent:
    """A gripper width ramp: ``from_width`` -> ``to_width`` [m] from ``t_start`` to ``t_end`` [s].

    Times are script times (0 = start of the script).
    """

    t_start: float
    t_end: float
    from_width: float
    to_width: float

    @property
    def closing(self) -> bool:
        return self.to_width < self.from_width


def _band_noise(
    rng: np.random.Generator,
    t: NDArray[np.float64],
    std: float,
    f_lo: float,
    f_hi: float,
    n_terms: int = 4,
) -> NDArray[np.float64]:
    """(len(t), 3) smooth noise: per axis, sinusoids in [f_lo, f_hi] Hz with total std ``std``."""
    out = np.zeros((t.size, 3))
    if std <= 0.0:
        return out
    amp = std * math.sqrt(2.0 / n_terms)  # each sinusoid has variance amp^2 / 2
    for axis in range(3):
        f = rng.uniform(f_lo, f_hi, n_terms)
        ph = rng.uniform(0.0, 2.0 * math.pi, n_terms)
        out[:, axis] = amp * np.sin(2.0 * math.pi * f[None, :] * t[:, None] + ph[None, :]).sum(
            axis=1
        )
    return out


def _via_point_velocities(
    X: NDArray[np.float64], via_points: tuple[ViaPoint, ...], durations: list[float]
) -> NDArray[np.float64]:
    """(n, 3) TCP velocities [m/s] at the via-points: zero at the ends, where the hand holds
    or the gripper acts; elsewhere the hand passes through without stopping, heading for the
    next via-point: the velocity of the chord between its neighbours (non-uniform
    Catmull-Rom) projected on the direction of the next move (so it never overshoots sideways
    into the next move, e.g. when it turns down into a slot)."""
    n = X.shape[0]
    out = np.zeros((n, 3))
    for i in range(1, n - 1):
        v = via_points[i]
        if v.hold_s > 0.0 or v.gripper_width is not None:
            continue
        chord = (X[i + 1] - X[i - 1]) / (durations[i] + durations[i + 1])
        nxt = X[i + 1] - X[i]
        norm = float(np.linalg.norm(nxt))
        if norm > 1e-9:
            u = nxt / norm
            out[i] = max(0.0, float(np.dot(chord, u))) * u
    return out


def _quintic_hermite(
    p0: NDArray[np.float64],
    m0: NDArray[np.float64],
    p1: NDArray[np.float64],
    m1: NDArray[np.float64],
    tau: NDArray[np.float64],
) -> NDArray[np.float64]:
    """(len(tau), 3) quintic Hermite curve on tau in [0, 1]: positions p0, p1, derivatives
    (d/dtau) m0, m1, zero second derivatives at both ends (minimum jerk when m0 = m1 = 0)."""
    t2, t3 = tau**2, tau**3
    t4, t5 = t2 * t2, t2 * t3
    h0 = 1.0 - 10.0 * t3 + 15.0 * t4 - 6.0 * t5
    h1 = tau - 6.0 * t3 + 8.0 * t4 - 3.0 * t5
    h3 = 10.0 * t3 - 15.0 * t4 + 6.0 * t5
    h4 = -4.0 * t3 + 7.0 * t4 - 3.0 * t5
    return h0[:, None] * p0 + h1[:, None] * m0 + h3[:, None] * p1 + h4[:, None] * m1


def _perpendicular(rng: np.random.Generator, d: NDArray[np.float64]) -> NDArray[np.float64]:
    n = np.linalg.norm(d)
    v = rng.normal(size=3)
    if n > 1e-9:
        u = d / n
        v = v - np.dot(v, u) * u
    nv = np.linalg.norm(v)
    return v / nv if nv > 1e-12 else np.zeros(3)

class ScriptedDemonstrator:
    """A precomputed human-like TCP trajectory and gripper width (see the module docstring).

    Parameters
    ----------
    spec : DemonstrationSpec
    frames : mapping name -> (7,)
        ``object2base`` of every object a via-point refers to (the scene's initial poses).
    initial_width : float
        Gripper width [m] when the script starts.

    Attributes
    ----------
    t : (M,) script time [s], uniform at ``spec.rate_hz``, from 0 to :attr:`duration_s`.
    tcp_poses : (M, 7) TCP poses in ``fr3_link0`` (sign-continuous quaternions).
    widths : (M,) gripper width [m].
    via_point_poses : (n, 7) where each via-point was actually placed (``fr3_link0``).
    arrival_times : (n,) [s] when each via-point is reached (the first: 0).
    events : tuple of GripperEvent
    """

    def __init__(
        self,
        spec: DemonstrationSpec,
        frames: Mapping[str, npt.ArrayLike] | None = None,
        initial_width: float = 0.08,
    ) -> None:
        if not isinstance(spec, DemonstrationSpec):
            raise InvalidInputError(f"Expected a DemonstrationSpec, got {type(spec).__name__}")
        frames = dict(frames or {})
        missing = [f for f in spec.frames if f not in frames]
        if missing:
            raise InvalidInputError(
                f"demonstration via-points refer to unknown frames {missing}; "
                f"known: {[BASE_FRAME, *frames]}"
            )
        self.spec = spec
        noise = spec.noise
        rng = np.random.default_rng(spec.seed)
        # ---- via-points in the base frame, with placement errors
        vps = []
        for v in spec.via_points:
            pose = (
                np.array(v.pose)
                if v.frame == BASE_FRAME
                else compose_poses(check_pose(frames[v.frame]), v.pose)
            )
            pose[:3] += rng.normal(0.0, noise.placement_m, 3)
            pose[3:] = quat_multiply(
                quaternion_from_rotvec(rng.normal(0.0, noise.placement_rad, 3)), pose[3:]
            )
            vps.append(pose)
        V = np.array(vps)
        for i in range(1, len(V)):
            if np.dot(V[i - 1, 3:], V[i, 3:]) < 0.0:
                V[i, 3:] = -V[i, 3:]
        # ---- timeline
        durations = [0.0] + [
            v.duration_s * (1.0 + noise.timing * rng.uniform(-1.0, 1.0))
            for v in spec.via_points[1:]
        ]
        arrivals, t_now = [], 0.0
        for v, d in zip(spec.via_points, durations, strict=True):
            t_now += d
            arrivals.append(t_now)
            t_now += v.hold_s
        total = t_now
        dt = 1.0 / spec.rate_hz
        M = int(math.ceil(total / dt - 1e-9)) + 1
        t = np.arange(M) * dt
        P = np.empty((M, 3))
        Q = np.empty((M, 4))
        env = np.zeros(M)  # 1 in the middle of moves, 0 on via-points and holds
        P[:] = V[0, :3]
        Q[:] = V[0, 3:]
        vel = _via_point_velocities(V[:, :3], spec.via_points, durations)
        for i in range(1, len(V)):
            t0, t1 = arrivals[i] - durations[i], arrivals[i]
            # the last via-point holds to the last sample, which can lie up to dt past total
            t_end = arrivals[i + 1] - durations[i + 1] if i + 1 < len(V) else float(t[-1])
            mv = (t >= t0) & (t < t1)
            tau = (t[mv] - t0) / (t1 - t0)
            s = minimum_jerk(tau)
            bow = 16.0 * s**2 * (1.0 - s) ** 2
            d = V[i, :3] - V[i - 1, :3]
            # a longer reach bows more: full bulge_m from 0.3 m on
            scale = min(1.0, float(np.linalg.norm(d)) / 0.3)
            bulge = noise.bulge_m * scale * rng.uniform(0.3, 1.0) * _perpendicular(rng, d)
            T = t1 - t0
            P[mv] = (
                _quintic_hermite(V[i - 1, :3], vel[i - 1] * T, V[i, :3], vel[i] * T, tau)
                + bow[:, None] * bulge[None, :]
            )
            Q[mv] = slerp(V[i - 1, 3:], V[i, 3:], s)
            env[mv] = bow
            hold = (t >= t1) & (t <= t_end + 0.5 * dt)
            P[hold] = V[i, :3]
            Q[hold] = V[i, 3:]
        drift = _band_noise(rng, t, noise.drift_m, 0.3, 1.5) * env[:, None]
        drift_r = _band_noise(rng, t, noise.drift_rad, 0.3, 1.5) * env[:, None]
        tremor = _band_noise(rng, t, noise.tremor_m, 6.0, 12.0)
        tremor_r = _band_noise(rng, t, noise.tremor_rad, 6.0, 12.0)
        P = P + drift + tremor
        Q = quat_multiply(quaternion_from_rotvec(drift_r + tremor_r), Q)
        for i in range(1, M):
            if np.dot(Q[i - 1], Q[i]) < 0.0:
                Q[i] = -Q[i]
        # ---- gripper width
        widths = np.full(M, float(initial_width))
        events = []
        w_now = float(initial_width)
        for v, t_arr in zip(spec.via_points, arrivals, strict=True):
            if v.gripper_width is None or abs(v.gripper_width - w_now) < 1e-12:
                continue
            ts = t_arr + v.gripper_at_s
            te = ts + abs(v.gripper_width - w_now) / spec.gripper_speed
            events.append(GripperEvent(ts, te, w_now, float(v.gripper_width)))
            ramp = np.clip((t - ts) / (te - ts), 0.0, 1.0)
            after = t >= ts
            widths[after] = w_now + ramp[after] * (v.gripper_width - w_now)
            w_now = float(v.gripper_width)
        self.t = t
        self.tcp_poses = np.hstack([P, Q])
        self.widths = widths
        self.via_point_poses = V
        self.arrival_times = np.array(arrivals)
        self.events = tuple(events)
        self.duration_s = float(t[-1])
        self._dt = dt
        for a in (self.t, self.tcp_poses, self.widths, self.via_point_poses, self.arrival_times):
            a.setflags(write=False)

    def state(self, t: float) -> tuple[NDArray[np.float64], float]:
        """(TCP pose (7,) in ``fr3_link0``, width [m]) at script time ``t`` [s] (clamped).

        Linear interpolation between the precomputed samples (normalised quaternion lerp).
        """
        x = min(max(float(t), 0.0), self.duration_s) / self._dt
        i = min(int(x), self.t.size - 2) if self.t.size > 1 else 0
        a = x - i if self.t.size > 1 else 0.0
        if self.t.size == 1:
            return self.tcp_poses[0].copy(), float(self.widths[0])
        p = (1.0 - a) * self.tcp_poses[i] + a * self.tcp_poses[i + 1]
        p[3:] /= np.linalg.norm(p[3:])
        return p, float((1.0 - a) * self.widths[i] + a * self.widths[i + 1])


# ============================================================================ player


class DemonstrationPlayer:
    """Plays a :class:`ScriptedDemonstrator` in a :class:`~sim.robot.FrankaSim` on simulated time.

    States: ``"waiting"`` (the gripper rests at the script's start pose) -> ``"running"``
    (after :meth:`start`, or automatically ``start_delay_s`` into the simulation with
    ``start: auto``) -> ``"done"`` (the script ended; the gripper stays at its last pose).
    Closing events pick up the nearest object whose frame lies within ``grasp_radius`` of
    the TCP when the closing ramp ends; opening events let it go when they begin.
    """

    def __init__(self, sim, demonstrator: ScriptedDemonstrator) -> None:
        self.sim = sim
        self.demo = demonstrator
        self.state = "waiting"
        self.t_start: float | None = None
        self._next_event = 0
        self._grasp_pending: GripperEvent | None = None
        pose, width = demonstrator.state(0.0)
        sim.set_demo_gripper(pose, width)

    def start(self, t_sim: float) -> bool:
        """Start the script at simulated time ``t_sim`` [s]; False if it already started."""
        if self.state != "waiting":
            return False
        self.t_start = float(t_sim)
        self.state = "running"
        return True

    def update(self, t_sim: float) -> None:
        """Advance to simulated time ``t_sim`` [s]: gripper pose, width, grasp and release."""
        if self.state == "waiting":
            spec = self.demo.spec
            if spec.start == "auto" and t_sim >= spec.start_delay_s:
                self.start(t_sim)
            else:
                return
        if self.state == "done":
            return
        s = t_sim - self.t_start
        pose, width = self.demo.state(s)
        events = self.demo.events
        while self._next_event < len(events) and s >= events[self._next_event].t_start:
            ev = events[self._next_event]
            self._next_event += 1
            if ev.closing:
                self._grasp_pending = ev
            else:
                self._grasp_pending = None
                self.sim.release_object()
        if self._grasp_pending is not None and s >= self._grasp_pending.t_end:
            self._grasp_pending = None
            self._grasp(pose)
        self.sim.set_demo_gripper(pose, width)
        if s >= self.demo.duration_s:
            self.state = "done"

    def _grasp(self, tcp_pose: NDArray[np.float64]) -> None:
        sim = self.sim
        best, best_d = None, self.demo.spec.grasp_radius
        for name in sim.object_names:
            if sim.scene.object(name).is_static:
                continue  # fixed in the world: cannot be picked up
            d = float(np.linalg.norm(sim.object_pose(name)[:3] - tcp_pose[:3]))
            if d <= best_d:
                best, best_d = name, d
        if best is not None:
            sim.hold_object(best, relative_pose(sim.object_pose(best), tcp_pose))

"""Scripted demonstrator: a tagged handheld "demonstration gripper" moved through via-points.

The paper records demonstrations with a handheld (UMI-style) gripper carrying a tag cube,
seen by a camera. This module provides the simulated counterpart (ROS-free):

* :class:`DemoGripperBody` -- the gripper's visual model in a PyBullet client: a tag cube
  (the tags of a :class:`~emp_perception.bodies.TagBody`, body frame = cube centre), a palm,
  a pistol grip and two fingers whose opening follows the gripper width. Visual only (no
  mass, no collision): it never pushes anything; objects it "grasps" are carried
  kinematically by the simulator (:meth:`sim.robot.FrankaSim.hold_object`).
* :class:`ScriptedDemonstrator` -- a human-like TCP trajectory through task via-points,
  precomputed from a :class:`DemonstrationSpec`: minimum-jerk moves (quintic Hermite
  segments: the hand stops where it holds or works the gripper, and passes through the
  other via-points without stopping) with a curved (bulging) path, slow drift while moving,
  physiological tremor all the time, via-point placement and timing errors (all seeded),
  and gripper open/close events (width ramps).
* :class:`DemonstrationPlayer` -- plays a demonstrator in a :class:`~sim.robot.FrankaSim`:
  waiting -> running -> done; on a closing event it picks up the nearest object within
  ``grasp_radius`` of the TCP, on an opening event it lets go.

Frames: every pose is (7,) = (x, y, z, qx, qy, qz, qw) [m], scalar-last quaternion, in
``fr3_link0`` unless a via-point names an object frame (then its pose is expressed in that
object's frame at the object's *initial* scene pose). The TCP frame is the Franka hand's
convention: ``z`` the approach direction (out between the fingertips), ``y`` the finger
closing axis. ``tcp2body`` is the TCP frame in the tag-cube frame (default
:data:`emp_perception.extract.DEFAULT_TCP2GRIPPER`: the cube 0.11 m behind the TCP, its
``+z`` face pointing away from the fingers, turned by 45 deg about the approach axis).

Scene file entry (``demo_gripper`` in a scene YAML, see :mod:`sim.scene`)::

    tags: ../tags.yaml                 # the tag config (required with a demo gripper)
    demo_gripper:
      tag_body: demo_gripper           # body of the tag config drawn on the cube
      tcp2body: [0, 0, -0.11, 0.92388, 0.38268, 0, 0]  # optional (default shown)
      pose: [0.5, 0.2, 0.3, 1, 0, 0, 0]    # TCP pose at rest (before/without a script)
      width: 0.08                      # opening at rest [m]
      demonstration:                   # optional scripted demonstration
        start: trigger                 # trigger (sim/demonstrator/start) | auto
        start_delay_s: 0.5             # auto: sim time before the script starts [s]
        seed: 0
        gripper_speed: 0.1             # width rate [m/s]
        grasp_radius: 0.15             # closing picks up the nearest object within [m]
        noise: {tremor_m: 0.0004, tremor_rad: 0.002, drift_m: 0.002, drift_rad: 0.01,
                bulge_m: 0.02, placement_m: 0.002, placement_rad: 0.01, timing: 0.1}
        via_points:                    # the first one is where the script starts
          - {frame: book, pose: [...], hold_s: 1.0, gripper_width: 0.03, gripper_at_s: 0.3}
          - {pose: [...], duration_s: 1.2}
          - {frame: rack, pose: [...], duration_s: 1.5, hold_s: 1.0,
             gripper_width: 0.08, gripper_at_s: 0.6}

``duration_s`` is the travel time from the previous via-point (ignored for the first),
``hold_s`` the still time after arriving, ``gripper_width`` a width [m] to move to
``gripper_at_s`` after arriving (within the hold).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import (
    check_pose,
    quat_conjugate,
    quat_multiply,
    quaternion_from_rotvec,
    rotvec_from_quaternion,
)
from emp_core.tasks.task import compose_poses
from emp_perception.extract import DEFAULT_TCP2GRIPPER

__all__ = [
    "DemoNoise",
    "ViaPoint",
    "DemonstrationSpec",
    "DemoGripperSpec",
    "GripperEvent",
    "ScriptedDemonstrator",
    "DemoGripperBody",
    "DemonstrationPlayer",
    "demo_gripper_from_dict",
    "START_MODES",
    "MAX_DEMO_GRIPPER_WIDTH",
]

START_MODES = ("trigger", "auto")
MAX_DEMO_GRIPPER_WIDTH = 0.1  # [m]
BASE_FRAME = "fr3_link0"


def _err(where: str, what: str) -> InvalidInputError:
    # SceneError is a subclass of InvalidInputError; imported lazily (sim.scene imports us).
    from .scene import SceneError

    return SceneError(f"{where}: {what}")


def _num(value: Any, where: str, lo: float = 0.0, hi: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise _err(where, f"expected a finite number, got {value!r}")
    v = float(value)
    if not lo <= v <= hi:
        raise _err(where, f"expected a number in [{lo}, {hi}], got {value!r}")
    return v


def _pose(value: Any, where: str) -> NDArray[np.float64]:
    try:
        p = check_pose(value, name=where)
    except InvalidInputError as exc:
        raise _err(where, str(exc)) from exc
    p.setflags(write=False)
    return p


@dataclass(frozen=True)
class DemoNoise:
    """Human-like deviations of a scripted demonstration (standard deviations unless noted).

    Attributes
    ----------
    tremor_m, tremor_rad : float
        Physiological tremor (6-12 Hz), always on [m], [rad].
    drift_m, drift_rad : float
        Slow wander (0.3-1.5 Hz) while moving, vanishing at via-points [m], [rad].
    bulge_m : float
        Largest sideways bow of a move's path (a human's curved reach), drawn in
        [0.3, 1] x ``bulge_m`` [m] for moves of 0.3 m or more, proportionally less for shorter ones.
    placement_m, placement_rad : float
        Error of each via-point's actual placement [m], [rad] (part of the truth: the
        demonstration really ends there).
    timing : float
        Relative variation of each move's duration (uniform in ``1 +- timing``).
    """

    tremor_m: float = 0.0004
    tremor_rad: float = 0.002
    drift_m: float = 0.002
    drift_rad: float = 0.01
    bulge_m: float = 0.02
    placement_m: float = 0.002
    placement_rad: float = 0.01
    timing: float = 0.1

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            object.__setattr__(self, name, _num(getattr(self, name), f"noise {name}", 0.0, 1.0))

    @classmethod
    def none(cls) -> DemoNoise:
        """No noise at all (the script's exact via-points and timing)."""
        return cls(**{name: 0.0 for name in cls.__dataclass_fields__})


@dataclass(frozen=True)
class ViaPoint:
    """One via-point of a scripted demonstration (see the module docstring).

    Attributes
    ----------
    pose : (7,) TCP pose in ``frame``.
    frame : str
        ``fr3_link0`` or the name of a scene object (its initial pose).
    duration_s : float
        Travel time from the previous via-point [s] (> 0 except for the first).
    hold_s : float
        Still time after arriving [s].
    gripper_width : float or None
        Width [m] to move the gripper to during the hold.
    gripper_at_s : float
        When, after arriving [s].
    """

    pose: NDArray[np.float64]
    frame: str = BASE_FRAME
    duration_s: float = 1.0
    hold_s: float = 0.0
    gripper_width: float | None = None
    gripper_at_s: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "pose", _pose(self.pose, "via-point pose"))
        if not isinstance(self.frame, str) or not self.frame:
            raise _err("via-point frame", f"expected a frame name, got {self.frame!r}")
        object.__setattr__(
            self, "duration_s", _num(self.duration_s, "via-point duration_s", 0.0, 600.0)
        )
        object.__setattr__(self, "hold_s", _num(self.hold_s, "via-point hold_s", 0.0, 600.0))
        object.__setattr__(
            self, "gripper_at_s", _num(self.gripper_at_s, "via-point gripper_at_s", 0.0, 600.0)
        )
        if self.gripper_width is not None:
            object.__setattr__(
                self,
                "gripper_width",
                _num(self.gripper_width, "via-point gripper_width", 0.0, MAX_DEMO_GRIPPER_WIDTH),
            )


@dataclass(frozen=True)
class DemonstrationSpec:
    """A scripted demonstration: via-points, noise, start mode (see the module docstring)."""

    via_points: tuple[ViaPoint, ...]
    noise: DemoNoise = field(default_factory=DemoNoise)
    seed: int = 0
    start: str = "trigger"
    start_delay_s: float = 0.5
    gripper_speed: float = 0.1
    grasp_radius: float = 0.15
    rate_hz: float = 500.0

    def __post_init__(self) -> None:
        vps = tuple(self.via_points)
        if len(vps) < 2 or not all(isinstance(v, ViaPoint) for v in vps):
            raise _err("demonstration", "needs at least two via_points")
        for i, v in enumerate(vps[1:], start=1):
            if v.duration_s <= 0.0:
                raise _err(f"demonstration via_points[{i}]", "duration_s must be > 0")
        object.__setattr__(self, "via_points", vps)
        if self.start not in START_MODES:
            raise _err("demonstration start", f"expected one of {START_MODES}, got {self.start!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise _err("demonstration seed", f"expected an integer, got {self.seed!r}")
        object.__setattr__(
            self,
            "start_delay_s",
            _num(self.start_delay_s, "demonstration start_delay_s", 0.0, 3600.0),
        )
        object.__setattr__(
            self,
            "gripper_speed",
            _num(self.gripper_speed, "demonstration gripper_speed", 1e-3, 10.0),
        )
        object.__setattr__(
            self, "grasp_radius", _num(self.grasp_radius, "demonstration grasp_radius", 0.0, 10.0)
        )
        object.__setattr__(
            self, "rate_hz", _num(self.rate_hz, "demonstration rate_hz", 10.0, 10000.0)
        )

    @property
    def frames(self) -> tuple[str, ...]:
        """Object frames the via-points refer to (without ``fr3_link0``)."""
        return tuple(dict.fromkeys(v.frame for v in self.via_points if v.frame != BASE_FRAME))


@dataclass(frozen=True)
class DemoGripperSpec:
    """The demonstration gripper of a scene.

    Attributes
    ----------
    tag_body : str
        Body of the scene's tag config drawn on the cube.
    tcp2body : (7,)
        TCP frame in the tag-cube (body) frame.
    pose : (7,)
        TCP pose at rest in ``fr3_link0``.
    width : float
        Opening at rest [m].
    demonstration : DemonstrationSpec or None
    """

    tag_body: str = "demo_gripper"
    tcp2body: NDArray[np.float64] = field(default_factory=lambda: np.array(DEFAULT_TCP2GRIPPER))
    pose: NDArray[np.float64] = field(
        default_factory=lambda: np.array([0.5, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0])
    )
    width: float = 0.08
    demonstration: DemonstrationSpec | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.tag_body, str) or not self.tag_body:
            raise _err("demo_gripper tag_body", f"expected a tag body name, got {self.tag_body!r}")
        object.__setattr__(self, "tcp2body", _pose(self.tcp2body, "demo_gripper tcp2body"))
        object.__setattr__(self, "pose", _pose(self.pose, "demo_gripper pose"))
        object.__setattr__(
            self, "width", _num(self.width, "demo_gripper width", 0.0, MAX_DEMO_GRIPPER_WIDTH)
        )
        if self.demonstration is not None and not isinstance(self.demonstration, DemonstrationSpec):
            raise _err("demo_gripper demonstration", "expected a DemonstrationSpec")


def _check_keys(d: Any, allowed: set[str], where: str) -> None:
    if not isinstance(d, dict):
        raise _err(where, f"expected a mapping, got {type(d).__name__}")
    unknown = sorted(set(d) - allowed)
    if unknown:
        raise _err(where, f"unknown keys {unknown}; allowed: {sorted(allowed)}")


def demo_gripper_from_dict(d: Any, where: str = "demo_gripper") -> DemoGripperSpec:
    """Parse the ``demo_gripper`` entry of a scene file (raises SceneError saying where)."""
    _check_keys(d, {"tag_body", "tcp2body", "pose", "width", "demonstration"}, where)
    demo = None
    if d.get("demonstration") is not None:
        dd = d["demonstration"]
        w = f"{where} demonstration"
        _check_keys(
            dd,
            {
                "start",
                "start_delay_s",
                "seed",
                "gripper_speed",
                "grasp_radius",
                "rate_hz",
                "noise",
                "via_points",
            },
            w,
        )
        noise_d = dd.get("noise") or {}
        _check_keys(noise_d, set(DemoNoise.__dataclass_fields__), f"{w} noise")
        raw = dd.get("via_points")
        if not isinstance(raw, list):
            raise _err(w, "needs a list 'via_points'")
        vps = []
        for i, v in enumerate(raw):
            vw = f"{w} via_points[{i}]"
            _check_keys(
                v, {"pose", "frame", "duration_s", "hold_s", "gripper_width", "gripper_at_s"}, vw
            )
            if "pose" not in v:
                raise _err(vw, "missing 'pose'")
            try:
                vps.append(
                    ViaPoint(
                        pose=v["pose"],
                        frame=v.get("frame", BASE_FRAME),
                        duration_s=v.get("duration_s", 1.0),
                        hold_s=v.get("hold_s", 0.0),
                        gripper_width=v.get("gripper_width"),
                        gripper_at_s=v.get("gripper_at_s", 0.0),
                    )
                )
            except InvalidInputError as exc:
                raise _err(vw, str(exc)) from exc
        kwargs = {
            k: dd[k]
            for k in ("start", "start_delay_s", "seed", "gripper_speed", "grasp_radius", "rate_hz")
            if k in dd
        }
        demo = DemonstrationSpec(via_points=tuple(vps), noise=DemoNoise(**noise_d), **kwargs)
    kwargs = {k: d[k] for k in ("tag_body", "tcp2body", "pose", "width") if k in d}
    return DemoGripperSpec(demonstration=demo, **kwargs)


# ============================================================================ trajectory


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


def _min_jerk(tau: NDArray[np.float64]) -> NDArray[np.float64]:
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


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


def _slerp(
    q0: NDArray[np.float64], q1: NDArray[np.float64], s: NDArray[np.float64]
) -> NDArray[np.float64]:
    if np.dot(q0, q1) < 0.0:
        q1 = -q1
    rel = rotvec_from_quaternion(quat_multiply(quat_conjugate(q0), q1))
    return quat_multiply(
        np.broadcast_to(q0, (s.size, 4)), quaternion_from_rotvec(s[:, None] * rel[None, :])
    )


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
            s = _min_jerk(tau)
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
            Q[mv] = _slerp(V[i - 1, 3:], V[i, 3:], s)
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


# ============================================================================ PyBullet body


class DemoGripperBody:
    """Visual model of the demonstration gripper in a PyBullet client (see the module docstring).

    Parameters
    ----------
    client : int
        PyBullet physics client id.
    tag_body : TagBody
        Tags on the cube (``tag2body`` about the cube centre).
    tcp2body : (7,)
        TCP frame in the cube frame.
    cube_rgba, grip_rgba : (4,)
        Colours.
    tag_kwargs
        Passed to :func:`sim.tags.attach_tags`.
    """

    FINGER_LENGTH = 0.05  # [m] along the TCP z, fingertips 5 mm beyond the TCP
    FINGER_SIZE = (0.018, 0.008)  # [m] along TCP x, along TCP y (thickness)
    PALM_SIZE = (0.03, 0.11, 0.025)  # [m] TCP x, y, z

    def __init__(
        self,
        client: int,
        tag_body,
        tcp2body: npt.ArrayLike = DEFAULT_TCP2GRIPPER,
        *,
        cube_rgba=(0.25, 0.25, 0.28, 1.0),
        grip_rgba=(0.15, 0.15, 0.15, 1.0),
        **tag_kwargs,
    ) -> None:
        import pybullet as pb

        from .tags import attach_tags

        self._pb = pb
        self.client = client
        self.tcp2body = check_pose(tcp2body, name="tcp2body")
        self.tcp2body.setflags(write=False)
        from emp_core.tasks.task import relative_pose

        self.body2tcp = relative_pose(np.array([0, 0, 0, 0, 0, 0, 1.0]), self.tcp2body)
        # cube half size: tags sit 0.5 mm outside the cube's faces
        half = min(float(np.max(np.abs(t.tag2body[:3, 3]))) for t in tag_body.tags) - 0.0005
        if not 0.005 < half < 0.5:
            raise InvalidInputError(
                f"tag body {tag_body.name!r}: cannot infer a cube size from its tag offsets"
            )
        self.cube_half = half
        c = client
        far = [0.0, 0.0, -10.0]
        # cube + palm + grip in the cube (body) frame; palm and grip placed through body2tcp
        palm_z_tcp = -self.FINGER_LENGTH + 0.005 - 0.5 * self.PALM_SIZE[2]
        palm_in_body = compose_poses(self.tcp2body, np.array([0.0, 0.0, palm_z_tcp, 0, 0, 0, 1.0]))
        grip_in_body = compose_poses(
            self.tcp2body,
            np.array([-0.06, 0.0, palm_z_tcp - 0.01, 0.0, math.sin(-0.35), 0.0, math.cos(-0.35)]),
        )
        vis = pb.createVisualShapeArray(
            [pb.GEOM_BOX] * 3,
            halfExtents=[[half] * 3, [0.5 * v for v in self.PALM_SIZE], [0.06, 0.014, 0.012]],
            visualFramePositions=[[0, 0, 0], palm_in_body[:3].tolist(), grip_in_body[:3].tolist()],
            visualFrameOrientations=[
                [0, 0, 0, 1],
                palm_in_body[3:].tolist(),
                grip_in_body[3:].tolist(),
            ],
            rgbaColors=[list(cube_rgba), list(grip_rgba), list(grip_rgba)],
            physicsClientId=c,
        )
        self.body_id = pb.createMultiBody(0.0, -1, vis, basePosition=far, physicsClientId=c)
        fvis = pb.createVisualShape(
            pb.GEOM_BOX,
            halfExtents=[
                0.5 * self.FINGER_SIZE[0],
                0.5 * self.FINGER_SIZE[1],
                0.5 * self.FINGER_LENGTH,
            ],
            rgbaColor=list(grip_rgba),
            physicsClientId=c,
        )
        self.finger_ids = [
            pb.createMultiBody(0.0, -1, fvis, basePosition=far, physicsClientId=c) for _ in range(2)
        ]
        self.tags = attach_tags(c, self.body_id, tag_body.tags, **tag_kwargs)
        self.tcp_pose = np.array([0.0, 0.0, -10.0, 0.0, 0.0, 0.0, 1.0])
        self.width = 0.0
        self._dirty = True

    def set_state(self, tcp_pose: npt.ArrayLike, width: float) -> None:
        """Set the TCP pose (7,) in the world and the width [m]; applied lazily by :meth:`apply`."""
        self.tcp_pose = np.array(tcp_pose, dtype=float)
        self.width = float(width)
        self._dirty = True

    def body_pose(self) -> NDArray[np.float64]:
        """(7,) cube (tag body) frame in the world, for the current state."""
        return compose_poses(self.tcp_pose, self.body2tcp)

    def apply(self) -> None:
        """Move the PyBullet bodies and tag plates to the current state (call before rendering)."""
        if not self._dirty:
            return
        pb, c = self._pb, self.client
        body = self.body_pose()
        pb.resetBasePositionAndOrientation(
            self.body_id, body[:3].tolist(), body[3:].tolist(), physicsClientId=c
        )
        for sign, fid in zip((1.0, -1.0), self.finger_ids, strict=True):
            y = sign * (0.5 * self.width + 0.5 * self.FINGER_SIZE[1])
            f = compose_poses(
                self.tcp_pose, np.array([0.0, y, 0.005 - 0.5 * self.FINGER_LENGTH, 0, 0, 0, 1.0])
            )
            pb.resetBasePositionAndOrientation(
                fid, f[:3].tolist(), f[3:].tolist(), physicsClientId=c
            )
        self.tags.sync()
        self._dirty = False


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
        from emp_core.tasks.task import relative_pose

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

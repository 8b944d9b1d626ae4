"""Built-in generated demonstrations (for an installed package without the data sets).

:func:`generate_demo` produces one human-like SE(3) end-effector demonstration in the base
frame ``fr3_link0`` of a Franka arm, sampled at ``dt``, with positions [m] and unit
quaternions (x, y, z, w) (sign-continuous, final quaternion with w >= 0).

``kind="book_placing"`` (4.6 s, 461 samples at dt = 0.01)
    Start (0.45, -0.25, 0.35) with the gripper pointing down; a curved, lifted path
    (quintic Bezier, 0.56 m, zero curvature where it meets the approach) to a
    pre-placement point, then a straight 8 cm approach along +x (sliding the book into
    a shelf) to the target (0.55, 0.20, 0.20): 0.64 m in all. One minimum-jerk speed
    profile along the whole path (peak 0.29 m/s, like the recorded book-placing demos'
    0.27-0.31 m/s). The orientation turns 78 deg (75 deg about the vertical, then 25 deg
    of tilt about x), on its own minimum-jerk profile, finished when the approach
    starts. 0.2 s holds at both ends.
``kind="pouring"`` (6.9 s)
    Carry a bottle held from the side (gripper z along +x) from (0.45, -0.25, 0.25) to
    (0.55, 0.10, 0.32) on a lifted arc, tilt it 100 deg about the horizontal x axis
    (the gripper's approach axis) while easing 2 cm down, hold 0.5 s, and turn back upright
    while retreating 2 cm up and back; ends upright at (0.55, 0.08, 0.32). Path 0.46 m,
    peak speed 0.30 m/s, peak angular speed 1.8 rad/s.

Human-likeness: a smooth low-frequency wobble (random 0.3-1.5 Hz sinusoids, ~3 mm and
~1 deg, zero at the ends of the transport phase) plus white sensor noise (0.05 mm,
0.02 deg), both scaled by ``noise_scale`` and reproducible from ``seed``.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import (
    make_sign_continuous,
    quat_multiply,
    quaternion_from_rotvec,
    slerp,
)
from emp_core.robot.fr3 import BASE_FRAME

from .demonstration import Demonstration

__all__ = [
    "DEMO_KINDS", "along_polyline", "bezier", "generate_demo", "minimum_jerk", "spiral_path",
    "turn_away_carry",
]

DEMO_KINDS = ("book_placing", "pouring")

_HOLD_S = 0.2
_BOOK_T_MOVE = 4.2  # [s] transport + approach
_POUR_T_END = 6.5  # [s] end of the back-upright phase, from motion start
_DURATION = {"book_placing": 2 * _HOLD_S + _BOOK_T_MOVE, "pouring": 2 * _HOLD_S + _POUR_T_END}
_WOBBLE_POS_M = 3e-3
_WOBBLE_ROT_RAD = np.radians(1.0)
_SENSOR_POS_M = 5e-5
_SENSOR_ROT_RAD = np.radians(0.02)


def minimum_jerk(tau: NDArray[np.float64]) -> NDArray[np.float64]:
    """Minimum-jerk phase ``10 s^3 - 15 s^4 + 6 s^5`` of ``s = clip(tau, 0, 1)`` (same shape)."""
    s = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


def spiral_path(n: int = 500, dt: float = 0.01) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A 3-D spiral (0.3 m scale) that starts and ends at rest, ending at the origin.

    Returns positions (n, 3) [m] and their finite-difference velocities (n, 3) [m/s] for a
    sample period ``dt`` [s] (test and benchmark data for the clustering).
    """
    s = np.linspace(0.0, 1.0, n)
    ease = 3 * s**2 - 2 * s**3  # starts and ends at zero speed
    th = 1.5 * np.pi * ease
    r = 0.3 * (1.0 - 0.6 * ease)
    x = np.c_[r * np.cos(th), r * np.sin(th), 0.1 * ease]
    x = x - x[-1]
    return x, np.gradient(x, dt, axis=0)


def bezier(ctrl: npt.ArrayLike, u: npt.ArrayLike) -> NDArray[np.float64]:
    """Bezier curve (n, 3) at parameters ``u`` (n,) in [0, 1], of degree m - 1, from the
    control points ``ctrl`` (m, 3) [m] (Bernstein form)."""
    ctrl = np.asarray(ctrl, dtype=float)
    u = np.asarray(u, dtype=float)
    deg = ctrl.shape[0] - 1
    k = np.arange(deg + 1)
    binom = np.array([math.comb(deg, int(i)) for i in k], dtype=float)
    basis = binom * u[:, None] ** k * (1.0 - u[:, None]) ** (deg - k)  # Bernstein (len(u), m)
    return basis @ ctrl


def along_polyline(points: npt.ArrayLike, s: npt.ArrayLike) -> NDArray[np.float64]:
    """Points (n, 3) at arc lengths ``s`` (n,) [m] along a densely sampled polyline (M, 3) [m]
    (linear interpolation; ``s`` outside [0, length] clamps to the ends)."""
    points = np.asarray(points, dtype=float)
    s = np.asarray(s, dtype=float)
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    return np.stack([np.interp(s, cum, points[:, k]) for k in range(3)], axis=1)


def _wobble(
    rng: np.random.Generator, t: NDArray, dim: int, amplitude: float
) -> NDArray[np.float64]:
    """Smooth random signal (n, dim): 4 sinusoids per axis, 0.3-1.5 Hz, RMS ~ amplitude."""
    freq = rng.uniform(0.3, 1.5, size=(4, dim))
    phase = rng.uniform(0.0, 2.0 * np.pi, size=(4, dim))
    sig = np.sin(2.0 * np.pi * freq[None] * t[:, None, None] + phase[None]).sum(axis=1)
    return amplitude * sig / np.sqrt(2.0)  # 4 unit sinusoids have RMS sqrt(2)


def _rot(axis: tuple[float, float, float], deg: float) -> NDArray[np.float64]:
    a = np.asarray(axis, dtype=float)
    return quaternion_from_rotvec(np.radians(deg) * a / np.linalg.norm(a))


def _book_placing(t: NDArray, rng: np.random.Generator, noise: float):
    start = np.array([0.45, -0.25, 0.35])
    target = np.array([0.55, 0.20, 0.20])
    approach_dir = np.array([1.0, 0.0, 0.0])
    pre = target - 0.08 * approach_dir
    # Quintic Bezier whose last three control points lie on the approach line: tangent
    # along it and zero curvature at the junction, so the acceleration stays continuous.
    ctrl = np.array(
        [
            start,
            start + [0.02, 0.08, 0.07],
            [0.40, 0.02, 0.42],
            pre - 0.12 * approach_dir,
            pre - 0.06 * approach_dir,
            pre,
        ]
    )
    curve = bezier(ctrl, np.linspace(0.0, 1.0, 4001))
    straight = pre + np.linspace(0.0, 0.08, 161)[1:, None] * approach_dir
    path = np.vstack([curve, straight])
    curve_len = float(np.sum(np.linalg.norm(np.diff(curve, axis=0), axis=1)))
    total_len = curve_len + 0.08
    t_move = _BOOK_T_MOVE
    tau = (t - _HOLD_S) / t_move
    s = total_len * minimum_jerk(tau)
    x = along_polyline(path, s)
    # time at which the straight approach begins (s = curve_len), found on a fine grid
    fine = np.linspace(0.0, 1.0, 20001)
    tau_a = float(fine[np.searchsorted(total_len * minimum_jerk(fine), curve_len)])
    q_start = _rot((1.0, 0.0, 0.0), 180.0)  # gripper z pointing down
    q_goal = quat_multiply(
        _rot((1.0, 0.0, 0.0), 25.0), quat_multiply(_rot((0.0, 0.0, 1.0), 75.0), q_start)
    )
    q = slerp(q_start, q_goal, minimum_jerk(tau / tau_a), frame="world")
    # wobble only during transport, fading in and out, zero on the straight approach
    env = np.sin(np.pi * np.clip(tau / tau_a, 0.0, 1.0)) ** 2
    x = x + noise * env[:, None] * _wobble(rng, t, 3, _WOBBLE_POS_M)
    q = quat_multiply(
        quaternion_from_rotvec(noise * env[:, None] * _wobble(rng, t, 3, _WOBBLE_ROT_RAD)), q
    )
    meta = {
        "target": target,
        "approach_direction": approach_dir,
        "approach_length": 0.08,
        "path_length_nominal": total_len,
        "approach_start_time": _HOLD_S + tau_a * t_move,
    }
    return x, q, meta


def _pouring(t: NDArray, rng: np.random.Generator, noise: float):
    start = np.array([0.45, -0.25, 0.25])
    pour = np.array([0.55, 0.10, 0.32])
    t_carry, t_tilt0, t_tilt1, t_back0, t_back1 = 2.6, 2.2, 4.0, 4.5, _POUR_T_END
    ctrl = np.array([start, start + [0.02, 0.12, 0.14], pour + [-0.02, -0.12, 0.08], pour])
    curve = bezier(ctrl, np.linspace(0.0, 1.0, 4001))
    curve_len = float(np.sum(np.linalg.norm(np.diff(curve, axis=0), axis=1)))
    tt = t - _HOLD_S
    x = along_polyline(curve, curve_len * minimum_jerk(tt / t_carry))
    # ease down 2 cm while tilting, then up 2 cm and back 2 cm while turning upright
    x = x + minimum_jerk((tt - t_tilt0) / (t_tilt1 - t_tilt0))[:, None] * [0.0, 0.0, -0.02]
    x = x + minimum_jerk((tt - t_back0) / (t_back1 - t_back0))[:, None] * [0.0, -0.02, 0.02]
    q_up = _rot((0.0, 1.0, 0.0), 90.0)  # gripper z along +x, bottle upright
    tilt_rv = np.radians(100.0) * np.array([1.0, 0.0, 0.0])
    phase = minimum_jerk((tt - t_tilt0) / (t_tilt1 - t_tilt0)) - minimum_jerk(
        (tt - t_back0) / (t_back1 - t_back0)
    )
    q = quat_multiply(quaternion_from_rotvec(phase[:, None] * tilt_rv), q_up)
    env = np.sin(np.pi * np.clip(tt / t_carry, 0.0, 1.0)) ** 2
    x = x + noise * env[:, None] * _wobble(rng, t, 3, _WOBBLE_POS_M)
    q = quat_multiply(
        quaternion_from_rotvec(noise * env[:, None] * _wobble(rng, t, 3, _WOBBLE_ROT_RAD)), q
    )
    meta = {
        "pour_position": pour,
        "tilt_axis": np.array([1.0, 0.0, 0.0]),
        "tilt_angle": np.radians(100.0),
        "path_length_nominal": curve_len + 0.02 + np.hypot(0.02, 0.02),
    }
    return x, q, meta


def generate_demo(
    kind: str = "book_placing", seed: int = 0, dt: float = 0.01, *, noise_scale: float = 1.0
) -> Demonstration:
    """Generate one human-like SE(3) demonstration in the Franka base frame ``fr3_link0``.

    Parameters
    ----------
    kind : {"book_placing", "pouring"}
        Task (see the module docstring for the geometry).
    seed : int
        Seed of the noise (the nominal motion does not depend on it).
    dt : float
        Sample period [s], in (0, 0.1].
    noise_scale : float
        Multiplies the wobble and sensor noise (0 gives the noise-free nominal motion).

    Returns
    -------
    Demonstration
        ``t`` from 0 [s], ``positions`` (N, 3) [m], ``quaternions`` (N, 4) xyzw,
        name ``"synthetic/<kind>"``; ``meta`` holds the task geometry (target, approach
        direction...), ``kind`` and ``seed``.

    Raises
    ------
    InvalidInputError
        Unknown ``kind``, bad ``dt`` or ``noise_scale``.
    """
    if kind not in DEMO_KINDS:
        raise InvalidInputError(f"Unknown demo kind {kind!r}; expected one of {DEMO_KINDS}")
    dt = float(dt)
    if not np.isfinite(dt) or not 0.0 < dt <= 0.1:
        raise InvalidInputError(f"Expected dt in (0, 0.1] s, got {dt}")
    noise = float(noise_scale)
    if not np.isfinite(noise) or noise < 0.0:
        raise InvalidInputError(f"Expected a non-negative noise_scale, got {noise_scale}")
    rng = np.random.default_rng(seed)
    t = np.arange(int(np.floor(_DURATION[kind] / dt + 1e-9)) + 1) * dt
    build = _book_placing if kind == "book_placing" else _pouring
    x, q, meta = build(t, rng, noise)
    x = x + noise * _SENSOR_POS_M * rng.standard_normal(x.shape)
    q = quat_multiply(
        quaternion_from_rotvec(noise * _SENSOR_ROT_RAD * rng.standard_normal((len(t), 3))), q
    )
    q = make_sign_continuous(q)
    if q[-1, 3] < 0.0:
        q = -q
    meta.update(
        {"kind": kind, "seed": seed, "generator": "emp_core.data.synthetic", "frame": BASE_FRAME}
    )
    for value in meta.values():
        if isinstance(value, np.ndarray):
            value.setflags(write=False)
    return Demonstration(
        t=np.asarray(t, dtype=np.float64), positions=x, quaternions=q, name=f"synthetic/{kind}",
        meta=meta,
    )


def turn_away_carry(
    seed: int = 0,
    duration: float = 6.0,
    frac: float = 0.3,
    angles_deg: tuple[float, float] = (93.0, 99.0),
    swing_deg: float = 70.0,
    noise_m: float = 3e-4,
    dt: float = 0.01,
) -> Demonstration:
    """A 47 cm carry whose hand first turns AWAY from its final orientation (raw, 100 Hz).

    The shape of a plate turned from standing to lying: in the chart at the goal orientation
    (gripper pointing down, a half turn about x), the orientation is ``angle * direction``;
    over the first ``frac`` of ``duration`` [s] the angle to the goal grows from
    ``angles_deg[0]`` to ``angles_deg[1]`` while its direction swings by ``swing_deg``, then it
    falls to 0 (minimum-jerk profiles). The position moves from (0.45, 0.25, 0.30) by
    (0.05, -0.45, -0.12) m on a minimum-jerk line, with ``noise_m`` [m] of white tracking noise
    (seeded). Not preprocessed; frame ``fr3_link0``.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration + 1e-9, dt)
    s = t / duration
    x = np.array([0.45, 0.25, 0.30]) + np.outer(minimum_jerk(s), [0.05, -0.45, -0.12])
    rise = minimum_jerk(s / frac)
    fall = minimum_jerk((s - frac) / (1.0 - frac))
    angle = np.deg2rad(angles_deg[0] + (angles_deg[1] - angles_deg[0]) * rise) * (1.0 - fall)
    phi = np.deg2rad(swing_deg) * rise
    axis = np.stack([np.cos(phi), np.sin(phi), 0.3 * np.sin(phi)], axis=1)
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    q_goal = quaternion_from_rotvec([np.pi, 0.0, 0.0])
    q = np.array([quat_multiply(quaternion_from_rotvec(a * u), q_goal)
                  for a, u in zip(angle, axis, strict=True)])  # fmt: skip
    x = x + noise_m * rng.normal(size=x.shape)
    meta = {"kind": "turn_away", "seed": seed, "generator": "emp_core.data.synthetic",
            "frame": BASE_FRAME}  # fmt: skip
    return Demonstration(t=t, positions=x, quaternions=q, name="synthetic/turn_away", meta=meta)

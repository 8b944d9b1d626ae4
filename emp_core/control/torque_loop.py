"""The torque controller's per-state logic without ROS (used by ``emp_ros.controller_node``).

The node answers every joint state with one torque command; what it decides on the way lives
here, each rule testable without rclpy:

* :func:`gains_from_values` / :func:`validate_values`: the parameter rules a ROS range cannot
  say (> 0, array shapes, FR3 limits) and the :class:`~emp_core.control.impedance.ImpedanceGains`
  they give;
* :class:`JointOrder`: picks the 7 arm joints, in controller order, out of a joint state that
  names its joints (or not) in any order, and refuses a short or non-finite one;
* :func:`guard_twist`: a desired twist in another frame or non-finite is refused, a too fast one
  scaled down (its direction kept);
* :class:`HoldWatchdog`: tracking while the desired twist is fresh, otherwise *hold* the pose
  latched at the switch;
* :func:`controller_health`: the status level and message;
* :class:`TickTimes`: the ring buffer behind the timing percentiles of the status (several
  values per tick in one call).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from emp_core.control.impedance import ImpedanceGains
from emp_core.control.recent import percentile_sorted
from emp_core.control.status import ERROR, OK, WARN
from emp_core.exceptions import InvalidInputError
from emp_core.robot.fr3 import DQ_MAX, Q_LOWER, Q_UPPER, TAU_MAX

__all__ = [
    "POSITIVE_PARAMETERS",
    "NON_NEGATIVE_PARAMETERS",
    "gains_from_values",
    "validate_values",
    "JointOrder",
    "guard_twist",
    "HoldWatchdog",
    "controller_health",
    "TickTimes",
]

#: Parameters that must be finite and > 0.
POSITIVE_PARAMETERS = (
    "joint_velocity_margin",
    "angular_damping",
    "hold_damping",
    "speed_threshold",
    "hold_max_error",
    "hold_max_angle",
    "torque_rate_limit",
    "control_period",
    "watchdog_timeout",
    "max_linear_speed",
    "max_angular_speed",
    "status_period",
    "joint_state_timeout_s",
)
#: Parameters that must be finite and >= 0.
NON_NEGATIVE_PARAMETERS = (
    "lockstep_burst_s",
    "hold_linear_stiffness",
    "hold_angular_stiffness",
    "nullspace_stiffness",
    "nullspace_damping",
    "joint_limit_margin",
    "joint_limit_stiffness",
    "joint_velocity_damping",
)


def gains_from_values(v: Mapping[str, Any]) -> ImpedanceGains:
    """:class:`ImpedanceGains` from a complete controller parameter mapping.

    Raises
    ------
    InvalidInputError
        A value is out of range (the message names the parameter).
    """
    tl = np.array(v["torque_limits"], dtype=float)
    if tl.shape != (7,) or np.any(tl > TAU_MAX) or np.any(tl <= 0.0):
        raise InvalidInputError(
            f"torque_limits: expected 7 values in (0, TAU_MAX={list(TAU_MAX)}], got {list(tl)}"
        )
    lam = np.array(v["linear_damping"], dtype=float)
    if lam.shape != (3,):
        raise InvalidInputError(f"linear_damping: expected 3 values [N s/m], got {list(lam)}")
    dq = np.array(v["joint_velocity_limits"], dtype=float)
    if dq.shape != (7,) or np.any(dq > DQ_MAX) or not np.all(np.isfinite(dq)):
        raise InvalidInputError(
            "joint_velocity_limits: expected 7 values in (joint_velocity_margin, "
            f"DQ_MAX={list(DQ_MAX)}] rad/s, got {list(dq)}"
        )
    if not isinstance(v["gravity_compensation"], bool):
        raise InvalidInputError(
            f"gravity_compensation: expected true or false, got {v['gravity_compensation']!r}"
        )
    try:
        return ImpedanceGains(
            linear_damping=lam,
            angular_damping=v["angular_damping"],
            posture=v["nullspace_posture"],
            q_lower=Q_LOWER,
            q_upper=Q_UPPER,
            torque_limits=tl,
            speed_threshold=v["speed_threshold"],
            hold_damping=v["hold_damping"],
            hold_linear_stiffness=v["hold_linear_stiffness"],
            hold_angular_stiffness=v["hold_angular_stiffness"],
            hold_max_error=v["hold_max_error"],
            hold_max_angle=v["hold_max_angle"],
            nullspace_stiffness=v["nullspace_stiffness"],
            nullspace_damping=v["nullspace_damping"],
            projector=v["nullspace_projector"],
            joint_limit_margin=v["joint_limit_margin"],
            joint_limit_stiffness=v["joint_limit_stiffness"],
            torque_rate_limit=v["torque_rate_limit"],
            control_period=v["control_period"],
            gravity_compensation=v["gravity_compensation"],
            joint_velocity_limits=dq,
            joint_velocity_margin=v["joint_velocity_margin"],
            joint_velocity_damping=v["joint_velocity_damping"],
        )
    except InvalidInputError as exc:
        raise InvalidInputError(f"invalid controller gains: {exc}") from exc


def validate_values(v: Mapping[str, Any]) -> None:
    """Check a complete controller parameter mapping; raise :class:`InvalidInputError` if unusable."""
    for name in POSITIVE_PARAMETERS:
        x = float(v[name])
        if not (math.isfinite(x) and x > 0.0):
            raise InvalidInputError(f"{name}: expected > 0, got {v[name]}")
    for name in NON_NEGATIVE_PARAMETERS:
        x = float(v[name])
        if not (math.isfinite(x) and x >= 0.0):
            raise InvalidInputError(f"{name}: expected >= 0, got {v[name]}")
    if int(v["publish_divider"]) < 1:
        raise InvalidInputError(f"publish_divider: expected >= 1, got {v['publish_divider']}")
    fp = float(v["finger_position"])
    if not 0.0 <= fp <= 0.04:
        raise InvalidInputError(f"finger_position: expected in [0, 0.04] m, got {fp}")
    if len(v["joint_names"]) != 7 or len(set(v["joint_names"])) != 7:
        raise InvalidInputError(
            f"joint_names: expected 7 distinct names, got {list(v['joint_names'])}"
        )
    if v["joint_states_reliability"] not in ("reliable", "best_effort"):
        raise InvalidInputError(
            "joint_states_reliability: expected reliable | best_effort, "
            f"got {v['joint_states_reliability']!r}"
        )
    if not v["base_frame"]:
        raise InvalidInputError("base_frame: expected a non-empty frame name")
    if len(v["nullspace_posture"]) != 7:
        raise InvalidInputError("nullspace_posture: expected 7 joint angles [rad]")
    gains_from_values(v)


class JointOrder:
    """The arm's 7 joints, in controller order, out of a joint state.

    Parameters
    ----------
    joint_names : sequence of str
        The 7 arm joints in controller order.
    on_missing : callable, optional
        Called with the list of missing joints when a state's names lack some.
    """

    def __init__(
        self, joint_names: Sequence[str], on_missing: Callable[[list[str]], None] | None = None
    ) -> None:
        self.joint_names = list(joint_names)
        self._on_missing = on_missing
        self._names_seen: tuple[str, ...] | None = None
        self._index: NDArray[np.intp] | None = None
        self._n_expected = 7
        self._identity = False

    @property
    def identity_names(self) -> tuple[str, ...] | None:
        """The names tuple last seen if it lists exactly the 7 arm joints in controller order
        (then :meth:`select` of a state with 7 positions and velocities under that very
        tuple object is the state itself, if finite), else None."""
        return self._names_seen if self._identity else None

    def select(
        self, names: tuple[str, ...], pos: NDArray[np.float64], vel: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """(q, dq) (7,) [rad], [rad/s], or None if the state lacks or garbles them.

        ``names`` is a tuple (empty: unnamed, controller order assumed); the raw path hands the
        same object while the names do not change, so the index is rebuilt only on a change.
        """
        if names is not self._names_seen and names != self._names_seen:
            self._names_seen = names
            want = self.joint_names
            self._n_expected = len(names) if names else 7
            if not names:
                self._index = np.arange(7)  # unnamed: assume controller order
            elif all(n in names for n in want):
                self._index = np.array([names.index(n) for n in want])
            else:
                self._index = None
                if self._on_missing is not None:
                    self._on_missing([n for n in want if n not in names])
            self._identity = (
                self._index is not None
                and self._n_expected == 7
                and bool(np.all(self._index == np.arange(7)))
            )
        if self._index is None or len(pos) != self._n_expected or len(vel) != self._n_expected:
            return None
        q, dq = (pos, vel) if self._identity else (pos[self._index], vel[self._index])
        # one reduction: NaN/inf anywhere makes the sum non-finite
        if not math.isfinite(float(q @ q + dq @ dq)):
            return None
        return q, dq


def guard_twist(
    twist: NDArray[np.float64],
    frame: str,
    base_frame: str,
    max_linear_speed: float,
    max_angular_speed: float,
) -> str:
    """Check a desired twist (6,) = (v [m/s], w [rad/s]) in place; returns the verdict.

    ``"frame"``: stated in a frame other than ``base_frame`` (an empty frame is taken as the
    base frame); ``"non-finite"``; ``"clipped"``: accepted, its linear and/or angular part
    scaled down to the speed limit (direction kept); ``"ok"``: accepted as it is.
    """
    if frame and frame != base_frame:
        return "frame"
    # on floats (a twist per policy tick: numpy calls on 6-vectors cost several times more)
    vx, vy, vz, wx, wy, wz = twist.tolist()
    isfinite = math.isfinite
    if not (
        isfinite(vx) and isfinite(vy) and isfinite(vz)
        and isfinite(wx) and isfinite(wy) and isfinite(wz)
    ):  # fmt: skip
        return "non-finite"
    sv = math.sqrt(vx * vx + vy * vy + vz * vz)
    sw = math.sqrt(wx * wx + wy * wy + wz * wz)
    if sv > max_linear_speed or sw > max_angular_speed:
        if sv > max_linear_speed:
            twist[:3] *= max_linear_speed / sv
        if sw > max_angular_speed:
            twist[3:] *= max_angular_speed / sw
        return "clipped"
    return "ok"


class HoldWatchdog:
    """Tracking while the desired twist is fresh; otherwise hold the pose latched at the switch.

    ``mode``: ``"waiting"`` (no twist yet), ``"active"`` or ``"hold"``; ``hold_pose`` (7,) the
    latched TCP pose (x, y, z, qx, qy, qz, qw) while not tracking, None while tracking.
    """

    def __init__(self) -> None:
        self.mode = "waiting"
        self.hold_pose: NDArray[np.float64] | None = None

    def update(self, fresh: bool) -> str | None:
        """Advance on one state; returns the switch it made, if any.

        ``"resumed"``: back to tracking; ``"tripped"``: tracking -> hold (the twist stream
        stopped; the pose to hold is latched by the next :meth:`latch`); None: no switch.
        """
        if fresh:
            if self.mode != "active":
                self.mode = "active"
                self.hold_pose = None
                return "resumed"
            return None
        if self.mode == "active":
            self.mode = "hold"
            self.hold_pose = None
            return "tripped"
        return None

    def latch(self, pose: NDArray[np.float64]) -> NDArray[np.float64]:
        """The pose to hold (7,): a copy of the first ``pose`` offered since tracking stopped."""
        if self.hold_pose is None:
            self.hold_pose = pose.copy()
        return self.hold_pose


def controller_health(
    joint_state_age_s: float | None,
    joint_state_timeout_s: float,
    new_fallbacks: bool,
    mode: str,
    late_states: int,
) -> tuple[int, str]:
    """(level, message) of the controller's status.

    ERROR without joint states for ``joint_state_timeout_s`` of wall time -- no torque is being
    commanded, whatever the last mode was -- or after a fallback since the last report; WARN in
    hold / waiting, or when ``late_states`` states came late (stamp gaps over 2 control periods)
    since the last report; OK while tracking.
    """
    if joint_state_age_s is None:
        level, message = WARN, "waiting for joint_states"
    elif joint_state_age_s > joint_state_timeout_s:
        level, message = (
            ERROR,
            f"no joint_states for {joint_state_age_s:.2f} s (simulator or robot down?): "
            f"no torque commanded; last mode {mode}",
        )
    elif new_fallbacks:
        level, message = ERROR, "non-finite input or torque: gravity compensation sent"
    elif mode == "active":
        level, message = OK, "tracking the desired twist"
    elif mode == "hold":
        level, message = WARN, "watchdog: no desired twist, holding pose"
    else:
        level, message = WARN, "waiting for a desired twist (holding pose)"
    if late_states > 0 and level == OK:
        level = WARN
        message += f"; {late_states} joint state(s) late (gap over 2 control periods)"
    return level, message


class TickTimes:
    """Ring buffer of per-tick times [s] (the last ``size`` ticks), ``columns`` per tick.

    ``add(dt0, dt1, ...)`` records one tick's ``columns`` values in one call (the controller
    records three: compute, tick and CPU time); ``percentiles_us(column)`` reads one of them.
    """

    def __init__(self, size: int = 2000, columns: int = 1) -> None:
        if size < 1 or columns < 1:
            raise InvalidInputError(f"Expected size and columns >= 1, got {size}, {columns}")
        self._buf = np.zeros((size, columns))
        self._size = size
        self.n = 0

    def add(self, *dt: float) -> None:
        """Record one tick: its ``columns`` values [s] (unchecked: the hot path)."""
        self._buf[self.n % self._size] = dt
        self.n += 1

    def percentiles_us(self, column: int = 0) -> tuple[float, float, float]:
        """(p50, p99, max) [us] of one column of the buffered ticks (NaN without any)."""
        k = min(self.n, self._size)
        if k == 0:
            return (math.nan, math.nan, math.nan)
        x = np.sort(self._buf[:k, column])  # np.percentile's values, bit for bit, ~10x cheaper
        p50, p99 = percentile_sorted(x, 50.0), percentile_sorted(x, 99.0)
        return p50 * 1e6, p99 * 1e6, float(x[-1]) * 1e6

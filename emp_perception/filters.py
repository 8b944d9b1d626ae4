"""Pose jitter filter with an outlier gate, on R^3 x SO(3).

:class:`PoseFilter` smooths a stream of measured poses (7,) = (x, y, z, qx, qy, qz, qw) with
a *one-euro* filter (Casiez et al. 2012) applied to the position and, in the tangent space
of the current estimate, to the orientation:

* step from the estimate to the measurement: ``dp = p_meas - p_hat`` [m] and
  ``dr = log(q_hat^-1 q_meas)`` [rad] (rotation vector in the estimate's frame);
* the velocity (``dp / dt`` [m/s], ``dr / dt`` [rad/s]) is low-pass filtered at
  ``derivative_cutoff_hz`` (as vectors, so noise averages out) and its norm, the speed,
  sets the cut-off ``min_cutoff_hz + beta * speed`` (separate
  ``beta_pos`` [Hz per m/s] and ``beta_rot`` [Hz per rad/s]): still objects get strong
  smoothing, moving objects little lag;
* update with ``alpha = 1 / (1 + 1 / (2 pi f_c dt))``: ``p_hat += alpha dp``,
  ``q_hat = q_hat exp(alpha dr)``.

Outlier gate: a measurement farther than ``max_jump_m`` / ``max_jump_rad`` from the estimate
is rejected, unless ``confirm_after`` consecutive rejected measurements agree with each
other (within the same bounds): then the object really moved and the filter restarts at
the newest one. After ``reset_after_s`` without an accepted measurement the filter restarts
at the next measurement. Stamps must increase; a repeated or older stamp is rejected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core._validate import positive
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import (
    check_pose,
    quat_conjugate,
    quat_multiply,
    quaternion_distance,
    quaternion_from_rotvec,
    rotvec_from_quaternion,
)

__all__ = ["PoseFilter", "FilterDecision"]


@dataclass(frozen=True)
class FilterDecision:
    """Result of :meth:`PoseFilter.update`.

    Attributes
    ----------
    accepted : bool
        The measurement was used (then ``pose`` is the new estimate).
    pose : (7,) or None
        Filtered pose (x, y, z, qx, qy, qz, qw) after this measurement, None if rejected.
    reason : str
        ``""``, ``"init"``, ``"restart"`` (after a gap), ``"confirmed jump"``, or why the
        measurement was rejected (``"jump: ..."``, ``"stamp: ..."``).
    """

    accepted: bool
    pose: NDArray[np.float64] | None = None
    reason: str = ""


@dataclass
class PoseFilter:
    """One-euro filter on R^3 x SO(3) with a jump gate (see the module docstring).

    Parameters
    ----------
    min_cutoff_hz : float
        Cut-off at rest [Hz]; lower is smoother (and lags more).
    beta_pos : float
        Cut-off increase per m/s of speed [Hz s/m].
    beta_rot : float
        Cut-off increase per rad/s of angular speed [Hz s/rad].
    derivative_cutoff_hz : float
        Cut-off of the speed estimate [Hz].
    max_jump_m, max_jump_rad : float
        Gate: largest accepted distance from the estimate [m], [rad].
    confirm_after : int
        Consecutive mutually consistent gated measurements that restart the filter (>= 1).
    reset_after_s : float
        Restart at the next measurement after this long without an accepted one [s].
    """

    min_cutoff_hz: float = 2.0
    beta_pos: float = 40.0
    beta_rot: float = 4.0
    derivative_cutoff_hz: float = 1.0
    max_jump_m: float = 0.05
    max_jump_rad: float = 0.35
    confirm_after: int = 3
    reset_after_s: float = 0.5
    _pose: NDArray[np.float64] | None = field(default=None, init=False, repr=False)
    _time: float | None = field(default=None, init=False, repr=False)
    _last_stamp: float | None = field(default=None, init=False, repr=False)
    _vel: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3), init=False, repr=False)
    _ang_vel: NDArray[np.float64] = field(
        default_factory=lambda: np.zeros(3), init=False, repr=False
    )
    _candidate: NDArray[np.float64] | None = field(default=None, init=False, repr=False)
    _candidate_count: int = field(default=0, init=False, repr=False)
    rejected: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        self.min_cutoff_hz = positive(self.min_cutoff_hz, "min_cutoff_hz")
        self.derivative_cutoff_hz = positive(self.derivative_cutoff_hz, "derivative_cutoff_hz")
        self.beta_pos = positive(self.beta_pos, "beta_pos", allow_zero=True)
        self.beta_rot = positive(self.beta_rot, "beta_rot", allow_zero=True)
        self.max_jump_m = positive(self.max_jump_m, "max_jump_m")
        self.max_jump_rad = positive(self.max_jump_rad, "max_jump_rad")
        self.reset_after_s = positive(self.reset_after_s, "reset_after_s")
        if (
            isinstance(self.confirm_after, bool)
            or not isinstance(self.confirm_after, int)
            or self.confirm_after < 1
        ):
            raise InvalidInputError(
                f"confirm_after: expected an integer >= 1, got {self.confirm_after!r}"
            )

    @property
    def pose(self) -> NDArray[np.float64] | None:
        """Current estimate (7,) (a copy), or None before the first measurement."""
        return None if self._pose is None else self._pose.copy()

    @property
    def last_time(self) -> float | None:
        """Stamp [s] of the last accepted measurement."""
        return self._time

    def reset(self) -> None:
        """Forget the estimate; the next measurement initialises the filter."""
        self._pose = None
        self._time = None
        self._vel = np.zeros(3)
        self._ang_vel = np.zeros(3)
        self._candidate = None
        self._candidate_count = 0

    @staticmethod
    def _alpha(cutoff_hz: float, dt: float) -> float:
        return 1.0 / (1.0 + 1.0 / (2.0 * math.pi * cutoff_hz * dt))

    def _start(self, pose: NDArray[np.float64], stamp: float, reason: str) -> FilterDecision:
        self._pose = pose.copy()
        self._time = stamp
        self._vel = np.zeros(3)
        self._ang_vel = np.zeros(3)
        self._candidate = None
        self._candidate_count = 0
        return FilterDecision(True, pose.copy(), reason)

    def update(self, pose: npt.ArrayLike, stamp: float) -> FilterDecision:
        """Feed one measured pose (7,) taken at ``stamp`` [s]; return the decision.

        Raises
        ------
        InvalidInputError
            ``pose`` is not a finite (7,) pose or ``stamp`` is not finite.
        """
        p = check_pose(pose)
        t = float(stamp)
        if not math.isfinite(t):
            raise InvalidInputError(f"stamp: expected a finite time [s], got {stamp!r}")
        if self._last_stamp is not None and t <= self._last_stamp:
            self.rejected += 1
            return FilterDecision(
                False, None, f"stamp: {t:.6f} s is not after the previous {self._last_stamp:.6f} s"
            )
        self._last_stamp = t
        if self._pose is None:
            return self._start(p, t, "init")
        last = float(self._time)  # set together with _pose
        if t - last > self.reset_after_s:
            return self._start(p, t, "restart")
        dp = p[:3] - self._pose[:3]
        dq = quat_multiply(quat_conjugate(self._pose[3:]), p[3:])
        dr = rotvec_from_quaternion(dq)
        dist, ang = float(np.linalg.norm(dp)), float(np.linalg.norm(dr))
        if dist > self.max_jump_m or ang > self.max_jump_rad:
            c = self._candidate
            if (
                c is not None
                and np.linalg.norm(p[:3] - c[:3]) <= self.max_jump_m
                and quaternion_distance(p[3:], c[3:]) <= self.max_jump_rad
            ):
                self._candidate_count += 1
            else:
                self._candidate_count = 1
            self._candidate = p
            if self._candidate_count >= self.confirm_after:
                return self._start(p, t, "confirmed jump")
            self.rejected += 1
            return FilterDecision(
                False,
                None,
                f"jump: {dist * 1e3:.1f} mm / {math.degrees(ang):.1f} deg from the estimate",
            )
        self._candidate = None
        self._candidate_count = 0
        dt = t - last
        ad = self._alpha(self.derivative_cutoff_hz, dt)
        self._vel = self._vel + ad * (dp / dt - self._vel)
        self._ang_vel = self._ang_vel + ad * (dr / dt - self._ang_vel)
        a_p = self._alpha(self.min_cutoff_hz + self.beta_pos * float(np.linalg.norm(self._vel)), dt)
        a_r = self._alpha(
            self.min_cutoff_hz + self.beta_rot * float(np.linalg.norm(self._ang_vel)), dt
        )
        new = np.empty(7)
        new[:3] = self._pose[:3] + a_p * dp
        q = quat_multiply(self._pose[3:], quaternion_from_rotvec(a_r * dr))
        new[3:] = q / np.linalg.norm(q)
        if new[6] < 0.0:
            new[3:] = -new[3:]
        self._pose = new
        self._time = t
        return FilterDecision(True, new.copy(), "")

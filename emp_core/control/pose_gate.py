"""Input gating of measured object poses (pure logic, used by the policy node).

A pose source (tag tracker, motion capture, simulator) can publish garbage: NaN,
unnormalised quaternions, stale stamps, or jumps from a mis-detection. A
:class:`PoseGate` decides per message whether to accept it, and says why not.

Rules (all thresholds are constructor arguments):

* non-finite values: rejected;
* quaternion norm outside ``1 +- quat_norm_tol``: rejected (a small error is renormalised);
* stamp older than ``max_age`` [s] relative to the receiver's clock: rejected as stale;
* stamp more than ``max_future`` [s] ahead of the receiver's clock: rejected as from the
  future (a sender on another clock, e.g. wall-clock stamps in a sim-time graph: were it
  accepted, no stamp-based staleness test could ever fire);
* a jump larger than ``max_jump_m`` [m] or ``max_jump_rad`` [rad] from the last accepted
  pose: rejected, unless the new pose is confirmed by ``confirm_after`` consecutive
  messages that agree with each other (then the object really moved, e.g. a person
  picked it up).

Staleness of a *stream* (:meth:`PoseGate.age`) is judged by both clocks: the age of the last
accepted stamp and the time since it arrived, whichever is larger. A stream that stops is
stale after ``max_age`` whatever its stamps said.

:class:`PoseInputGates` holds the gates of every pose input of a policy: the objects' (jump
gated), the tracked obstacles' (they may move fast: no jump gating) and the measured TCP's
(its stamp may be as old as the twist timeout).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from math import acos, isfinite, sqrt

import numpy as np
from numpy.typing import NDArray

from emp_core.geometry.rotations import quaternion_distance

__all__ = ["PoseGate", "GateDecision", "PoseInputGates"]


@dataclass(frozen=True)
class GateDecision:
    """Outcome of :meth:`PoseGate.check`: ``accepted`` and, if so, the cleaned pose (7,)."""

    accepted: bool
    reason: str = ""
    pose: NDArray[np.float64] | None = None


@dataclass
class PoseGate:
    """Stateful gate for one pose stream; see the module docstring.

    Parameters
    ----------
    max_age : float
        Maximum age [s] of a pose stamp (``<= 0`` disables the check).
    max_future : float
        Largest accepted lead [s] of a stamp over the receiver's clock (clock offsets and
        rounding between two hosts or two time sources; ``< 0`` disables the check).
    max_jump_m, max_jump_rad : float
        Largest accepted step from the last accepted pose [m], [rad].
    confirm_after : int
        Consecutive mutually consistent poses that confirm a jump.
    quat_norm_tol : float
        Accepted deviation of the quaternion norm from 1.
    """

    max_age: float = 0.5
    max_future: float = 0.05
    max_jump_m: float = 0.15
    max_jump_rad: float = 0.8
    confirm_after: int = 5
    quat_norm_tol: float = 0.05
    last: NDArray[np.float64] | None = field(default=None, init=False)
    last_time: float | None = field(default=None, init=False)
    last_arrival: float | None = field(default=None, init=False)
    _candidate: NDArray[np.float64] | None = field(default=None, init=False)
    _candidate_count: int = field(default=0, init=False)
    rejected: dict[str, int] = field(default_factory=dict, init=False)

    def _reject(self, reason: str) -> GateDecision:
        key = reason.split(":")[0]
        self.rejected[key] = self.rejected.get(key, 0) + 1
        return GateDecision(False, reason)

    def check(
        self,
        pose: NDArray[np.float64],
        stamp: float,
        now: float,
        received: float | None = None,
    ) -> GateDecision:
        """Gate one pose (7,) stamped ``stamp`` [s], received at ``now`` [s] (the stamps' clock).

        ``received`` [s] is the arrival time on a clock that never stops (the steady clock; by
        default ``now``): with simulated time a dead simulator stops ``now`` too, and the
        stream's arrival age (:meth:`age`) must still grow.
        """
        p = np.asarray(pose, dtype=float)
        if p.shape != (7,):
            return self._reject("non-finite: pose contains NaN/inf or has the wrong size")
        return self.check_values(p.tolist(), stamp, now, received)

    def check_values(
        self,
        values: Sequence[float],
        stamp: float,
        now: float,
        received: float | None = None,
    ) -> GateDecision:
        """:meth:`check` of a pose given as its 7 floats (x, y, z, qx, qy, qz, qw) [m], e.g.
        read from a message's bytes (no array to build and read back)."""
        # on the 7 floats: the numpy calls cost ~15 us a pose, every /ee_pose goes through here
        x, y, z, qx, qy, qz, qw = values
        if not (
            isfinite(x) and isfinite(y) and isfinite(z)
            and isfinite(qx) and isfinite(qy) and isfinite(qz) and isfinite(qw)
        ):  # fmt: skip
            return self._reject("non-finite: pose contains NaN/inf or has the wrong size")
        n = sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        if abs(abs(n - 1.0) - self.quat_norm_tol) < 1e-12:
            # at the threshold: numpy's sum decides, as ever
            n = float(np.linalg.norm(np.array((qx, qy, qz, qw))))
        if abs(n - 1.0) > self.quat_norm_tol:
            return self._reject(f"unnormalised: quaternion norm {n:.3f}")
        p = np.array((x, y, z, qx / n, qy / n, qz / n, qw / n))
        if self.max_age > 0 and (now - stamp) > self.max_age:
            return self._reject(f"stale: stamp {now - stamp:.3f} s old (max {self.max_age:.3f} s)")
        if self.max_future >= 0 and (stamp - now) > self.max_future:
            return self._reject(
                f"future: stamp {stamp - now:.3f} s ahead of this clock "
                f"(max {self.max_future:.3f} s; is the sender on the same clock?)"
            )
        if self.last is not None and self._is_jump(self.last, p):
            if self._candidate is not None and not self._is_jump(self._candidate, p):
                self._candidate_count += 1
            else:
                self._candidate, self._candidate_count = p, 1
            if self._candidate_count < self.confirm_after:
                return self._reject(
                    f"jump: {np.linalg.norm(p[:3] - self.last[:3]):.3f} m / "
                    f"{quaternion_distance(p[3:], self.last[3:]):.3f} rad from the last accepted pose"
                )
        self._candidate, self._candidate_count = None, 0
        self.last = p
        self.last_time = stamp
        self.last_arrival = now if received is None else received
        return GateDecision(True, "", p)

    def _is_jump(self, a: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
        if self.max_jump_m == np.inf and self.max_jump_rad == np.inf:
            return False  # no jump rule (the TCP stream): skip the distances, every pose
        # on the 7 floats of two checked poses (every object pose comes here: numpy's norm and
        # angle cost ~20 us); within 1e-12 m / 1e-6 rad of a threshold numpy's formulas
        # decide, as ever (near zero the angle's arccos turns a rounding unit into ~1e-8 rad)
        ax, ay, az, aqx, aqy, aqz, aqw = a.tolist()
        bx, by, bz, bqx, bqy, bqz, bqw = b.tolist()
        dm = sqrt((ax - bx) ** 2 + (ay - by) ** 2 + (az - bz) ** 2)
        if abs(dm - self.max_jump_m) <= 1e-12:
            return self._is_jump_numpy(a, b)
        if dm > self.max_jump_m:
            return True
        d = abs(aqx * bqx + aqy * bqy + aqz * bqz + aqw * bqw)
        angle = 2.0 * acos(min(max(d, 0.0), 1.0))
        if abs(angle - self.max_jump_rad) <= 1e-6:
            return self._is_jump_numpy(a, b)
        return angle > self.max_jump_rad

    def _is_jump_numpy(self, a: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
        """The jump rule with numpy's norm and quaternion angle (:meth:`_is_jump` near a
        threshold)."""
        return bool(
            np.linalg.norm(a[:3] - b[:3]) > self.max_jump_m
            or quaternion_distance(a[3:], b[3:]) > self.max_jump_rad
        )

    def reject(self, reason: str) -> GateDecision:
        """Count a rejection decided outside the gate (e.g. a wrong frame) and return it."""
        return self._reject(reason)

    def age(self, now: float, received: float | None = None) -> float:
        """Age [s] of the stream: the larger of the last accepted stamp's age at ``now`` and the
        time since that pose arrived, at ``received`` on the arrival clock (default ``now``);
        inf if no pose was accepted."""
        if self.last_time is None or self.last_arrival is None:
            return float("inf")
        return max(now - self.last_time, (now if received is None else received) - self.last_arrival)

    def is_stale(self, now: float, received: float | None = None) -> bool:
        """True when :meth:`age` exceeds ``max_age`` (never, if ``max_age <= 0``)."""
        return self.max_age > 0 and self.age(now, received) > self.max_age


class PoseInputGates:
    """One :class:`PoseGate` per pose input: objects, tracked obstacles, the TCP.

    Parameters
    ----------
    objects, obstacles : sequence of str
        Names of the object and of the tracked obstacle streams.
    max_age, max_future : float
        [s] as :class:`PoseGate`, for the object and obstacle streams; ``max_age <= 0``
        switches the stale-stamp rule off for the TCP stream too (a bag replayed without its
        clock). ``max_future`` applies to every stream.
    max_jump_m, max_jump_rad, confirm_after
        Jump gating of the object streams.
    ee_timeout : float
        [s] the largest stamp age of the TCP stream.
    """

    def __init__(
        self,
        objects: Sequence[str],
        obstacles: Sequence[str],
        *,
        max_age: float,
        max_future: float,
        max_jump_m: float,
        max_jump_rad: float,
        confirm_after: int,
        ee_timeout: float,
    ) -> None:
        self.objects = {
            n: PoseGate(
                max_age=max_age,
                max_future=max_future,
                max_jump_m=max_jump_m,
                max_jump_rad=max_jump_rad,
                confirm_after=int(confirm_after),
            )
            for n in objects
        }
        self.obstacles = {
            n: PoseGate(max_age=max_age, max_future=max_future, max_jump_m=np.inf,
                        max_jump_rad=np.inf)
            for n in obstacles
        }
        self.ee_stamp_check = float(max_age) > 0
        self.ee = PoseGate(
            max_age=float(ee_timeout) if self.ee_stamp_check else 0.0,
            max_future=max_future,
            max_jump_m=np.inf,
            max_jump_rad=np.inf,
        )

    def configure(
        self,
        *,
        max_age: float | None = None,
        max_future: float | None = None,
        max_jump_m: float | None = None,
        max_jump_rad: float | None = None,
        confirm_after: int | None = None,
        ee_timeout: float | None = None,
    ) -> None:
        """Change thresholds while running (None: unchanged), on the streams they apply to.

        ``max_age`` changes the object and obstacle streams (the TCP stream keeps whether its
        stamp age is checked), ``ee_timeout`` the TCP stream (if its stamp age is checked).
        """
        streams = [*self.objects.values(), *self.obstacles.values()]
        if max_age is not None:
            for gate in streams:
                gate.max_age = float(max_age)
        if max_future is not None:
            for gate in [*streams, self.ee]:
                gate.max_future = float(max_future)
        for attr, value, cast in (
            ("max_jump_m", max_jump_m, float),
            ("max_jump_rad", max_jump_rad, float),
            ("confirm_after", confirm_after, int),
        ):
            if value is not None:
                for gate in self.objects.values():
                    setattr(gate, attr, cast(value))
        if ee_timeout is not None and self.ee_stamp_check:
            self.ee.max_age = float(ee_timeout)

    def rejections(self) -> dict[str, int]:
        """Rejected pose messages by reason (frame, future, stale, jump, ...), all streams."""
        out: dict[str, int] = {}
        for gate in [*self.objects.values(), *self.obstacles.values(), self.ee]:
            for k, v in gate.rejected.items():
                out[k] = out.get(k, 0) + v
        return out

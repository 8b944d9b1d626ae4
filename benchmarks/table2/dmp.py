"""The ``dmp`` method of Table II: one CartesianDMP per segment, sequenced.

One ``movement_primitives`` :class:`CartesianDMP` per segment imitates the segment's
demonstration (execution time = its duration, 30 weights per dimension). At activation its
start is the measured TCP pose and its goal the segment's keypose transformed by the current
object pose (the same keyposes as EMP); the open-loop rollout is tracked with feed-forward +
proportional feedback (:data:`DMP_KP` [1/s]). A segment completes when the rollout has ended
and the TCP is within the sequencer's tolerances, or :data:`DMP_GRACE_S` after the rollout
ended (then the gripper event fires anyway).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from benchmarks.table2.common import DWELL_S, ORI_TOL, POS_TOL

__all__ = ["DMP_GRACE_S", "DMP_KP", "DmpSequence"]

DMP_KP = 4.0  # [1/s] position / orientation feedback of the DMP tracking
DMP_GRACE_S = 3.0  # [s]


class DmpSequence:
    """The ``dmp`` method (module docstring).

    Same interface as the part of :class:`~emp_core.tasks.sequencer.TaskSequencer` the loop uses:
    ``step(pose, t, object_poses)`` -> (twist (6,), events [(width [m])], finished).
    """

    def __init__(self, segments, *, n_weights: int = 30) -> None:
        from movement_primitives.dmp import CartesianDMP

        self.segments = tuple(segments)
        self.dmps = []
        for s in self.segments:
            d = s.demo
            T = np.asarray(d.t) - float(d.t[0])
            Y = np.hstack([np.asarray(d.positions), _wxyz(np.asarray(d.quaternions))])
            dmp = CartesianDMP(execution_time=float(T[-1]), dt=0.01, n_weights_per_dim=n_weights)
            dmp.imitate(T, Y)
            self.dmps.append(dmp)
        self.active = 0
        self.finished = False
        self._plan: tuple[NDArray, NDArray] | None = None
        self._t0 = 0.0
        self._wait_until = -np.inf

    def _start(self, pose, t, object_poses) -> None:
        from emp_core.geometry.rotations import make_sign_continuous

        seg = self.segments[self.active]
        goal = seg.task.end_pose(object_poses)
        dmp = self.dmps[self.active]
        start = np.concatenate([pose[:3], _wxyz(pose[3:][None])[0]])
        g = np.concatenate([goal[:3], _wxyz(goal[3:][None])[0]])
        if np.dot(g[3:], start[3:]) < 0.0:
            g[3:] = -g[3:]
        dmp.configure(start_y=start, goal_y=g)
        T, Y = dmp.open_loop()
        q = make_sign_continuous(_xyzw(Y[:, 3:]))
        self._plan = (np.asarray(T), np.hstack([Y[:, :3], q]))
        self._t0 = t

    def step(self, pose, t, object_poses):
        from emp_core.geometry.rotations import (
            quat_conjugate,
            quat_multiply,
            quaternion_distance,
            rotvec_from_quaternion,
        )

        events = []
        if self.finished or t < self._wait_until:
            return self._hold(pose), events, self.finished
        if self._plan is None:
            self._start(pose, t, object_poses)
        T, P = self._plan
        tau = t - self._t0
        i = int(np.clip(np.searchsorted(T, tau), 0, len(T) - 1))
        j = min(i + 1, len(T) - 1)
        dt = max(T[j] - T[i], 1e-3) if j > i else 1.0
        v_ff = (P[j, :3] - P[i, :3]) / dt if j > i else np.zeros(3)
        w_ff = (rotvec_from_quaternion(quat_multiply(P[j, 3:], quat_conjugate(P[i, 3:]))) / dt
                if j > i else np.zeros(3))
        v = v_ff + DMP_KP * (P[i, :3] - pose[:3])
        w = w_ff + DMP_KP * rotvec_from_quaternion(
            quat_multiply(P[i, 3:], quat_conjugate(pose[3:])))
        done_rollout = tau >= T[-1]
        near = (np.linalg.norm(pose[:3] - P[-1, :3]) < POS_TOL
                and quaternion_distance(pose[3:], P[-1, 3:]) < ORI_TOL)
        self.last_error = (float(np.linalg.norm(pose[:3] - P[-1, :3])),
                           float(quaternion_distance(pose[3:], P[-1, 3:])))
        if done_rollout and (near or tau > T[-1] + DMP_GRACE_S):
            self.missed = getattr(self, "missed", [])
            if not near:
                self.missed.append(self.active)
            width = self.segments[self.active].gripper_after
            if width is not None:
                events.append(float(width))
                self._wait_until = t + DWELL_S
            self._goal_hold = P[-1].copy()
            if self.active == len(self.segments) - 1:
                self.finished = True
            else:
                self.active += 1
                self._plan = None
        return np.concatenate([v, w]), events, self.finished

    def _hold(self, pose):
        from emp_core.geometry.rotations import (
            quat_conjugate,
            quat_multiply,
            rotvec_from_quaternion,
        )

        g = getattr(self, "_goal_hold", None)
        if g is None:
            return np.zeros(6)
        return np.concatenate([DMP_KP * (g[:3] - pose[:3]), DMP_KP * rotvec_from_quaternion(
            quat_multiply(g[3:], quat_conjugate(pose[3:])))])


def _wxyz(q):
    return np.asarray(q)[:, [3, 0, 1, 2]]


def _xyzw(q):
    return np.asarray(q)[:, [1, 2, 3, 0]]

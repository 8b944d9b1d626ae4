"""Reaction clock: how long a camera frame takes to change the commanded twist.

The policy node adapts its policy to object poses in a worker and swaps the certified result
in; the control timer then evaluates it. :class:`ReactionClock` sits between the node and its
adapter and stamps every swap with the newest object-pose stamp that went into it, so the node
can say, for each swap, ``reaction = t_twist - t_pose``:

* ``t_pose`` [s]: the header stamp of the newest object pose in the adapted set (for a camera
  tracker, the stamp of the image the pose came from = the simulated / sensor time of the
  snapshot it shows);
* ``t_twist`` [s]: the stamp of the first desired twist computed after the swap was seen by
  the control timer (the node's clock: simulated time with ``use_sim_time``).

So one sample covers camera frame -> tracker -> transport -> pose gate -> adaptation (queue +
solve) -> swap -> the next control tick. Adaptations submitted before the first pose stamp is
known, and coalesced submissions (the newest wins), give no sample.

Thread use: :meth:`note_stamp`, :meth:`submitted`, :meth:`served` and :meth:`status` on the
node's executor thread; :meth:`adapt` on the adaptation worker thread.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from typing import Any

import numpy as np

from emp_core.control.recent import RecentSamples, percentile_sorted

__all__ = ["ReactionClock"]


class ReactionClock:
    """Adapter wrapper that pairs every served policy with the pose stamp it was adapted to.

    Parameters
    ----------
    adapter : object with ``adapt(object_poses, robot_pose=None)``
        The node's adapter; every other attribute is read through to it.
    history : int
        Samples kept for the percentiles (the newest).
    """

    def __init__(self, adapter: Any, history: int = 4096) -> None:
        if history < 1:
            raise ValueError(f"history: expected >= 1 samples, got {history!r}")
        self._adapter = adapter
        self._lock = threading.Lock()
        self._stamp = math.nan
        self._queued: deque[tuple[dict[str, np.ndarray], float]] = deque(maxlen=32)
        self._adapted: deque[tuple[Any, float]] = deque(maxlen=32)
        self._last_served: Any = None
        self._samples = RecentSamples(int(history))
        self._recent: list[tuple[float, float]] = []
        self.n = 0

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__") or name == "_adapter":
            raise AttributeError(name)
        return getattr(self._adapter, name)

    # ------------------------------------------------------------ executor side
    def note_stamp(self, stamp: float) -> None:
        """The header stamp [s] of an accepted object pose (the newest one wins)."""
        self._stamp = float(stamp)

    def submitted(self, object_poses: dict[str, np.ndarray]) -> None:
        """``object_poses`` (name -> (7,)) are about to be submitted for adaptation."""
        copy = {k: np.array(v, dtype=float) for k, v in object_poses.items()}
        with self._lock:
            self._queued.append((copy, self._stamp))

    def served(self, policy: Any, now: float) -> None:
        """The control timer evaluates ``policy`` for the twist stamped ``now`` [s]."""
        if policy is self._last_served:
            return
        self._last_served = policy
        with self._lock:
            stamp = next((s for p, s in reversed(self._adapted) if p is policy), math.nan)
        if math.isfinite(stamp):
            self._samples.append(float(now) - stamp)
            self._recent.append((stamp, float(now)))
            self.n += 1

    def status(self) -> dict[str, str]:
        """Status values: samples so far, p50 / p99 [ms], and the (pose stamp, twist stamp)
        pairs [s] since the previous call (``"t_pose:t_twist;..."``)."""
        s = self._samples.sorted(1e3)  # np.percentile's values, without its overhead
        recent, self._recent = self._recent, []
        return {
            "reaction_samples": str(self.n),
            "reaction_ms_p50": f"{percentile_sorted(s, 50.0):.1f}" if s.size else "",
            "reaction_ms_p99": f"{percentile_sorted(s, 99.0):.1f}" if s.size else "",
            "reaction_recent": ";".join(f"{a:.4f}:{b:.4f}" for a, b in recent),
        }

    # ------------------------------------------------------------ worker side
    def adapt(self, object_poses: dict[str, np.ndarray], robot_pose: Any = None) -> Any:
        """The adapter's ``adapt``; remembers which pose stamp its policy belongs to."""
        stamp = math.nan
        with self._lock:
            for poses, s in reversed(self._queued):
                if poses.keys() == object_poses.keys() and all(
                    np.array_equal(poses[k], object_poses[k]) for k in poses
                ):
                    stamp = s
                    break
        result = self._adapter.adapt(object_poses, robot_pose=robot_pose)
        policy = getattr(result, "policy", None)
        if policy is not None:
            with self._lock:
                self._adapted.append((policy, stamp))
        return result

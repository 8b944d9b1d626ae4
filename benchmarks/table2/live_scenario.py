"""What happens to the world during a live Table II trial: objects that move, a push on the arm.

Drawn per trial from ``np.random.default_rng(trial_seed)`` (:func:`draw_scenario`), the same for
every method. All motions are KINEMATIC: the harness sets the moved object's pose at every
lockstep advance (:meth:`ObjectMotion.pose_at`), on a straight line at constant speed with the
yaw turned in proportion; no pushing body. Ranges (:data:`MOTION_RANGES`):

* **book**: the rack slides 10-15 cm in a random horizontal direction and turns by up to
  +-20 deg, starting 0-0.5 s after the book is grasped (while the book is carried);
* **cube_pouring**: the pot slides 10 cm in a random direction (no turn: the pot is square
  and its tags are seen from one side), starting 0.5-2.0 s after the start (the cup is in the
  hand from the start: during the carry);
* **pick_and_place**: the box slides 10 cm in a random direction and turns by up to +-15 deg,
  starting 0-0.5 s after the approach to cube_b became the active segment (between the picks,
  the hand out of the box; cube_a rides along). Started 0-0.5 s after cube_a's release instead,
  the box slid into the finger still retreating from it (the first live run's trial 1);

speed uniform in 3-5 cm/s. A direction whose end position would leave the ring
0.35-0.70 m from the robot's base axis (or cross y = 0 towards the other objects of the task) is
redrawn (up to 100 times; the last draw is kept). A motion after which the task can no longer be
done by the robot is drawn again as a whole (``draw_scenario``'s ``reachable``; the live harness
refuses a motion that leaves a keypose tied to the moved object without an inverse kinematics
solution inside the joint limits: the first live run's book trial 8 moved the rack so that the
pre-place pose, 32 cm behind the rack, was 10 cm from the base axis, and the hand stopped short
of it until the time limit). Such redraws are listed in the trial's scenario
(``motions_redrawn``).

**Push** (:class:`Push`): 15 N horizontal, random direction, for 0.5 s of simulated time, at a
random time 1.0-9.0 s after the start (every task's execution takes 12-20 s), through
:meth:`sim.robot.FrankaSim.set_ee_wrench` (at the TCP, in ``fr3_link0``).

Poses are (7,) = (x, y, z, qx, qy, qz, qw) [m] in ``fr3_link0``; times [s] of simulated time
from the trial's start.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError

__all__ = ["MAX_MOTION_DRAWS", "MOTION_RANGES", "ObjectMotion", "Push", "Scenario", "draw_scenario", "yaw_rotate"]

#: Per task: object moved, trigger (``("grasp", obj)``: once ``obj`` is held, ``("release",
#: obj)``: once ``obj`` was released, ``("segment", k)``: once the policy node reports segment
#: ``k`` active, ``("time", None)``: from the start), delay [s] range after
#: the trigger, distance [m] range, |yaw| [deg] maximum, side (sign of y the object stays on).
MOTION_RANGES: dict[str, dict[str, Any]] = {
    "book": {"object": "rack", "trigger": ("grasp", "book"), "delay_s": (0.0, 0.5),
             "distance_m": (0.10, 0.15), "yaw_deg": 20.0, "side": -1.0},
    "cube_pouring": {"object": "pot", "trigger": ("time", None), "delay_s": (0.5, 2.0),
                     "distance_m": (0.10, 0.10), "yaw_deg": 0.0, "side": 1.0},
    "pick_and_place": {"object": "box", "trigger": ("segment", 3), "delay_s": (0.0, 0.5),
                       "distance_m": (0.10, 0.10), "yaw_deg": 15.0, "side": 1.0},
}
SPEED_M_S = (0.03, 0.05)  # [m/s]
RING_M = (0.35, 0.70)  # [m] distance from the base's z axis an end position must keep
PUSH_FORCE_N = 15.0
PUSH_DURATION_S = 0.5
PUSH_TIME_S = (1.0, 9.0)
MAX_MOTION_DRAWS = 20  # motions refused by draw_scenario's ``reachable`` before it gives up


def yaw_rotate(pose: NDArray[np.float64], dyaw: float) -> NDArray[np.float64]:
    """``pose`` (7,) with its orientation turned by ``dyaw`` [rad] about the base's z axis."""
    h = 0.5 * dyaw
    qz = np.array([0.0, 0.0, math.sin(h), math.cos(h)])
    x, y, z, w = pose[3:]
    a, b, c, d = qz
    q = np.array([d * x + a * w + b * z - c * y, d * y - a * z + b * w + c * x,
                  d * z + a * y - b * x + c * w, d * w - a * x - b * y - c * z])
    out = np.array(pose, dtype=float)
    out[3:] = q / np.linalg.norm(q)
    return out


@dataclass(frozen=True)
class ObjectMotion:
    """A straight slide at constant speed with a proportional turn.

    Attributes
    ----------
    object : str
    trigger : (kind, object or None), see :data:`MOTION_RANGES`
    delay_s : [s] after the trigger
    displacement : (2,) [m] in the base's xy plane
    dyaw : [rad] turn about the vertical through the object's frame
    speed : [m/s]
    """

    object: str
    trigger: tuple
    delay_s: float
    displacement: tuple[float, float]
    dyaw: float
    speed: float

    def __post_init__(self) -> None:
        if not (self.speed > 0.0 and math.isfinite(self.speed)):
            raise InvalidInputError(f"ObjectMotion.speed: expected > 0 m/s, got {self.speed!r}")

    @property
    def distance(self) -> float:
        """[m]"""
        return float(math.hypot(*self.displacement))

    @property
    def duration_s(self) -> float:
        """[s] of the slide."""
        return self.distance / self.speed

    def pose_at(self, start_pose: NDArray[np.float64], s: float) -> NDArray[np.float64]:
        """The object's pose ``s`` [s] after the slide began (clamped to [0, duration])."""
        f = min(max(s / self.duration_s, 0.0), 1.0) if self.duration_s > 0 else 1.0
        out = yaw_rotate(start_pose, f * self.dyaw)
        out[0] += f * self.displacement[0]
        out[1] += f * self.displacement[1]
        return out


@dataclass(frozen=True)
class Push:
    """External wrench on the TCP: ``force`` (3,) [N] in ``fr3_link0`` at ``t_s`` for
    ``duration_s`` [s]."""

    t_s: float
    force: tuple[float, float, float]
    duration_s: float


@dataclass(frozen=True)
class Scenario:
    """One trial's motion and push (JSON-friendly through :meth:`as_dict`)."""

    motion: ObjectMotion
    push: Push
    redrawn: tuple[str, ...] = ()  # why earlier motion draws were refused (draw_scenario)

    def as_dict(self) -> dict:
        m, p = self.motion, self.push
        out = {"object": m.object, "trigger": list(m.trigger), "delay_s": round(m.delay_s, 3),
               "displacement_m": [round(v, 4) for v in m.displacement],
               "dyaw_deg": round(math.degrees(m.dyaw), 2), "speed_m_s": round(m.speed, 4),
               "push_t_s": round(p.t_s, 3), "push_force_n": [round(v, 2) for v in p.force],
               "push_duration_s": p.duration_s}
        if self.redrawn:
            out["motions_redrawn"] = list(self.redrawn)
        return out


def draw_scenario(
    task: str,
    rng: np.random.Generator,
    layout: dict,
    reachable: Callable[[NDArray[np.float64]], str | None] | None = None,
) -> Scenario:
    """The motion and push of one trial of ``task`` in ``layout`` (module docstring).

    ``reachable(pose)``: None when the robot can still do the task with the moved object at
    ``pose`` (7,) (the end of its motion), else the reason; a motion it refuses is drawn
    again from ``rng`` (up to :data:`MAX_MOTION_DRAWS` times, then :class:`InvalidInputError`).
    A first draw it accepts is the draw made without it (the same random numbers).
    """
    if task not in MOTION_RANGES:
        raise InvalidInputError(f"no live motions for task {task!r}; tasks: {list(MOTION_RANGES)}")
    start = np.asarray(layout[MOTION_RANGES[task]["object"]], dtype=float)
    reasons = []
    for _ in range(MAX_MOTION_DRAWS):
        motion = _draw_motion(task, rng, start)
        why = None if reachable is None else reachable(motion.pose_at(start, motion.duration_s))
        if why is None:
            break
        reasons.append(why)
    else:
        raise InvalidInputError(
            f"no reachable {task} motion in {MAX_MOTION_DRAWS} draws; last: {reasons[-1]}"
        )
    ang = float(rng.uniform(-math.pi, math.pi))
    push = Push(t_s=float(rng.uniform(*PUSH_TIME_S)),
                force=(PUSH_FORCE_N * math.cos(ang), PUSH_FORCE_N * math.sin(ang), 0.0),
                duration_s=PUSH_DURATION_S)
    return Scenario(motion, push, redrawn=tuple(reasons))


def _draw_motion(task: str, rng: np.random.Generator, start: NDArray[np.float64]) -> ObjectMotion:
    """One motion of ``task``'s object from ``start`` (7,), drawn from ``rng``."""
    r = MOTION_RANGES[task]
    dist = float(rng.uniform(*r["distance_m"]))
    d = np.zeros(2)
    for _ in range(100):
        ang = float(rng.uniform(-math.pi, math.pi))
        d = dist * np.array([math.cos(ang), math.sin(ang)])
        end = start[:2] + d
        rad = float(np.linalg.norm(end))
        if RING_M[0] <= rad <= RING_M[1] and end[1] * r["side"] > 0.05:
            break
    dyaw = math.radians(float(rng.uniform(-r["yaw_deg"], r["yaw_deg"])))
    return ObjectMotion(object=r["object"], trigger=tuple(r["trigger"]),
                        delay_s=float(rng.uniform(*r["delay_s"])),
                        displacement=(float(d[0]), float(d[1])), dyaw=dyaw,
                        speed=float(rng.uniform(*SPEED_M_S)))

"""Several demonstrations of one task: one object layout, one goal, stacked for learning.

A policy learned from D demonstrations has ONE attractor, so its demonstrations must be
brought to one frame and one goal first. :func:`make_demo_set` does it in two steps.

1. Layout. Demonstrations recorded with the end object at different poses are expressed in
   that object's frame and placed at its nominal pose: demonstration i, recorded with the
   end object at ``object2base_i``, becomes ``ee2base' = object2base_nom * object2base_i^-1 *
   ee2base`` (a rigid motion of the whole trajectory, so its shape and speed are kept). The
   goal of each is then its keypose (final pose in the object frame) at the nominal layout.
   Without object poses the demonstrations are taken as recorded in one layout.
2. Goal. The goals must agree: every PAIR of final poses within ``goal_tol_m`` [m] and
   ``goal_tol_deg`` [deg] (defaults :data:`DEFAULT_GOAL_TOL_M` = 5 cm,
   :data:`DEFAULT_GOAL_TOL_DEG` = 25 deg), else :class:`~emp_core.exceptions.DemonstrationError`
   names the pairs that disagree (and a demonstration that starts where the others end: a
   reversed recording). The common goal is the mean of the final positions and the
   normalised mean of the (sign-aligned) final quaternions, and each demonstration is
   warped to end exactly there: ``x(s) += w(s) (x* - x_end)`` and ``q(s) <- exp(w(s)
   log(q* q_end^-1)) q(s)`` (world frame), with ``w = 3 s^2 - 2 s^3`` of the normalised
   arc length s (0 at the start, which is not moved, 1 at the end; still stretches are not
   given a velocity). No sample moves by more than its demonstration's goal offset. A
   demonstration whose path is shorter than ``goal_tol_m`` (it stays in the goal region:
   a recording that did not move, or only its final standstill) is refused by name.

Why 5 cm and 25 deg: repeated demonstrations of one task in one layout end this close: the
shared se3_demos files (book_placing 5 demos, bottle2shelf and pouring 9 each) disagree
pairwise by at most 3.7 cm (book_placing) and 18.3 deg (bottle2shelf); a goal farther off
is another target (a different slot, the other side of an object, or a reversed
recording). 5 cm is also the approach the elastic step holds rigid in the end object's
frame (:data:`emp_core.adapt.elastic.DEFAULT_APPROACH_LENGTH`): demonstrations within it
approach one target.

Stacking. The learners take the samples of every demonstration at once:
:attr:`DemoSet.positions`, :attr:`~DemoSet.velocities` (each demonstration differentiated on
its own), :attr:`~DemoSet.trajectory_ids`. :meth:`DemoSet.stacked` gives them as ONE
:class:`~emp_core.data.demonstration.Demonstration` whose time restarts
:data:`STACK_GAP_S` (1000 s) after the previous demonstration's end: what the elastic
step and the task file store. The gap makes every finite difference over time
(``numpy.gradient``) at a boundary one-sided within the demonstration (the weight of the
sample across the gap is ``dt / gap^2`` ~ 1e-8 1/s), and :func:`split_stacked` finds the
demonstrations again from the gaps. The first demonstration is the *reference*: its start
is the policy's nominal start (task start constraints, the elastic chain's first node).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core._validate import readonly
from emp_core.exceptions import DemonstrationError, InvalidInputError
from emp_core.geometry.poses import compose_poses
from emp_core.geometry.rotations import (
    check_pose,
    make_sign_continuous,
    matrix_from_quaternion,
    quat_conjugate,
    quat_multiply,
    quaternion_distance,
    quaternion_from_rotvec,
    rotvec_from_quaternion,
)

from .demonstration import Demonstration

__all__ = [
    "DEFAULT_GOAL_TOL_M",
    "DEFAULT_GOAL_TOL_DEG",
    "STACK_GAP_S",
    "DemoSet",
    "as_demonstrations",
    "express_in_layout",
    "make_demo_set",
    "split_stacked",
]

#: Largest distance [m] between the final positions of two demonstrations of one task.
DEFAULT_GOAL_TOL_M = 0.05
#: Largest angle [deg] between their final orientations.
DEFAULT_GOAL_TOL_DEG = 25.0
#: Time [s] between the end of a demonstration and the start of the next in
#: :meth:`DemoSet.stacked` (module docstring).
STACK_GAP_S = 1000.0


def as_demonstrations(demos: Demonstration | Sequence[Demonstration]) -> tuple[Demonstration, ...]:
    """``demos`` as a non-empty tuple of 3D demonstrations (one Demonstration or a sequence).

    Raises InvalidInputError for anything else (naming the offending entry).
    """
    if isinstance(demos, Demonstration):
        out: tuple[Demonstration, ...] = (demos,)
    elif isinstance(demos, Sequence) and not isinstance(demos, str | bytes):
        out = tuple(demos)
    else:
        raise InvalidInputError(
            f"Expected a Demonstration or a sequence of them, got {type(demos).__name__}"
        )
    if not out:
        raise InvalidInputError("Expected at least one demonstration, got an empty sequence")
    for i, d in enumerate(out):
        if not isinstance(d, Demonstration):
            raise InvalidInputError(
                f"Expected demonstration {i} to be a Demonstration, got {type(d).__name__}"
            )
        if d.dim != 3:
            raise DemonstrationError(
                f"Demonstration {i} ({d.name or 'unnamed'}) is planar: a 3D demonstration is needed"
            )
    return out


def _label(i: int, d: Demonstration) -> str:
    return f"{i} ({d.name!r})" if d.name else str(i)


def _rebuild(d: Demonstration, x: NDArray[np.float64], q: NDArray[np.float64]) -> Demonstration:
    q = make_sign_continuous(q)
    if q[-1, 3] < 0.0:
        q = -q
    return Demonstration(
        t=np.asarray(d.t), positions=x, quaternions=q, gripper=d.gripper, name=d.name,
        meta=dict(d.meta),
    )  # fmt: skip


def express_in_layout(
    demo: Demonstration, object2base: npt.ArrayLike, nominal_object2base: npt.ArrayLike
) -> Demonstration:
    """``demo`` recorded with an object at ``object2base`` (7,), moved with the object to
    ``nominal_object2base`` (7,): ``ee2base' = nominal * object2base^-1 * ee2base`` (rigid).

    Returns a new Demonstration (same times, gripper, name; quaternions sign-continuous, the
    final one with w >= 0).
    """
    o = check_pose(object2base, name="object2base")
    n = check_pose(nominal_object2base, name="nominal_object2base")
    inv = np.concatenate(
        [-(matrix_from_quaternion(o[3:]).T @ o[:3]), quat_conjugate(o[3:])]
    )
    move = compose_poses(n, inv)  # (7,): base' <- base
    R = matrix_from_quaternion(move[3:])
    x = np.asarray(demo.positions) @ R.T + move[:3]
    Q = np.asarray(demo.quaternions)
    q = quat_multiply(np.broadcast_to(move[3:], Q.shape), Q)
    return _rebuild(demo, x, q / np.linalg.norm(q, axis=1, keepdims=True))


def _phase(x: NDArray[np.float64]) -> NDArray[np.float64]:
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(x, axis=0), axis=1))])
    return arc / arc[-1] if arc[-1] > 0.0 else np.linspace(0.0, 1.0, x.shape[0])


def _mean_quaternion(Q: NDArray[np.float64]) -> NDArray[np.float64]:
    ref = Q[0]
    signs = np.where(Q @ ref < 0.0, -1.0, 1.0)
    m = (Q * signs[:, None]).sum(axis=0)
    m = m / np.linalg.norm(m)
    return -m if m[3] < 0.0 else m


def _warp_to_goal(d: Demonstration, goal: NDArray[np.float64]) -> Demonstration:
    x = np.array(d.positions, dtype=float)
    Q = np.asarray(d.quaternions, dtype=float)
    w = _phase(x)
    w = w * w * (3.0 - 2.0 * w)
    x += w[:, None] * (goal[:3] - x[-1])
    dq = quat_multiply(goal[3:], quat_conjugate(Q[-1]))
    rv = rotvec_from_quaternion(dq if dq[3] >= 0.0 else -dq)
    q = quat_multiply(quaternion_from_rotvec(w[:, None] * rv[None, :]), Q)
    x[-1] = goal[:3]
    out = _rebuild(d, x, q / np.linalg.norm(q, axis=1, keepdims=True))
    return out


@dataclass(frozen=True, eq=False)
class DemoSet:
    """Demonstrations of one task in one layout, each ending exactly at :attr:`goal`.

    Attributes
    ----------
    demos : tuple of Demonstration
        The aligned demonstrations (module docstring), the reference first.
    goal : (7,)
        Common final pose (x, y, z, qx, qy, qz, qw), base frame [m], w >= 0.
    goal_offsets_m : (D,)
        Distance [m] of each demonstration's own (layout-corrected) final position from
        the goal: how far the alignment moved its end (0 for a single demonstration).
    goal_offsets_rad : (D,)
        The same for the final orientation [rad].
    source_names : tuple of str
        The names of the demonstrations as given.
    """

    demos: tuple[Demonstration, ...]
    goal: NDArray[np.float64]
    goal_offsets_m: NDArray[np.float64]
    goal_offsets_rad: NDArray[np.float64]
    source_names: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        demos = as_demonstrations(self.demos)
        object.__setattr__(self, "demos", demos)
        object.__setattr__(self, "goal", readonly(check_pose(self.goal, name="goal")))
        for nm in ("goal_offsets_m", "goal_offsets_rad"):
            a = np.asarray(getattr(self, nm), dtype=float)
            if a.shape != (len(demos),):
                raise InvalidInputError(f"Expected {nm} with shape ({len(demos)},), got {a.shape}")
            object.__setattr__(self, nm, readonly(a))
        names = tuple(self.source_names) or tuple(d.name for d in demos)
        if len(names) != len(demos):
            raise InvalidInputError("Expected one source name per demonstration")
        object.__setattr__(self, "source_names", names)

    # ------------------------------------------------------------------ stacked samples
    @property
    def n_demos(self) -> int:
        return len(self.demos)

    @property
    def reference(self) -> Demonstration:
        """The first demonstration (its start is the nominal start)."""
        return self.demos[0]

    @property
    def n_samples(self) -> int:
        return int(sum(d.n_samples for d in self.demos))

    @property
    def ranges(self) -> tuple[tuple[int, int], ...]:
        """``(first, stop)`` row of each demonstration in the stacked arrays."""
        stops = np.cumsum([d.n_samples for d in self.demos]).tolist()
        return tuple(zip([0, *stops[:-1]], stops, strict=True))

    @property
    def trajectory_ids(self) -> NDArray[np.int64]:
        """(N,) demonstration index of each stacked sample."""
        return np.repeat(np.arange(self.n_demos), [d.n_samples for d in self.demos])

    @property
    def positions(self) -> NDArray[np.float64]:
        """(N, 3) stacked positions [m], base frame."""
        return np.vstack([d.positions for d in self.demos])

    @property
    def quaternions(self) -> NDArray[np.float64]:
        """(N, 4) stacked unit quaternions (x, y, z, w), each demonstration sign-continuous."""
        return np.vstack([d.quaternions for d in self.demos])

    def velocities(self) -> NDArray[np.float64]:
        """(N, 3) stacked velocities [m/s], each demonstration differentiated on its own."""
        return np.vstack([d.velocities() for d in self.demos])

    @property
    def durations(self) -> NDArray[np.float64]:
        """(D,) duration [s] of each demonstration."""
        return np.array([d.duration for d in self.demos])

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(d.name for d in self.demos)

    def stacked(self) -> Demonstration:
        """The demonstrations as ONE Demonstration, times separated by :data:`STACK_GAP_S`.

        The reference itself for a single demonstration. Gripper signals are kept when every
        demonstration has one. ``meta["demo_ranges"]`` holds :attr:`ranges`,
        ``meta["demos"]`` the source names.
        """
        if self.n_demos == 1:
            return self.demos[0]
        ts, t0 = [], 0.0
        for d in self.demos:
            t = np.asarray(d.t) - d.t[0]
            ts.append(t + t0)
            t0 = float(ts[-1][-1]) + STACK_GAP_S
        grip = None
        if all(d.gripper is not None for d in self.demos):
            grip = np.concatenate([np.asarray(d.gripper) for d in self.demos])
        return Demonstration(
            t=np.concatenate(ts), positions=self.positions, quaternions=self.quaternions,
            gripper=grip, name=" + ".join(self.source_names),
            meta={"demo_ranges": [list(r) for r in self.ranges], "demos": list(self.source_names)},
        )  # fmt: skip

    def provenance(self) -> list[dict[str, object]]:
        """JSON-ready record of the demonstrations (what a policy's ``meta["demos"]`` holds):
        name, samples, duration [s], goal offset [m] and [deg] of each."""
        return [
            {
                "name": n,
                "n_samples": d.n_samples,
                "duration_s": round(d.duration, 6),
                "goal_offset_m": round(float(om), 6),
                "goal_offset_deg": round(float(np.rad2deg(oa)), 4),
            }
            for n, d, om, oa in zip(
                self.source_names, self.demos, self.goal_offsets_m, self.goal_offsets_rad,
                strict=True,
            )
        ]  # fmt: skip


def split_stacked(demo: Demonstration) -> list[Demonstration]:
    """The demonstrations of a :meth:`DemoSet.stacked` demonstration (cut at time gaps of at
    least half :data:`STACK_GAP_S`); ``[demo]`` when it has no gap."""
    cuts = np.flatnonzero(np.diff(np.asarray(demo.t)) >= 0.5 * STACK_GAP_S) + 1
    if cuts.size == 0:
        return [demo]
    names = demo.meta.get("demos") if isinstance(demo.meta, Mapping) else None
    out = []
    for j, (a, b) in enumerate(zip([0, *cuts.tolist()], [*cuts.tolist(), demo.n_samples],
                                   strict=True)):
        name = str(names[j]) if isinstance(names, list) and len(names) == cuts.size + 1 else (
            f"{demo.name}[{j}]")
        out.append(Demonstration(
            t=np.asarray(demo.t[a:b]), positions=np.asarray(demo.positions[a:b]),
            quaternions=np.asarray(demo.quaternions[a:b]),
            gripper=None if demo.gripper is None else np.asarray(demo.gripper[a:b]), name=name,
        ))  # fmt: skip
    return out


def make_demo_set(
    demos: Demonstration | Sequence[Demonstration] | DemoSet,
    *,
    object_poses: Sequence[npt.ArrayLike] | None = None,
    nominal_object_pose: npt.ArrayLike | None = None,
    goal_tol_m: float = DEFAULT_GOAL_TOL_M,
    goal_tol_deg: float = DEFAULT_GOAL_TOL_DEG,
) -> DemoSet:
    """Bring demonstrations of one task to one layout and one goal (module docstring).

    Parameters
    ----------
    demos : Demonstration, sequence of Demonstration, or DemoSet
        3D, preprocessed; the first is the reference. A DemoSet is returned as it is.
    object_poses : sequence of (7,), optional
        ``object2base`` of the END object when each demonstration was recorded (one per
        demonstration). None: all recorded in one layout.
    nominal_object_pose : (7,), optional
        The layout to express them in (default: the reference's, ``object_poses[0]``).
    goal_tol_m, goal_tol_deg : float
        Largest pairwise disagreement of the final poses [m], [deg] (module docstring).

    Returns
    -------
    DemoSet
        A single demonstration is kept as it is (no alignment, offsets 0) unless it is moved
        to another layout.

    Raises
    ------
    InvalidInputError
        Bad arguments (not demonstrations, planar data, wrong number of object poses, bad
        tolerances).
    DemonstrationError
        Two goals disagree beyond the tolerances (the message names the pairs).
    """
    if isinstance(demos, DemoSet):
        if object_poses is not None or nominal_object_pose is not None:
            raise InvalidInputError("A DemoSet is already in one layout: give no object poses")
        return demos
    ds = as_demonstrations(demos)
    names = tuple(d.name or f"demo {i}" for i, d in enumerate(ds))
    tol_m, tol_deg = float(goal_tol_m), float(goal_tol_deg)
    if not (np.isfinite(tol_m) and tol_m > 0.0 and np.isfinite(tol_deg) and tol_deg > 0.0):
        raise InvalidInputError(
            f"Expected goal tolerances > 0 [m], [deg], got {goal_tol_m}, {goal_tol_deg}"
        )
    if object_poses is not None:
        poses = list(object_poses)
        if len(poses) != len(ds):
            raise InvalidInputError(
                f"Expected one end-object pose per demonstration ({len(ds)}), got {len(poses)}"
            )
        nominal = poses[0] if nominal_object_pose is None else nominal_object_pose
        ds = tuple(express_in_layout(d, p, nominal) for d, p in zip(ds, poses, strict=True))
    elif nominal_object_pose is not None:
        raise InvalidInputError("nominal_object_pose needs the object_poses of the demonstrations")
    if len(ds) == 1:
        return DemoSet(ds, np.asarray(ds[0].poses[-1]), np.zeros(1), np.zeros(1), names)
    lengths = [d.path_length() for d in ds]
    still = [i for i, n in enumerate(lengths) if n < tol_m]
    if still:
        raise DemonstrationError(
            "; ".join(
                f"Demonstration {_label(i, ds[i])} moves {lengths[i] * 100:.1f} cm"
                for i in still
            )
            + f" (less than the goal tolerance, {tol_m * 100:g} cm; the longest moves "
            f"{max(lengths) * 100:.1f} cm): it shows no motion towards the goal"
        )
    G = np.array([d.poses[-1] for d in ds])
    D = len(ds)
    bad = []
    for i in range(D):
        for j in range(i + 1, D):
            dm = float(np.linalg.norm(G[i, :3] - G[j, :3]))
            da = float(np.rad2deg(quaternion_distance(G[i, 3:], G[j, 3:])))
            if dm > tol_m or da > tol_deg:
                bad.append((max(dm / tol_m, da / tol_deg), i, j, dm, da))
    if bad:
        bad.sort(reverse=True)
        pairs = "; ".join(
            f"{_label(i, ds[i])} and {_label(j, ds[j])} end {dm * 100:.1f} cm and {da:.1f} deg "
            "apart"
            for _, i, j, dm, da in bad
        )
        hints = []
        for i in range(D):
            others = np.delete(G[:, :3], i, axis=0).mean(axis=0)
            if np.linalg.norm(ds[i].positions[0] - others) <= tol_m < np.linalg.norm(
                G[i, :3] - others
            ):
                hints.append(f"{_label(i, ds[i])} starts where the others end (reversed?)")
        raise DemonstrationError(
            f"Demonstrations of one task must share a goal (within {tol_m * 100:g} cm and "
            f"{tol_deg:g} deg): {pairs}" + (". " + "; ".join(hints) if hints else "")
        )
    goal = np.concatenate([G[:, :3].mean(axis=0), _mean_quaternion(G[:, 3:])])
    off_m = np.linalg.norm(G[:, :3] - goal[:3], axis=1)
    off_a = np.asarray(quaternion_distance(G[:, 3:], np.broadcast_to(goal[3:], (D, 4))))
    aligned = tuple(_warp_to_goal(d, goal) for d in ds)
    return DemoSet(aligned, goal, off_m, off_a, names)

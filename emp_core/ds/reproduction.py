"""Choosing the number of Gaussians K by how well the learned policy reproduces the demo.

The clustering (:func:`emp_core.ds.gmm.fit_damm`) picks K from the demonstration's geometry
alone. On a demonstration with a sharp corner (up, across, then straight down into a rack
slot) that K can merge the corner away: the policy rolled out from the demo's start cuts the
corner and dives below the goal through the rack before it comes back up to the attractor.
Certified convergent, and wrong.

:func:`fit_reproducing` therefore checks the policy the way it will be used: roll it
out from the demonstration's start (:meth:`~emp_core.ds.policy.Se3Policy.rollout`, Euler
steps of ``dt``, speed saturated as the policy node does) and measure the largest
distance of the rollout to the demonstrated path (nearest demonstration sample). If it
exceeds ``tol`` (default ``max(1 cm, 2 % of the path length)``) it tries the larger
candidate K in order and keeps the first that reproduces the path; if none does, the
one with the smallest deviation (the report says so). The extra fits cost tens of
milliseconds each. The deviation is not monotone in K, hence "first candidate that passes"
rather than "more is better".

Orientation and timing. A path check alone passes policies whose orientation lags: on
demonstrations where the hand first turns away from its final orientation the position can
arrive on time while the orientation is still far off at the demo's end time. The same
rollout is therefore also held to

* the orientation lag: the largest excess of the rollout's angle to its goal orientation
  over the demonstration's angle to its goal at the nearest demonstrated position, within
  ``max(DEFAULT_ORI_TOL_DEG, DEFAULT_ORI_TOL_REL * the demonstration's largest angle to its
  goal)`` (15 deg, 25 %). Only lagging counts: a certified orientation DS is a function of
  the orientation alone and cannot hold a pose and then turn, so on a demonstration that
  first turns away (or pauses) it turns earlier than the hand did -- as the authors' code
  does -- which is not a failure. The plain largest angle to the demonstrated orientation
  at the nearest position is reported too (``orientation_deviation_rad``);
* the arrival time: the time after which the rollout stays within the path tolerance of the
  goal position and within DEFAULT_ARRIVAL_ORI_DEG (5 deg) of the goal orientation, at most
  DEFAULT_ARRIVAL_FACTOR (2) times the demonstration's duration. The factor allows for the
  check's speed limit (0.25 m/s, the policy node's default, while the se3_demos peak at
  0.27-0.31 m/s) and for the exponential tail of a DS where a demonstration simply stops;
* the orientation at the demonstration's end time: the rollout's angle to its goal
  orientation after the demo's duration, at most DEFAULT_END_ORI_DEG (10 deg). The
  demonstration is at its goal then. The arrival factor is there for the position, whose
  rollout is slowed by the speed limit; the orientation DS is not, so it is held to the demo's
  own time: an orientation that arrives within 2 x the duration can still be 15-40 deg off at
  the demo's end time (a straight carry clustered into 3 Gaussians, the orientation turning
  late), which is the lag a user sees. 10 deg is twice the arrival tolerance: the DS's
  exponential tail may still be closing the last degrees.

When no K passes every check, the K sequence is tried once more with the fallback fit
options :data:`FALLBACK_FIT_OPTIONS` (position DS at the LMI margin only, as the paper,
whose rate floor can cut a sharp corner by a few mm; the orientation DS with twice the
certified rate and a 10x stronger rate prior); the best attempt (fewest failed checks, then
the smallest path deviation) is returned and the report names what failed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from emp_core.data.demo_set import DemoSet, make_demo_set
from emp_core.data.demonstration import Demonstration
from emp_core.exceptions import EmpError, InvalidInputError
from emp_core.geometry.rotations import quaternion_distance

__all__ = [
    "DEFAULT_K_CANDIDATES",
    "DEFAULT_TOL_M",
    "DEFAULT_TOL_REL",
    "DEFAULT_ORI_TOL_DEG",
    "DEFAULT_ORI_TOL_REL",
    "DEFAULT_ARRIVAL_FACTOR",
    "DEFAULT_ARRIVAL_ORI_DEG",
    "DEFAULT_END_ORI_DEG",
    "FALLBACK_FIT_OPTIONS",
    "ReproductionMeasures",
    "reproduction_measures",
    "ReproductionReport",
    "fit_reproducing",
    "orientation_tolerance",
    "reproduction_deviation",
    "reproduction_tolerance",
]

#: Absolute part [m] of the default tolerance on the rollout's deviation from the demo.
DEFAULT_TOL_M = 0.01
#: Relative part (of the demonstrated path length) of the default tolerance.
DEFAULT_TOL_REL = 0.02
#: Numbers of Gaussians tried, in order, after the automatic one fails the tolerance.
DEFAULT_K_CANDIDATES = (6, 8, 10, 12, 14, 16, 20)
#: Speed limit [m/s] of the check's rollout (the policy node's default).
DEFAULT_MAX_SPEED = 0.25
#: Absolute part [deg] of the orientation-path tolerance (module docstring).
DEFAULT_ORI_TOL_DEG = 15.0
#: Relative part (of the demonstration's largest angle to its goal) of that tolerance.
DEFAULT_ORI_TOL_REL = 0.25
#: Arrival within this many demonstration durations (module docstring).
DEFAULT_ARRIVAL_FACTOR = 2.0
#: Orientation error [deg] to the goal that counts as arrived.
DEFAULT_ARRIVAL_ORI_DEG = 5.0
#: Largest orientation error [deg] to the goal at the demonstration's end time.
DEFAULT_END_ORI_DEG = 10.0
#: Fit options of the second pass over the K candidates (module docstring).
FALLBACK_FIT_OPTIONS = {
    "position_rate_per_duration": 0.0,
    "rate_per_duration": 2.0,
    "orientation_prior_scale": 0.1,
}


@dataclass(frozen=True)
class ReproductionMeasures:
    """What one rollout from the demonstration's start shows (:func:`reproduction_measures`).

    deviation_m : largest distance to the demonstrated path [m].
    orientation_deviation_rad : largest angle to the demonstrated orientation at the nearest
        demonstrated position [rad].
    orientation_lag_rad : largest excess of the rollout's angle to the goal over the
        demonstration's at the nearest demonstrated position [rad] (>= 0).
    arrival_s : time after which the rollout stays arrived (module docstring) [s]; inf if
        it never arrives within the rollout.
    duration_s : the demonstration's duration [s].
    orientation_end_rad : the rollout's angle to its goal orientation at the demonstration's
        end time (``duration_s`` after the start; the last pose if the rollout converged
        before) [rad].
    """

    deviation_m: float
    orientation_deviation_rad: float
    orientation_lag_rad: float
    arrival_s: float
    duration_s: float
    orientation_end_rad: float = float("nan")

    @property
    def arrival_ratio(self) -> float:
        return self.arrival_s / max(self.duration_s, 1e-9)


@dataclass(frozen=True)
class ReproductionReport:
    """Outcome of :func:`fit_reproducing`.

    n_components : K of the returned policy.
    deviation_m : its rollout's largest distance to the demonstrated path [m].
    tolerance_m : the tolerance it was held to [m].
    ok : every check passed (path, orientation path, arrival time).
    tried : ``(K, deviation [m])`` of every fit, in order (nan: that K failed to fit).
    orientation_deviation_rad : the orientation path's largest angle to the demonstration
        [rad] (reported, not checked).
    orientation_lag_rad, orientation_tolerance_rad : the orientation lag and its tolerance
        [rad] (module docstring).
    arrival_ratio, arrival_factor : arrival time over the demo's duration, and its limit.
    orientation_end_rad, end_orientation_tolerance_rad : the angle to the goal orientation at
        the demo's end time and its limit [rad] (module docstring).
    failures : what the returned policy fails, empty when ``ok``.
    fallback : the returned policy was fitted with :data:`FALLBACK_FIT_OPTIONS`.
    labels : (N,) the clustering labels of the returned policy's fit
        (:meth:`~emp_core.ds.policy.Se3Policy.fit_with_labels`; what the elastic step edits;
        of the stacked samples for several demonstrations).
    demo_deviations_m, demo_tolerances_m : path deviation [m] and its tolerance [m] of each
        demonstration (several demonstrations; ``fit_reproducing``).
    """

    n_components: int
    deviation_m: float
    tolerance_m: float
    ok: bool
    tried: tuple[tuple[int, float], ...]
    orientation_deviation_rad: float = float("nan")
    orientation_lag_rad: float = float("nan")
    orientation_tolerance_rad: float = float("nan")
    arrival_ratio: float = float("nan")
    arrival_factor: float = DEFAULT_ARRIVAL_FACTOR
    failures: tuple[str, ...] = ()
    fallback: bool = False
    orientation_end_rad: float = float("nan")
    end_orientation_tolerance_rad: float = float(np.deg2rad(DEFAULT_END_ORI_DEG))
    labels: NDArray[np.int64] = field(
        default_factory=lambda: np.zeros(0, dtype=np.int64), compare=False, repr=False
    )
    demo_deviations_m: tuple[float, ...] = ()
    demo_tolerances_m: tuple[float, ...] = ()

    def summary(self) -> str:
        steps = ", ".join(f"K={k}: {d * 100:.1f} cm" for k, d in self.tried)
        verdict = "within" if self.ok else "NOT within"
        path_ok = self.deviation_m <= self.tolerance_m
        text = (
            f"K={self.n_components}: path reproduced to {self.deviation_m * 100:.1f} cm, "
            f"{'within' if path_ok else 'NOT within'} {self.tolerance_m * 100:.1f} cm; "
            f"orientation lag {np.rad2deg(self.orientation_lag_rad):.1f} deg "
            f"(tolerance {np.rad2deg(self.orientation_tolerance_rad):.1f} deg; "
            f"largest angle to the demo {np.rad2deg(self.orientation_deviation_rad):.1f} deg); "
            f"{np.rad2deg(self.orientation_end_rad):.1f} deg from the goal orientation at the "
            f"demo's end time (limit {np.rad2deg(self.end_orientation_tolerance_rad):.1f} deg); "
            f"arrival at {self.arrival_ratio:.2f} x the demo's duration "
            f"(limit {self.arrival_factor:g}): {verdict} the tolerances"
        )
        if self.fallback:
            text += " with the fallback fit options"
        if self.failures:
            text += " -- failed: " + "; ".join(self.failures)
        return text + f" ({steps})"


def _path_length(X: NDArray[np.float64]) -> float:
    return float(np.sum(np.linalg.norm(np.diff(X, axis=0), axis=1)))


def reproduction_tolerance(
    demo: Demonstration, tol_m: float = DEFAULT_TOL_M, tol_rel: float = DEFAULT_TOL_REL
) -> float:
    """``max(tol_m, tol_rel * path length)`` [m] for ``demo``."""
    return max(float(tol_m), float(tol_rel) * _path_length(np.asarray(demo.positions)))


def reproduction_deviation(
    policy, demo: Demonstration, *, dt: float = 0.01, max_speed: float = DEFAULT_MAX_SPEED
) -> float:
    """Largest distance [m] of the policy's rollout from ``demo``'s start to its path.

    The rollout (:meth:`~emp_core.ds.policy.Se3Policy.rollout`, Euler steps of ``dt`` [s],
    linear speed saturated at ``max_speed`` [m/s]) runs until convergence or 20 times
    the demonstration's duration; each rollout position is compared with the nearest
    demonstration sample.
    """
    return reproduction_measures(policy, demo, dt=dt, max_speed=max_speed).deviation_m


def reproduction_measures(
    policy,
    demo: Demonstration,
    *,
    dt: float = 0.01,
    max_speed: float = DEFAULT_MAX_SPEED,
    arrival_tol_m: float | None = None,
    arrival_ori_deg: float = DEFAULT_ARRIVAL_ORI_DEG,
) -> ReproductionMeasures:
    """Path, orientation-path and arrival measures of the rollout from ``demo``'s start.

    The rollout as in :func:`reproduction_deviation`; ``arrival_tol_m`` [m] defaults to
    :func:`reproduction_tolerance`; see :class:`ReproductionMeasures`.
    """
    from scipy.spatial import cKDTree

    D = np.asarray(demo.positions, dtype=float)
    Qd = np.asarray(demo.quaternions, dtype=float)
    duration = float(demo.t[-1] - demo.t[0])
    max_steps = max(2000, int(20.0 * duration / dt))
    r = policy.rollout(np.asarray(demo.poses[0]), dt=dt, max_steps=max_steps, max_speed=max_speed)
    poses = np.asarray(r.poses)
    X = poses[:, :3]
    dist, idx = cKDTree(D).query(X)
    ori_dev = quaternion_distance(poses[:, 3:], Qd[idx])
    tol_m = reproduction_tolerance(demo) if arrival_tol_m is None else float(arrival_tol_m)
    pos_err = np.linalg.norm(X - np.asarray(policy.position.attractor), axis=1)
    q_goal = np.asarray(policy.orientation.attractor)
    ang_err = np.asarray(quaternion_distance(poses[:, 3:], q_goal), dtype=float)
    lag = float(max(0.0, np.max(ang_err - quaternion_distance(Qd[idx], q_goal))))
    out = np.flatnonzero((pos_err > tol_m) | (ang_err > np.deg2rad(arrival_ori_deg)))
    if out.size == 0:
        arrival = 0.0
    elif out[-1] == poses.shape[0] - 1:
        arrival = float("inf")
    else:
        arrival = float(out[-1] + 1) * float(dt)
    n_end = min(int(round(duration / float(dt))), poses.shape[0] - 1)
    return ReproductionMeasures(
        deviation_m=float(np.max(dist)),
        orientation_deviation_rad=float(np.max(ori_dev)),
        orientation_lag_rad=lag,
        arrival_s=arrival,
        duration_s=duration,
        orientation_end_rad=float(ang_err[n_end]),
    )


def orientation_tolerance(
    demo: Demonstration, tol_deg: float = DEFAULT_ORI_TOL_DEG, tol_rel: float = DEFAULT_ORI_TOL_REL
) -> float:
    """``max(tol_deg, tol_rel * largest angle of the demo to its final orientation)`` [rad]."""
    Q = np.asarray(demo.quaternions, dtype=float)
    span = float(np.max(quaternion_distance(Q, Q[-1])))
    return max(np.deg2rad(float(tol_deg)), float(tol_rel) * span)


def _failures(
    m: ReproductionMeasures, tol_m: float, tol_ori: float, factor: float, tol_end: float
) -> list[str]:
    out = []
    if not m.deviation_m <= tol_m:
        out.append(f"path {m.deviation_m * 100:.1f} cm > {tol_m * 100:.1f} cm")
    if not m.orientation_lag_rad <= tol_ori:
        out.append(
            f"orientation lags the demonstration by {np.rad2deg(m.orientation_lag_rad):.1f} deg "
            f"> {np.rad2deg(tol_ori):.1f} deg"
        )
    if not m.arrival_ratio <= factor:
        out.append(
            f"arrival after {m.arrival_ratio:.2f} x the demo's duration > {factor:g} x"
        )
    if not m.orientation_end_rad <= tol_end:
        out.append(
            f"orientation {np.rad2deg(m.orientation_end_rad):.1f} deg from the goal at the demo's "
            f"end time > {np.rad2deg(tol_end):.1f} deg"
        )
    return out


def fit_reproducing(
    demo: Demonstration | Sequence[Demonstration] | DemoSet,
    *,
    tol: float | None = None,
    candidates: Sequence[int] = DEFAULT_K_CANDIDATES,
    seed: int = 0,
    min_components: int = 1,
    orientation_tol: float | None = None,
    arrival_factor: float = DEFAULT_ARRIVAL_FACTOR,
    end_orientation_tol: float | None = None,
    **fit_options,
):
    """Learn an :class:`~emp_core.ds.policy.Se3Policy` whose rollout reproduces the demo(s).

    Parameters
    ----------
    demo : Demonstration, sequence of Demonstration, or DemoSet
        3D, preprocessed (as for :meth:`Se3Policy.fit`). With several, every check is made
        on each (aligned, :func:`emp_core.data.demo_set.make_demo_set`) demonstration from
        its own start against its own path and tolerances, and a K passes when every
        demonstration passes; the report's single-demo fields are those of the demonstration
        with the largest path deviation relative to its tolerance, ``demo_deviations_m`` and
        ``demo_tolerances_m`` hold every demonstration's, failures are prefixed with the
        demonstration's name.
    tol : float, optional
        Tolerance [m] on :func:`reproduction_deviation`; default
        :func:`reproduction_tolerance` (``max(1 cm, 2 % of the path length)``, per
        demonstration).
    candidates : sequence of int
        K tried in order after the automatic K fails (those <= the automatic K skipped).
    seed : int
        Clustering seed.
    min_components : int
        Smallest K used (default 1): an automatic K below it is replaced by a fit at
        ``min_components`` before the reproduction check (e.g. a floor on the Gaussians
        per metre of path that an elastically adapted policy needs,
        :func:`emp_ros.learn_multistep.learn_multistep_task`).
    orientation_tol : float, optional
        Tolerance [rad] of the orientation path (default :func:`orientation_tolerance`).
    arrival_factor : float
        Arrival within this many demo durations (default :data:`DEFAULT_ARRIVAL_FACTOR`).
    end_orientation_tol : float, optional
        Largest angle [rad] to the goal orientation at the demo's end time (default
        :data:`DEFAULT_END_ORI_DEG`).
    **fit_options
        Passed to :meth:`Se3Policy.fit` (``p_method``, ``orientation_dt``, ...).

    Returns
    -------
    (Se3Policy, ReproductionReport)
        The first policy that passes every check, else the best attempt (fewest failed
        checks, then smallest path deviation). Its ``meta`` records
        ``reproduction_deviation_m`` and the report's ``failures``; the report's ``labels``
        are the clustering labels of its fit.

    Raises
    ------
    InvalidInputError
        ``tol``, ``orientation_tol``, ``arrival_factor`` or ``end_orientation_tol`` not
        positive, a candidate K < 1 or ``min_components`` < 1.
    EmpError
        The automatic fit itself fails (as :meth:`Se3Policy.fit` raises).
    """
    from .policy import Se3Policy

    dset = make_demo_set(demo)
    demos = dset.demos
    tols = [reproduction_tolerance(d) if tol is None else float(tol) for d in demos]
    if not all(np.isfinite(v) and v > 0.0 for v in tols):
        raise InvalidInputError(f"Expected tol > 0 [m], got {tol}")
    ks = [int(k) for k in candidates]
    if any(k < 1 for k in ks):
        raise InvalidInputError(f"Expected candidate K >= 1, got {list(candidates)}")
    if (
        isinstance(min_components, bool)
        or not isinstance(min_components, int | np.integer)
        or (min_components < 1)
    ):
        raise InvalidInputError(f"Expected an integer min_components >= 1, got {min_components!r}")
    tol_oris = [
        orientation_tolerance(d) if orientation_tol is None else float(orientation_tol)
        for d in demos
    ]
    factor = float(arrival_factor)
    tol_end = (
        float(np.deg2rad(DEFAULT_END_ORI_DEG))
        if end_orientation_tol is None
        else float(end_orientation_tol)
    )
    if not all(np.isfinite(v) and v > 0.0 for v in (*tol_oris, factor, tol_end)):
        raise InvalidInputError(
            f"Expected orientation_tol > 0 [rad], arrival_factor > 0 and end_orientation_tol > 0 "
            f"[rad], got {orientation_tol}, {arrival_factor}, {end_orientation_tol}"
        )
    tried: list[tuple[int, float]] = []
    best = None  # (n failures, deviation, policy, measures, failures, fallback, labels)

    def consider(fitted, fallback):
        nonlocal best
        pol, labels = fitted
        ms = [reproduction_measures(pol, d) for d in demos]
        fails = []
        for d, mi, t_m, t_o in zip(demos, ms, tols, tol_oris, strict=True):
            own = _failures(mi, t_m, t_o, factor, tol_end)
            fails += [f"{d.name}: {f}" for f in own] if len(demos) > 1 else own
        worst = int(np.argmax([mi.deviation_m / t_m for mi, t_m in zip(ms, tols, strict=True)]))
        m = ms[worst]
        tried.append((pol.n_components, m.deviation_m))
        key = (len(fails), m.deviation_m)
        if best is None or key < (len(best[4]), best[1]):
            best = (len(fails), m.deviation_m, pol, m, fails, fallback, labels, worst, ms)
        return not fails

    for fallback, extra in ((False, {}), (True, FALLBACK_FIT_OPTIONS)):
        opts = {**fit_options, **extra}
        try:
            first = Se3Policy.fit_with_labels(dset, n_components=None, seed=seed, **opts)
            if first[0].n_components < min_components:
                first = Se3Policy.fit_with_labels(
                    dset, n_components=int(min_components), seed=seed, **opts
                )
        except EmpError:
            if not fallback:
                raise
            break
        k_first = first[0].n_components
        if consider(first, fallback):
            break
        done = False
        for k in ks:
            if k <= k_first:
                continue
            try:
                cand = Se3Policy.fit_with_labels(dset, n_components=k, seed=seed, **opts)
            except EmpError:
                tried.append((k, float("nan")))
                continue
            if consider(cand, fallback):
                done = True
                break
        if done:
            break
    assert best is not None
    _, dev, policy, m, fails, fallback, labels, worst, ms = best
    policy.meta["reproduction_deviation_m"] = dev
    policy.meta["reproduction_failures"] = list(fails)
    report = ReproductionReport(
        n_components=policy.n_components,
        deviation_m=dev,
        tolerance_m=tols[worst],
        ok=not fails,
        tried=tuple(tried),
        orientation_deviation_rad=m.orientation_deviation_rad,
        orientation_lag_rad=m.orientation_lag_rad,
        orientation_tolerance_rad=tol_oris[worst],
        arrival_ratio=m.arrival_ratio,
        arrival_factor=factor,
        failures=tuple(fails),
        fallback=fallback,
        orientation_end_rad=m.orientation_end_rad,
        end_orientation_tolerance_rad=tol_end,
        labels=labels,
        demo_deviations_m=tuple(mi.deviation_m for mi in ms),
        demo_tolerances_m=tuple(tols),
    )
    return policy, report

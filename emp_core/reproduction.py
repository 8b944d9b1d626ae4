"""Choosing the number of Gaussians K by how well the learned policy reproduces the demo.

The clustering (:func:`emp_core.gmm.fit_damm`) picks K from the demonstration's geometry
alone. On the se3_demos that K reproduces the demonstrated path to 3-7 mm, but on a
demonstration with a sharp corner -- the camera-recorded sim book placing: up, across,
then 15 cm straight down into a rack slot -- it merges the corner away (K = 4): the
policy rolled out from the demo's start cuts the corner and dives 10-12 cm below the
goal through the rack before it comes back up to the attractor. Certified convergent,
and wrong. A robot following it pushes its fingers onto the rack's dividers and stalls.

:func:`fit_reproducing` therefore checks the policy the way it will be used: roll it
out from the demonstration's start (:meth:`~emp_core.policy.Se3Policy.rollout`, Euler
steps of ``dt``, speed saturated as the policy node does) and measure the largest
distance of the rollout to the demonstrated path (nearest demonstration sample). If it
exceeds ``tol`` (default ``max(1 cm, 2 % of the path length)``) it tries the larger
candidate K in order and keeps the first that reproduces the path; if none does, the
one with the smallest deviation (the report says so). The extra fits cost tens of
milliseconds each (a K = 16 fit of a 4 s demo: ~30 ms).

Measured (max deviation, automatic K -> chosen K): sim book placing (camera-recorded,
0.73 m path) 10.0 cm at K = 4 -> 0.8 cm at K = 14; se3_demos book_placing 0.4 cm,
bottle2shelf 0.7 cm, pouring_clfd 0.7 cm, umi_traj1 0.3 cm, all at the automatic K
(unchanged). The deviation is not monotone in K (pouring_clfd: 0.6 cm at K = 12,
15 cm at K = 14), hence "first candidate that passes" rather than "more is better".
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .demo import Demonstration
from .exceptions import EmpError, InvalidInputError

__all__ = [
    "DEFAULT_K_CANDIDATES",
    "DEFAULT_TOL_M",
    "DEFAULT_TOL_REL",
    "ReproductionReport",
    "fit_reproducing",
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


@dataclass(frozen=True)
class ReproductionReport:
    """Outcome of :func:`fit_reproducing`.

    n_components : K of the returned policy.
    deviation_m : its rollout's largest distance to the demonstrated path [m].
    tolerance_m : the tolerance it was held to [m].
    ok : ``deviation_m <= tolerance_m``.
    tried : ``(K, deviation [m])`` of every fit, in order (nan: that K failed to fit).
    """

    n_components: int
    deviation_m: float
    tolerance_m: float
    ok: bool
    tried: tuple[tuple[int, float], ...]

    def summary(self) -> str:
        steps = ", ".join(f"K={k}: {d * 100:.1f} cm" for k, d in self.tried)
        verdict = "within" if self.ok else "NOT within"
        return (
            f"K={self.n_components}: path reproduced to {self.deviation_m * 100:.1f} cm, "
            f"{verdict} {self.tolerance_m * 100:.1f} cm ({steps})"
        )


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

    The rollout (:meth:`~emp_core.policy.Se3Policy.rollout`, Euler steps of ``dt`` [s],
    linear speed saturated at ``max_speed`` [m/s]) runs until convergence or 20 times
    the demonstration's duration; each rollout position is compared with the nearest
    demonstration sample.
    """
    from scipy.spatial import cKDTree

    D = np.asarray(demo.positions, dtype=float)
    duration = float(demo.t[-1] - demo.t[0])
    max_steps = max(2000, int(20.0 * duration / dt))
    r = policy.rollout(np.asarray(demo.poses[0]), dt=dt, max_steps=max_steps, max_speed=max_speed)
    X = np.asarray(r.poses)[:, :3]
    dist, _ = cKDTree(D).query(X)
    return float(np.max(dist))


def fit_reproducing(
    demo: Demonstration,
    *,
    tol: float | None = None,
    candidates: Sequence[int] = DEFAULT_K_CANDIDATES,
    seed: int = 0,
    min_components: int = 1,
    **fit_options,
):
    """Learn an :class:`~emp_core.policy.Se3Policy` whose rollout reproduces the demo.

    Parameters
    ----------
    demo : Demonstration
        3D, preprocessed (as for :meth:`Se3Policy.fit`).
    tol : float, optional
        Tolerance [m] on :func:`reproduction_deviation`; default
        :func:`reproduction_tolerance` (``max(1 cm, 2 % of the path length)``).
    candidates : sequence of int
        K tried in order after the automatic K fails (those <= the automatic K skipped).
    seed : int
        Clustering seed.
    min_components : int
        Smallest K used (default 1): an automatic K below it is replaced by a fit at
        ``min_components`` before the reproduction check (e.g. a floor on the Gaussians
        per metre of path that an elastically adapted policy needs,
        :func:`emp_ros.learn_multistep.learn_multistep_task`).
    **fit_options
        Passed to :meth:`Se3Policy.fit` (``p_method``, ``orientation_dt``, ...).

    Returns
    -------
    (Se3Policy, ReproductionReport)
        The first policy within ``tol``, else the one with the smallest deviation. Its
        ``meta`` records ``reproduction_deviation_m``.

    Raises
    ------
    InvalidInputError
        ``tol`` not positive, a candidate K < 1 or ``min_components`` < 1.
    EmpError
        The automatic fit itself fails (as :meth:`Se3Policy.fit` raises).
    """
    from .policy import Se3Policy

    tolerance = reproduction_tolerance(demo) if tol is None else float(tol)
    if not np.isfinite(tolerance) or tolerance <= 0.0:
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
    policy = Se3Policy.fit(demo, n_components=None, seed=seed, **fit_options)
    if policy.n_components < min_components:
        policy = Se3Policy.fit(demo, n_components=int(min_components), seed=seed, **fit_options)
    best = (reproduction_deviation(policy, demo), policy)
    tried = [(policy.n_components, best[0])]
    if best[0] > tolerance:
        for k in ks:
            if k <= tried[0][0]:
                continue
            try:
                cand = Se3Policy.fit(demo, n_components=k, seed=seed, **fit_options)
            except EmpError:
                tried.append((k, float("nan")))
                continue
            dev = reproduction_deviation(cand, demo)
            tried.append((cand.n_components, dev))
            if dev < best[0]:
                best = (dev, cand)
            if dev <= tolerance:
                break
    dev, policy = best
    policy.meta["reproduction_deviation_m"] = dev
    report = ReproductionReport(
        n_components=policy.n_components,
        deviation_m=dev,
        tolerance_m=tolerance,
        ok=dev <= tolerance,
        tried=tuple(tried),
    )
    return policy, report

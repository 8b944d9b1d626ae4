"""The obstacles the policy avoids: fixed ones from a parameter, tracked ones from pose streams.

Pure logic, used by the policy node (``emp_ros.policy_node``):

* :func:`parse_obstacles` reads the ``obstacles`` parameter (YAML or JSON): spheres
  ``{name, center, radius}`` and ellipsoids ``{name, center, axes, orientation}``, an optional
  ``margin`` [m] each; an entry with ``topic: true`` (or without ``center``) is *tracked*: it
  follows a pose stream and is ignored until its first pose.
* :class:`ObstacleSet` keeps one :class:`TrackedObstacle` per entry. A tracked obstacle's
  velocity [m/s] (base frame) is the finite difference of consecutive accepted poses, low-pass
  filtered (``v <- (v + raw) / 2``), and zeroed once its stream is older than the pose age limit
  (:meth:`ObstacleSet.expire`): a lost obstacle is treated as standing still, not as moving on.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from emp_core.control.obstacles import EllipsoidObstacle, Obstacle, SphereObstacle

__all__ = ["parse_obstacles", "TrackedObstacle", "ObstacleSet"]

#: Smallest stamp step [s] between two poses that gives a velocity estimate.
_MIN_VELOCITY_DT = 1e-4


def parse_obstacles(text: str, default_margin: float) -> list[tuple[str, Obstacle, bool]]:
    """Obstacle specs from the ``obstacles`` parameter -> list of (name, template, tracked).

    ``template`` is the obstacle as given (a tracked one without ``center`` sits at the origin
    until its first pose). ``default_margin`` [m] applies where an entry gives no ``margin``.
    A mapping ``{name: spec}`` is read as a list of named entries; empty text gives no obstacle.

    Raises
    ------
    ValueError
        The text is not YAML/JSON, or an entry is not a sphere or an ellipsoid (the message
        names the entry).
    """
    import yaml

    if not text.strip():
        return []
    try:
        spec = yaml.safe_load(text)  # JSON is YAML
    except yaml.YAMLError as exc:
        raise ValueError(f"parameter obstacles: not YAML/JSON: {exc}") from exc
    if isinstance(spec, dict):
        bad = [k for k, v in spec.items() if not isinstance(v, dict)]
        if bad:
            raise ValueError(f"parameter obstacles: the spec of {bad[0]!r} is not a mapping")
        spec = [{"name": k, **v} for k, v in spec.items()]
    if not isinstance(spec, list):
        raise ValueError(
            "parameter obstacles: expected a list of obstacles (or a mapping name -> spec)"
        )
    out: list[tuple[str, Obstacle, bool]] = []
    for i, e in enumerate(spec):
        if not isinstance(e, dict):
            raise ValueError(f"parameter obstacles: entry {i} is not a mapping")
        name = str(e.get("name", f"obstacle{i}"))
        tracked = bool(e.get("topic", "center" not in e))
        center = e.get("center", [0.0, 0.0, 0.0])
        try:
            margin = float(e.get("margin", default_margin))
            template: Obstacle
            if "radius" in e:
                template = SphereObstacle(center, float(e["radius"]), margin)
            elif "axes" in e:
                template = EllipsoidObstacle(
                    center, e["axes"], e.get("orientation", [0.0, 0.0, 0.0, 1.0]), margin
                )
            else:
                raise ValueError("needs a radius (sphere) or axes (ellipsoid)")
        except (ValueError, TypeError) as exc:
            raise ValueError(f"parameter obstacles: entry {i} ({name!r}): {exc}") from exc
        out.append((name, template, tracked))
    return out


@dataclass
class TrackedObstacle:
    """One obstacle entry and what is known of it now.

    ``obstacle`` is the obstacle in use (its pose and velocity): the template itself for a fixed
    one, None for a tracked one before its first pose. ``stamp`` [s] is the time of the last
    accepted pose, ``velocity`` (3,) [m/s] its filtered velocity in the base frame.
    """

    template: Obstacle
    tracked: bool
    obstacle: Obstacle | None = None
    stamp: float | None = None
    velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        if not self.tracked and self.obstacle is None:
            self.obstacle = self.template


class ObstacleSet:
    """Every obstacle of the ``obstacles`` parameter; :attr:`active` the ones to avoid now.

    Parameters
    ----------
    specs : list of (name, template, tracked)
        As returned by :func:`parse_obstacles`.
    """

    def __init__(self, specs: list[tuple[str, Obstacle, bool]]) -> None:
        self.entries = {
            name: TrackedObstacle(template, tracked) for name, template, tracked in specs
        }
        self.active: tuple[Obstacle, ...] = ()
        self._rebuild()

    def __len__(self) -> int:
        return len(self.entries)

    @property
    def tracked_names(self) -> list[str]:
        """Names of the obstacles that follow a pose stream, in parameter order."""
        return [name for name, e in self.entries.items() if e.tracked]

    def _rebuild(self) -> None:
        self.active = tuple(e.obstacle for e in self.entries.values() if e.obstacle is not None)

    def update(self, name: str, pose: NDArray[np.float64], stamp: float) -> None:
        """Move tracked obstacle ``name`` to ``pose`` (7,) (base frame, unit quaternion) at
        ``stamp`` [s], updating its filtered velocity."""
        e = self.entries[name]
        old, last = e.obstacle, e.stamp
        vel = e.velocity
        if old is not None and last is not None and stamp - last > _MIN_VELOCITY_DT:
            raw = (pose[:3] - old.center) / (stamp - last)
            vel = 0.5 * vel + 0.5 * raw if np.all(np.isfinite(raw)) else vel
        template = e.template
        obs: Obstacle
        if isinstance(template, EllipsoidObstacle):
            obs = EllipsoidObstacle(pose[:3], template.axes, pose[3:].copy(), template.margin, vel)
        else:
            obs = template.translated(pose[:3], vel)
        e.obstacle, e.stamp, e.velocity = obs, stamp, vel
        self._rebuild()

    def expire(self, now: float, max_age: float) -> bool:
        """Zero the velocity of every obstacle whose last pose is older than ``max_age`` [s] at
        ``now`` [s] (``max_age <= 0``: never). True if one changed."""
        changed = False
        for e in self.entries.values():
            if (
                e.obstacle is not None
                and e.stamp is not None
                and max_age > 0
                and now - e.stamp > max_age
                and np.any(e.velocity != 0.0)
            ):
                e.velocity = np.zeros(3)
                e.obstacle = e.obstacle.translated(e.obstacle.center, e.velocity)
                changed = True
        if changed:
            self._rebuild()
        return changed

    def min_gamma(self, x: NDArray[np.float64]) -> float | None:
        """Smallest distance function of the active obstacles at ``x`` (3,) [m] (1 = on a
        margin-inflated boundary); None without an active obstacle."""
        if not self.active:
            return None
        return min(float(o._gamma_grad(x)[0]) for o in self.active)

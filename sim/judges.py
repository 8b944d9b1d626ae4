"""Simulator-side success judges of the Table II tasks (:mod:`benchmarks.table2`).

The judges look at ground-truth PyBullet state (object poses, velocities, contacts), never
at the policy. Poses are (7,) = (x, y, z, qx, qy, qz, qw) in ``fr3_link0`` [m], quaternions
scalar last.

* Book placing (:class:`RackGeometry`, :func:`book_in_slot`, :class:`BookEntryMonitor`):
  the rack frame has x pointing into the rack from its front opening (at ``x = -depth/2``),
  y across the slots, z up from the bottom of the base plate. Success = the book rests in
  the target slot (centre inside the slot's footprint, standing on the base plate, upright
  within ``max_tilt``, at rest, not held) AND it entered through the front opening without
  touching the rack before insertion (:class:`BookEntryMonitor`: any book-rack contact
  before the book's centre is ``insert_depth`` [m] past the front plane inside the slot
  is a collision; entering the rack's footprint other than through the front opening below
  the divider tops is a failure too).
* Cube pouring (:class:`PotGeometry`, :func:`count_in_pot`, :func:`cup_at_start`): a cube
  counts when its centre is inside the pot's inner footprint below the wall tops; the cup
  must stand upright (tilt < ``max_tilt``) within ``max_offset`` [m] of its start place
  (the stand's top centre), at rest and not held.
* Diagnostics (:class:`RobotContactLog`): which robot links touched which scene objects,
  and when -- the failure reasons name the collisions (e.g. the forearm resting on the pot).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.poses import relative_pose
from emp_core.geometry.rotations import check_pose, matrix_from_quaternion

__all__ = [
    "RackGeometry",
    "PotGeometry",
    "RobotContactLog",
    "Verdict",
    "tilt_angle",
    "book_in_slot",
    "BookEntryMonitor",
    "count_in_pot",
    "cup_at_start",
    "REST_SPEED",
    "object_speeds",
]

REST_SPEED = 0.01  # [m/s] "at rest"


@dataclass(frozen=True)
class Verdict:
    """``ok`` and a human-readable ``reason`` (empty when ok)."""

    ok: bool
    reason: str = ""


@dataclass(frozen=True)
class RackGeometry:
    """Rack and book dimensions in the rack frame (module docstring) [m].

    Attributes
    ----------
    depth : rack depth along x (front opening at ``-depth/2``).
    slot_y : y of the target slot's centre.
    slot_width : free width of the slot (between the dividers).
    floor_z : height of the base plate's top face.
    divider_top : height of the divider tops.
    book_size : (3,) book extents (depth along x, thickness along y, height along z).
    insert_depth : the book counts as inserted when its centre is this far past the front.
    max_tilt : [rad] largest tilt of a resting book.
    """

    depth: float = 0.20
    slot_y: float = -0.075
    slot_width: float = 0.065
    floor_z: float = 0.01
    divider_top: float = 0.17
    book_size: tuple[float, float, float] = (0.16, 0.03, 0.22)
    insert_depth: float = 0.06
    max_tilt: float = float(np.deg2rad(12.0))


@dataclass(frozen=True)
class PotGeometry:
    """Pot inner footprint (x, y) [m] and wall top [m] in the pot frame (bottom centre)."""

    inner: tuple[float, float] = (0.20, 0.20)
    wall_top: float = 0.08


def tilt_angle(pose: npt.ArrayLike) -> float:
    """Angle [rad] between the object's z axis and the world's vertical."""
    p = check_pose(pose, name="pose")
    return float(np.arccos(np.clip(matrix_from_quaternion(p[3:])[2, 2], -1.0, 1.0)))


def book_in_slot(
    book_pose: npt.ArrayLike,
    rack_pose: npt.ArrayLike,
    geometry: RackGeometry = RackGeometry(),
    *,
    speed: float = 0.0,
    held: bool = False,
) -> Verdict:
    """Is the book resting in the target slot? (Poses (7,) in ``fr3_link0``; speed [m/s].)"""
    b = check_pose(book_pose, name="book pose")
    r = check_pose(rack_pose, name="rack pose")
    g = geometry
    rel = relative_pose(b, r)
    half_free = (g.slot_width - g.book_size[1]) / 2.0 + 0.005
    if held:
        return Verdict(False, "book still held")
    if abs(rel[1] - g.slot_y) > half_free:
        return Verdict(False, f"book not in the slot (lateral offset {rel[1] - g.slot_y:+.3f} m)")
    if not (-g.depth / 2.0 + g.insert_depth < rel[0] < g.depth / 2.0):
        return Verdict(False, f"book not in the slot (depth {rel[0]:+.3f} m in the rack frame)")
    z_rest = g.floor_z + g.book_size[2] / 2.0
    if abs(rel[2] - z_rest) > 0.015:
        return Verdict(False, f"book not standing on the rack floor (z {rel[2]:.3f} m)")
    tilt = tilt_angle(b)
    if tilt > g.max_tilt:
        return Verdict(False, f"book tilted {np.rad2deg(tilt):.0f} deg")
    if speed > REST_SPEED:
        return Verdict(False, f"book still moving ({speed:.3f} m/s)")
    return Verdict(True)


class BookEntryMonitor:
    """Watches the book's way into the rack (call :meth:`update` every few physics steps).

    Parameters
    ----------
    sim : FrankaSim
    book, rack : object names
    geometry : RackGeometry
    """

    def __init__(self, sim, book: str = "book", rack: str = "rack",
                 geometry: RackGeometry = RackGeometry()) -> None:
        self._sim = sim
        self._book = sim._object_id(book)
        self._rack = sim._object_id(rack)
        self._book_name, self._rack_name = book, rack
        self.geometry = geometry
        self.inserted = False
        self.collision: str | None = None
        self.wrong_entry: str | None = None
        self._was_inside = False

    def update(self) -> None:
        """Check contacts and the entry path at the current simulator state."""
        s, g = self._sim, self.geometry
        rel = relative_pose(s.object_pose(self._book_name), s.object_pose(self._rack_name))
        front = -g.depth / 2.0
        in_slot_y = abs(rel[1] - g.slot_y) < g.slot_width / 2.0
        bottom = rel[2] - g.book_size[2] / 2.0
        rack_half_w = 0.5 * 0.235
        over = abs(rel[1]) < rack_half_w and front < rel[0] < -front
        inside = over and bottom < g.divider_top
        if inside and not self._was_inside and not self.inserted and self.wrong_entry is None:
            # entering the rack volume: legal only across the front plane, in the slot
            if not (rel[0] < front + g.insert_depth and in_slot_y):
                self.wrong_entry = (f"book entered the rack not through the slot's front opening "
                                    f"(at {np.round(rel[:3], 3).tolist()} in the rack frame)")
        self._was_inside = inside
        if not self.inserted and inside and in_slot_y and rel[0] > front + g.insert_depth:
            self.inserted = True
        if self.inserted or self.collision is not None:
            return
        pts = s._pb.getContactPoints(self._book, self._rack, physicsClientId=s.client)
        if pts:
            self.collision = (f"book hit the rack before insertion (book at "
                              f"{np.round(rel[:3], 3).tolist()} in the rack frame)")

    def verdict(self) -> Verdict:
        """Failure from the entry path (collision / wrong entry), else ok."""
        if self.collision is not None:
            return Verdict(False, self.collision)
        if self.wrong_entry is not None:
            return Verdict(False, self.wrong_entry)
        return Verdict(True)


def count_in_pot(
    cube_poses: Sequence[npt.ArrayLike] | NDArray[np.float64],
    pot_pose: npt.ArrayLike,
    geometry: PotGeometry = PotGeometry(),
) -> int:
    """Number of cubes (poses (n, 7) in ``fr3_link0``) whose centres are inside the pot."""
    pot = check_pose(pot_pose, name="pot pose")
    n = 0
    for i, c in enumerate(cube_poses):
        rel = relative_pose(check_pose(c, name=f"cube pose {i}"), pot)
        if (abs(rel[0]) < geometry.inner[0] / 2.0 and abs(rel[1]) < geometry.inner[1] / 2.0
                and 0.0 < rel[2] < geometry.wall_top):
            n += 1
    return n


def cup_at_start(
    cup_pose: npt.ArrayLike,
    start_pose: npt.ArrayLike,
    *,
    speed: float = 0.0,
    held: bool = False,
    max_offset: float = 0.02,
    max_tilt: float = float(np.deg2rad(10.0)),
) -> Verdict:
    """Is the cup upright at its start place? (Poses (7,) in ``fr3_link0``; speed [m/s].)"""
    c = check_pose(cup_pose, name="cup pose")
    s = check_pose(start_pose, name="start pose")
    if max_offset <= 0.0 or max_tilt <= 0.0:
        raise InvalidInputError("Expected max_offset > 0 [m] and max_tilt > 0 [rad]")
    if held:
        return Verdict(False, "cup still held")
    tilt = tilt_angle(c)
    if tilt > max_tilt:
        return Verdict(False, f"cup not upright (tilted {np.rad2deg(tilt):.0f} deg)")
    off = float(np.linalg.norm(c[:3] - s[:3]))
    if off > max_offset:
        return Verdict(False, f"cup {off * 100:.1f} cm from its start place")
    if speed > REST_SPEED:
        return Verdict(False, f"cup still moving ({speed:.3f} m/s)")
    return Verdict(True)


class RobotContactLog:
    """First contact time of every (robot link, scene object) pair during a trial.

    Parameters
    ----------
    sim : sim.robot.FrankaSim
    ignore : sequence of str
        Objects whose contacts are expected (the graspable ones: the fingers hold them).
    """

    def __init__(self, sim, ignore: Sequence[str] = ()) -> None:
        self._sim = sim
        ids = dict(sim._object_ids)
        self._names = {i: n for n, i in ids.items() if n not in set(ignore)}
        self.first: dict[tuple[int, str], float] = {}

    def update(self, t: float) -> None:
        """Record the contacts at the current simulator state (``t`` [s]: the trial's time)."""
        s = self._sim
        for c in s._pb.getContactPoints(bodyA=s.robot, physicsClientId=s.client):
            name = self._names.get(c[2])
            if name is not None:
                self.first.setdefault((int(c[3]), name), float(t))

    def reasons(self) -> list[str]:
        """One line per object touched: the links and the first contact time."""
        by_obj: dict[str, list[tuple[float, int]]] = {}
        for (link, name), t in self.first.items():
            by_obj.setdefault(name, []).append((t, link))
        out = []
        for name in sorted(by_obj):
            hits = sorted(by_obj[name])
            links = ", ".join(str(link) for _, link in hits)
            out.append(f"collision: robot link(s) {links} touched {name} (first at "
                       f"{hits[0][0]:.1f} s)")
        return out


def object_speeds(sim, names: Sequence[str]) -> Mapping[str, float]:
    """name -> linear speed [m/s] of the :class:`~sim.robot.FrankaSim` objects ``names``."""
    out = {}
    for n in names:
        lin, _ = sim._pb.getBaseVelocity(sim._object_id(n), physicsClientId=sim.client)
        out[n] = float(np.linalg.norm(lin))
    return out

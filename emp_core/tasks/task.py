"""Task description of an elastic policy: which object frames constrain its start and end.

A :class:`Task` says where the motion must start and end relative to tracked objects:

* start: either ``{"type": "robot"}`` -- the motion starts wherever the end-effector is
  when the policy is adapted (the robot's current pose is passed to ``adapt``) -- or
  ``{"type": "object", "object": name, "keypose": (7,)}`` -- the start end-effector pose
  is fixed in that object's frame;
* end: ``{"object": name, "keypose": (7,)}`` -- the target end-effector pose in that
  object's frame (for a demonstration: its final pose expressed in the object frame);
* ``nominal_object_poses``: each object's pose in the base frame when the demonstration
  was recorded.

Poses are (7,) = (x, y, z, qx, qy, qz, qw) [m], quaternions scalar last. A keypose is the
end-effector pose in the object frame (``ee2object``); the object poses are
``object2base``, so the end-effector pose in the base frame is
``ee2base = object2base * ee2object``.

Files (:meth:`Task.save` / :meth:`Task.load`, ``.yaml``/``.yml`` or ``.json``)::

    format: emp-task
    version: 1
    name: book_placing
    start: {type: object, object: table, keypose: [x, y, z, qx, qy, qz, qw]}   # or {type: robot}
    end: {object: shelf, keypose: [x, y, z, qx, qy, qz, qw]}
    nominal_object_poses: {table: [...7], shelf: [...7]}
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml
from numpy.typing import NDArray

from emp_core.data.demonstration import Demonstration
from emp_core.exceptions import InvalidInputError, PolicyFileError
from emp_core.geometry.poses import compose_poses, relative_pose
from emp_core.geometry.rotations import check_pose
from emp_core.geometry.symmetry import parse_symmetries

__all__ = [
    "StartConstraint",
    "EndConstraint",
    "Task",
    "task_from_demo",
    "TASK_FILE_VERSION",
]

TASK_FILE_VERSION = 1
_FORMAT = "emp-task"


def _readonly_pose(p: npt.ArrayLike, name: str) -> NDArray[np.float64]:
    arr = check_pose(p, name=name)
    if arr[6] < 0.0:
        arr[3:] = -arr[3:]
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class StartConstraint:
    """Where the motion starts.

    Attributes
    ----------
    type : {"robot", "object"}
    object : name of the start object (``type == "object"``), else None.
    keypose : (7,) start end-effector pose in the object frame (``type == "object"``), else None.
    """

    type: str
    object: str | None = None
    keypose: NDArray[np.float64] | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if self.type == "robot":
            if self.object is not None or self.keypose is not None:
                raise InvalidInputError("A 'robot' start constraint takes no object or keypose")
            return
        if self.type != "object":
            raise InvalidInputError(
                f"Expected start constraint type 'robot' or 'object', got {self.type!r}"
            )
        if not isinstance(self.object, str) or not self.object:
            raise InvalidInputError("An 'object' start constraint needs a non-empty object name")
        if self.keypose is None:
            raise InvalidInputError("An 'object' start constraint needs a keypose (7,)")
        object.__setattr__(self, "keypose", _readonly_pose(self.keypose, "start keypose"))

    def to_dict(self) -> dict[str, Any]:
        if self.type == "robot":
            return {"type": "robot"}
        assert self.keypose is not None  # guaranteed by __post_init__
        return {"type": "object", "object": self.object, "keypose": self.keypose.tolist()}


@dataclass(frozen=True)
class EndConstraint:
    """Where the motion ends: the end-effector ``keypose`` (7,) in the frame of ``object``."""

    object: str
    keypose: NDArray[np.float64] = field(compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.object, str) or not self.object:
            raise InvalidInputError("An end constraint needs a non-empty object name")
        object.__setattr__(self, "keypose", _readonly_pose(self.keypose, "end keypose"))

    def to_dict(self) -> dict[str, Any]:
        return {"object": self.object, "keypose": self.keypose.tolist()}


@dataclass(frozen=True, eq=False)
class Task:
    """Start and end constraints of an elastic policy (see the module docstring).

    Parameters
    ----------
    start : StartConstraint
    end : EndConstraint
    nominal_object_poses : mapping name -> (7,)
        ``object2base`` of every constraining object at demonstration time. Stored as a
        read-only mapping of read-only arrays.
    name : str
    symmetries : mapping name -> group, optional
        Objects of the task whose shape has a symmetry (groups of
        :mod:`emp_core.geometry.symmetry`, e.g. ``{"cube_b": "cube"}``): a pose of such an object
        stands for every symmetric equivalent, and whoever feeds poses to the task's adapter
        maps them to the equivalent nearest the demonstration's
        (:class:`emp_core.control.policy_serving.ObjectSymmetries`). Groups ``"none"`` are
        dropped; a name the task does not use raises InvalidInputError.
    """

    start: StartConstraint
    end: EndConstraint
    nominal_object_poses: Mapping[str, NDArray[np.float64]]
    name: str = ""
    symmetries: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.start, StartConstraint):
            raise InvalidInputError(
                f"Expected start to be a StartConstraint, got {type(self.start).__name__}"
            )
        if not isinstance(self.end, EndConstraint):
            raise InvalidInputError(
                f"Expected end to be an EndConstraint, got {type(self.end).__name__}"
            )
        if not isinstance(self.nominal_object_poses, Mapping):
            raise InvalidInputError(
                "Expected nominal_object_poses to be a mapping name -> pose (7,)"
            )
        poses = {
            str(k): _readonly_pose(v, f"nominal pose of object {k!r}")
            for k, v in self.nominal_object_poses.items()
        }
        for nm in self.objects:
            if nm not in poses:
                raise InvalidInputError(f"Task uses object {nm!r} but gives no nominal pose for it")
        object.__setattr__(self, "nominal_object_poses", MappingProxyType(poses))
        groups = {k: g for k, g in parse_symmetries(dict(self.symmetries)).items() if g != "none"}
        unknown = sorted(k for k in groups if k not in self.objects)
        if unknown:
            raise InvalidInputError(
                f"Task symmetries name {unknown}, which the task does not use; "
                f"its objects: {list(self.objects)}"
            )
        object.__setattr__(self, "symmetries", MappingProxyType(groups))

    # ------------------------------------------------------------------ queries
    @property
    def objects(self) -> tuple[str, ...]:
        """Names of the objects the task depends on (end object first)."""
        names = [self.end.object]
        if self.start.type == "object" and self.start.object != self.end.object:
            names.append(str(self.start.object))
        return tuple(names)

    def end_pose(self, object_poses: Mapping[str, NDArray[np.float64]]) -> NDArray[np.float64]:
        """Target end-effector pose (7,) in the base frame for the given ``object2base`` poses.

        ``object_poses`` must hold the end object's pose (7,), unit quaternion (unchecked).
        """
        return compose_poses(object_poses[self.end.object], self.end.keypose)

    def start_pose(
        self,
        object_poses: Mapping[str, NDArray[np.float64]],
        robot_pose: NDArray[np.float64] | None,
    ) -> NDArray[np.float64] | None:
        """Start end-effector pose (7,) in the base frame (None: robot start, no robot pose)."""
        if self.start.type == "robot":
            return None if robot_pose is None else np.array(robot_pose, dtype=float)
        assert self.start.keypose is not None
        return compose_poses(object_poses[str(self.start.object)], self.start.keypose)

    def nominal_end_pose(self) -> NDArray[np.float64]:
        return self.end_pose(self.nominal_object_poses)

    def nominal_start_pose(self) -> NDArray[np.float64] | None:
        """Start pose at the nominal object poses (None for a robot start)."""
        return self.start_pose(self.nominal_object_poses, None)

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict[str, Any]:
        out = {
            "format": _FORMAT,
            "version": TASK_FILE_VERSION,
            "name": self.name,
            "start": self.start.to_dict(),
            "end": self.end.to_dict(),
            "nominal_object_poses": {k: v.tolist() for k, v in self.nominal_object_poses.items()},
        }
        if self.symmetries:  # optional key: files of tasks without symmetries are unchanged
            out["symmetries"] = dict(self.symmetries)
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Task:
        """Inverse of :meth:`to_dict`; raises PolicyFileError on malformed content."""
        if not isinstance(d, Mapping):
            raise PolicyFileError(f"task file content must be a mapping, got {type(d).__name__}")
        if d.get("format") != _FORMAT:
            raise PolicyFileError(f"not an {_FORMAT} file (format={d.get('format')!r})")
        if d.get("version") != TASK_FILE_VERSION:
            raise PolicyFileError(
                f"unsupported task file version {d.get('version')!r} "
                f"(this code reads version {TASK_FILE_VERSION})"
            )
        try:
            s = d["start"]
            e = d["end"]
            if s.get("type") == "robot":
                start = StartConstraint("robot")
            else:
                start = StartConstraint(s.get("type"), s.get("object"), s.get("keypose"))
            end = EndConstraint(e["object"], e["keypose"])
            return cls(
                start=start,
                end=end,
                nominal_object_poses=dict(d["nominal_object_poses"]),
                name=str(d.get("name", "")),
                symmetries=dict(d.get("symmetries") or {}),
            )
        except (KeyError, AttributeError, TypeError) as exc:
            raise PolicyFileError(f"malformed task file: {type(exc).__name__}: {exc}") from exc
        except InvalidInputError as exc:
            raise PolicyFileError(f"invalid task file: {exc}") from exc

    def save(self, path: str | Path) -> Path:
        """Write ``.json`` (by suffix) or YAML (``.yaml``/``.yml``, default)."""
        p = Path(path)
        if p.suffix == ".json":
            p.write_text(json.dumps(self.to_dict(), indent=2))
        else:
            if p.suffix not in (".yaml", ".yml"):
                p = p.with_suffix(".yaml")
            p.write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))
        return p

    @classmethod
    def load(cls, path: str | Path) -> Task:
        p = Path(path)
        if not p.is_file():
            raise PolicyFileError(f"task file not found: {p}")
        try:
            text = p.read_text()
            d = json.loads(text) if p.suffix == ".json" else yaml.safe_load(text)
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, yaml.YAMLError) as exc:
            raise PolicyFileError(f"cannot read task file {p}: {exc}") from exc
        return cls.from_dict(d)


def task_from_demo(
    demo: Demonstration,
    object_poses: Mapping[str, npt.ArrayLike],
    *,
    end_object: str,
    start_object: str | None = None,
    end_pose: npt.ArrayLike | None = None,
    name: str = "",
    symmetries: Mapping[str, str] | None = None,
) -> Task:
    """Build a :class:`Task` from a demonstration and the object poses at demonstration time.

    Parameters
    ----------
    demo : Demonstration
        3D demonstration (base frame).
    object_poses : mapping name -> (7,)
        ``object2base`` of the objects when the demonstration was recorded.
    end_object : str
        Object whose frame holds the target; the keypose is the demo's final pose in it.
    start_object : str or None
        Object whose frame holds the start (keypose = the demo's first pose in it);
        None: the motion starts at the robot's current pose (``{"type": "robot"}``).
    end_pose : (7,), optional
        Target pose to use instead of the demo's final sample (e.g. the attractor of a
        policy fitted to the demo, when that differs from the last sample).
    name : str
        Task name (default: the demo's name).
    symmetries : mapping name -> group, optional
        Symmetry groups of objects (:attr:`Task.symmetries`); entries of objects this task
        does not use are left out (one mapping can serve every segment of a task).
    """
    if not isinstance(demo, Demonstration):
        raise InvalidInputError(f"Expected a Demonstration, got {type(demo).__name__}")
    poses = {str(k): check_pose(v, name=f"pose of object {k!r}") for k, v in object_poses.items()}
    if end_object not in poses:
        raise InvalidInputError(f"No pose given for the end object {end_object!r}")
    demo_poses = demo.poses
    target = demo_poses[-1] if end_pose is None else check_pose(end_pose, name="end_pose")
    end = EndConstraint(end_object, relative_pose(target, poses[end_object]))
    if start_object is None:
        start = StartConstraint("robot")
    else:
        if start_object not in poses:
            raise InvalidInputError(f"No pose given for the start object {start_object!r}")
        start = StartConstraint(
            "object", start_object, relative_pose(demo_poses[0], poses[start_object])
        )
    used = (end_object,) if start_object is None else (end_object, start_object)
    return Task(
        start=start,
        end=end,
        # a tuple, not a set: a set of strings iterates in a per-process (hash-seeded) order
        nominal_object_poses={k: poses[k] for k in dict.fromkeys(used)},
        name=name or demo.name,
        symmetries={k: g for k, g in parse_symmetries(symmetries).items() if k in used},
    )

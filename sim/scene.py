"""Simulation scenes: typed, validated description of a table, objects and a camera.

A scene file is YAML (``config/scenes/*.yaml``). Every pose and position is expressed in
the robot base frame ``fr3_link0``, which is also the PyBullet world frame of the simulator
(robot base at the origin). Poses are (7,) = (x, y, z, qx, qy, qz, qw) [m], quaternion
scalar last. Lengths [m], masses [kg], colours RGBA in [0, 1].

File format (version 1)::

    version: 1
    name: book_placing
    gravity: [0.0, 0.0, -9.81]          # [m/s^2], optional (default shown)
    table:                               # optional; omit or null for no table
      size: [1.0, 1.4, 0.04]             # full extents x, y, z [m]
      position: [0.45, 0.0, -0.02]       # centre [m]; top at z = 0 here
      color: [0.55, 0.42, 0.3, 1.0]
      friction: 0.8
    objects:                             # optional list
      - name: book                       # [A-Za-z][A-Za-z0-9_]*, unique; used in topic names
        shape: box                       # box | mesh | compound
        size: [0.16, 0.03, 0.22]         # box: full extents [m]
        mass: 0.4                        # [kg]; 0 = static (never moves)
        pose: [0.53, 0.30, 0.11, 0, 0, 0, 1]
        color: [0.2, 0.3, 0.8, 1.0]      # optional
        friction: 0.8                    # optional lateral friction coefficient
      - name: rack
        shape: compound                  # rigid union of boxes in the object frame
        mass: 0.0
        pose: [0.42, -0.25, 0.0, 0, 0, 0, 1]
        parts:
          - {size: [0.2, 0.2, 0.01], pose: [0, 0, 0.005, 0, 0, 0, 1]}
      - name: mug
        shape: mesh
        mesh: meshes/mug.obj             # relative to the YAML file's directory
        mesh_scale: [1.0, 1.0, 1.0]
        texture: meshes/mug.png          # optional
        mass: 0.3
        pose: [...]
    camera:                              # optional; publishes images when enabled
      width: 320                         # [px]
      height: 240
      fx: 307.5                          # [px]; or give fov_y_deg instead of fx/fy/cx/cy
      fy: 307.5
      cx: 159.5                          # principal point [px], OpenCV convention
      cy: 119.5                          # (pixel centres at integer coordinates)
      near: 0.05                         # clipping planes [m]
      far: 4.0
      position: [1.1, 0.0, 0.6]          # either position + look_at (+ up) ...
      look_at: [0.45, 0.0, 0.1]
      up: [0.0, 0.0, 1.0]
      # pose: [x, y, z, qx, qy, qz, qw]  # ... or the optical-frame pose directly
      rate_hz: 10.0                      # [Hz] of simulated time
    tags: ../tags.yaml                   # optional tag config (emp_perception.bodies): every
                                         # object named like one of its tag bodies gets those
                                         # tags drawn on it, plus the base reference tag cube
    demo_gripper: {...}                  # optional tagged handheld demonstration gripper and
                                         # its scripted demonstration: see sim.demonstrator

The camera pose is that of ``camera_color_optical_frame`` (z forward, x right, y down).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import check_pose, quaternion_from_matrix

__all__ = [
    "SceneError",
    "BoxPart",
    "SceneObject",
    "CameraSpec",
    "Scene",
    "SCENE_FILE_VERSION",
    "load_scene",
    "scene_from_dict",
    "default_scenes_dir",
    "resolve_scene_path",
    "empty_scene",
]

SCENE_FILE_VERSION = 1
_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_SHAPES = ("box", "mesh", "compound")
_DEFAULT_COLOR = (0.7, 0.7, 0.7, 1.0)


class SceneError(InvalidInputError):
    """A scene file or scene description is malformed (the message says where)."""


def _readonly(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a.setflags(write=False)
    return a


def _vec(value: Any, n: int, where: str, *, positive: bool = False) -> NDArray[np.float64]:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise SceneError(f"{where}: expected {n} numbers, got {value!r}") from exc
    if arr.shape != (n,):
        raise SceneError(f"{where}: expected {n} numbers, got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise SceneError(f"{where}: expected finite numbers, got {value!r}")
    if positive and np.any(arr <= 0.0):
        raise SceneError(f"{where}: expected positive numbers, got {value!r}")
    return _readonly(arr)


def _pose(value: Any, where: str) -> NDArray[np.float64]:
    try:
        return _readonly(check_pose(value, name=where))
    except InvalidInputError as exc:
        raise SceneError(f"{where}: {exc}") from exc


def _color(value: Any, where: str) -> NDArray[np.float64]:
    c = _vec(value, 4, where)
    if np.any(c < 0.0) or np.any(c > 1.0):
        raise SceneError(f"{where}: RGBA components must lie in [0, 1], got {value!r}")
    return c


def _number(value: Any, where: str, *, minimum: float | None = None, strict: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SceneError(f"{where}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise SceneError(f"{where}: expected a finite number, got {value!r}")
    if minimum is not None and (v < minimum or (strict and v == minimum)):
        op = ">" if strict else ">="
        raise SceneError(f"{where}: expected a number {op} {minimum}, got {value!r}")
    return v


@dataclass(frozen=True)
class BoxPart:
    """One box of a compound object.

    Attributes
    ----------
    size : (3,) full extents [m] along the part's own axes.
    pose : (7,) part frame in the object frame.
    """

    size: NDArray[np.float64]
    pose: NDArray[np.float64]

    def __post_init__(self) -> None:
        object.__setattr__(self, "size", _vec(self.size, 3, "part size", positive=True))
        object.__setattr__(self, "pose", _pose(self.pose, "part pose"))


@dataclass(frozen=True)
class SceneObject:
    """A rigid object of the scene (also used for the table).

    Attributes
    ----------
    name : str
        Unique; a valid ROS name token (used in ``/sim/objects/<name>/pose``).
    shape : {"box", "mesh", "compound"}
    pose : (7,) initial object frame in ``fr3_link0``.
    mass : float
        [kg]; 0 makes the object static (it never moves unless set).
    size : (3,) full extents [m] (box only; zeros otherwise).
    color : (4,) RGBA in [0, 1].
    friction : float
        Lateral friction coefficient.
    parts : tuple of BoxPart (compound only).
    mesh_path, texture_path : Path or None (mesh only); mesh_scale : (3,).
    """

    name: str
    shape: str
    pose: NDArray[np.float64]
    mass: float = 0.0
    size: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    color: NDArray[np.float64] = field(default_factory=lambda: np.array(_DEFAULT_COLOR))
    friction: float = 0.8
    parts: tuple[BoxPart, ...] = ()
    mesh_path: Path | None = None
    mesh_scale: NDArray[np.float64] = field(default_factory=lambda: np.ones(3))
    texture_path: Path | None = None

    def __post_init__(self) -> None:
        where = f"object {self.name!r}"
        if not isinstance(self.name, str) or not _NAME_RE.match(self.name):
            raise SceneError(
                f"object name {self.name!r} is invalid: use letters, digits and '_', "
                "starting with a letter"
            )
        if self.shape not in _SHAPES:
            raise SceneError(f"{where}: shape must be one of {_SHAPES}, got {self.shape!r}")
        object.__setattr__(self, "pose", _pose(self.pose, f"{where} pose"))
        object.__setattr__(self, "mass", _number(self.mass, f"{where} mass", minimum=0.0))
        object.__setattr__(
            self, "friction", _number(self.friction, f"{where} friction", minimum=0.0)
        )
        object.__setattr__(self, "color", _color(self.color, f"{where} color"))
        object.__setattr__(
            self, "mesh_scale", _vec(self.mesh_scale, 3, f"{where} mesh_scale", positive=True)
        )
        if self.shape == "box":
            object.__setattr__(self, "size", _vec(self.size, 3, f"{where} size", positive=True))
        else:
            object.__setattr__(self, "size", _vec(self.size, 3, f"{where} size"))
        if self.shape == "compound":
            if not self.parts or not all(isinstance(p, BoxPart) for p in self.parts):
                raise SceneError(f"{where}: a compound object needs a non-empty list of box parts")
            object.__setattr__(self, "parts", tuple(self.parts))
        if self.shape == "mesh":
            if self.mesh_path is None:
                raise SceneError(f"{where}: a mesh object needs 'mesh' (path to an .obj file)")
            path = Path(self.mesh_path)
            if not path.is_file():
                raise SceneError(f"{where}: mesh file not found: {path}")
            object.__setattr__(self, "mesh_path", path)
        if self.texture_path is not None:
            tex = Path(self.texture_path)
            if not tex.is_file():
                raise SceneError(f"{where}: texture file not found: {tex}")
            object.__setattr__(self, "texture_path", tex)

    @property
    def is_static(self) -> bool:
        """True if the object has zero mass (fixed in the world)."""
        return self.mass == 0.0


@dataclass(frozen=True)
class CameraSpec:
    """A pinhole RGB camera fixed in ``fr3_link0``.

    Attributes
    ----------
    width, height : int [px]
    fx, fy, cx, cy : float [px]
        Intrinsics, OpenCV convention: pixel (u, v) of a point (X, Y, Z) in the optical
        frame is (fx X / Z + cx, fy Y / Z + cy), pixel centres at integer coordinates.
    pose : (7,) ``camera_color_optical_frame`` in ``fr3_link0`` (z forward, x right, y down).
    near, far : float [m] clipping planes.
    rate_hz : float [Hz] of simulated time.
    frame_id : str
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    pose: NDArray[np.float64]
    near: float = 0.05
    far: float = 4.0
    rate_hz: float = 10.0
    frame_id: str = "camera_color_optical_frame"

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 8 <= v <= 4096:
                raise SceneError(f"camera {name}: expected an integer in [8, 4096] px, got {v!r}")
        for name in ("fx", "fy", "rate_hz", "near"):
            object.__setattr__(
                self, name, _number(getattr(self, name), f"camera {name}", minimum=0.0, strict=True)
            )
        for name in ("cx", "cy"):
            object.__setattr__(self, name, _number(getattr(self, name), f"camera {name}"))
        object.__setattr__(
            self, "far", _number(self.far, "camera far", minimum=self.near, strict=True)
        )
        object.__setattr__(self, "pose", _pose(self.pose, "camera pose"))

    @property
    def K(self) -> NDArray[np.float64]:  # noqa: N802 - the standard name
        """(3, 3) intrinsic matrix [px]."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, points_base: npt.ArrayLike) -> NDArray[np.float64]:
        """Pixel coordinates (n, 2) of points (n, 3) given in ``fr3_link0`` [m].

        Points behind the camera give non-finite or meaningless pixels; callers check depth.
        """
        from emp_core.geometry.rotations import matrix_from_quaternion

        pts = np.atleast_2d(np.asarray(points_base, dtype=float))
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise InvalidInputError(f"Expected points with shape (n, 3), got {pts.shape}")
        camera2base_R = matrix_from_quaternion(self.pose[3:])
        p_cam = (pts - self.pose[:3]) @ camera2base_R  # rows: R^T (p - t)
        uv = np.empty((pts.shape[0], 2))
        uv[:, 0] = self.fx * p_cam[:, 0] / p_cam[:, 2] + self.cx
        uv[:, 1] = self.fy * p_cam[:, 1] / p_cam[:, 2] + self.cy
        return uv


@dataclass(frozen=True)
class Scene:
    """A whole scene: gravity, optional table, objects (unique names), optional camera."""

    name: str = "empty"
    gravity: NDArray[np.float64] = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))
    table: SceneObject | None = None
    objects: tuple[SceneObject, ...] = ()
    camera: CameraSpec | None = None
    source: Path | None = None
    tags: Path | None = None
    demo_gripper: Any = None  # sim.demonstrator.DemoGripperSpec

    def __post_init__(self) -> None:
        object.__setattr__(self, "gravity", _vec(self.gravity, 3, "gravity"))
        if self.tags is not None:
            tags = Path(self.tags)
            if not tags.is_file():
                raise SceneError(f"tag config file not found: {tags}")
            object.__setattr__(self, "tags", tags)
        if self.demo_gripper is not None:
            from .demonstrator import DemoGripperSpec

            if not isinstance(self.demo_gripper, DemoGripperSpec):
                raise SceneError("demo_gripper: expected a DemoGripperSpec")
            if self.tags is None:
                raise SceneError("demo_gripper: needs a tag config ('tags') for the cube's tags")
            names = {o.name for o in self.objects} | {"fr3_link0"}
            demo = self.demo_gripper.demonstration
            unknown = [] if demo is None else [f for f in demo.frames if f not in names]
            if unknown:
                raise SceneError(
                    f"demo_gripper demonstration: via-point frames {unknown} are not scene "
                    f"objects (objects: {sorted(names - {'fr3_link0'})})"
                )
        object.__setattr__(self, "objects", tuple(self.objects))
        names = [o.name for o in self.objects]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise SceneError(f"duplicate object names: {dupes}")

    @property
    def object_names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.objects)

    def object(self, name: str) -> SceneObject:
        """The object called ``name`` (``KeyError`` with the known names otherwise)."""
        for o in self.objects:
            if o.name == name:
                return o
        raise KeyError(
            f"no object {name!r} in scene {self.name!r}; objects: {list(self.object_names)}"
        )


def empty_scene() -> Scene:
    """A scene with nothing in it but gravity (no table)."""
    return Scene()


def _optical_quaternion_look_at(
    position: NDArray[np.float64], target: NDArray[np.float64], up: NDArray[np.float64]
) -> NDArray[np.float64]:
    z = target - position
    nz = np.linalg.norm(z)
    if nz < 1e-9:
        raise SceneError("camera: look_at must differ from position")
    z = z / nz
    x = np.cross(z, up)
    nx = np.linalg.norm(x)
    if nx < 1e-6:
        raise SceneError("camera: up must not be parallel to the viewing direction")
    x = x / nx
    y = np.cross(z, x)
    return quaternion_from_matrix(np.column_stack([x, y, z]))


def _check_keys(d: dict, allowed: set[str], where: str) -> None:
    unknown = sorted(set(d) - allowed)
    if unknown:
        raise SceneError(f"{where}: unknown keys {unknown}; allowed: {sorted(allowed)}")


def _camera_from_dict(d: Any) -> CameraSpec:
    if not isinstance(d, dict):
        raise SceneError(f"camera: expected a mapping, got {type(d).__name__}")
    _check_keys(
        d,
        {
            "width",
            "height",
            "fx",
            "fy",
            "cx",
            "cy",
            "fov_y_deg",
            "near",
            "far",
            "position",
            "look_at",
            "up",
            "pose",
            "rate_hz",
            "frame_id",
        },
        "camera",
    )
    width = d.get("width", 320)
    height = d.get("height", 240)
    if (
        isinstance(width, bool)
        or not isinstance(width, int)
        or isinstance(height, bool)
        or not isinstance(height, int)
    ):
        raise SceneError(
            f"camera: width and height must be integers [px], got {width!r}, {height!r}"
        )
    if "fov_y_deg" in d:
        if any(k in d for k in ("fx", "fy", "cx", "cy")):
            raise SceneError("camera: give either fov_y_deg or fx/fy/cx/cy, not both")
        fov = _number(d["fov_y_deg"], "camera fov_y_deg", minimum=0.0, strict=True)
        if fov >= 179.0:
            raise SceneError(f"camera fov_y_deg: expected < 179, got {fov}")
        fy = 0.5 * height / math.tan(math.radians(fov) / 2.0)
        fx, cx, cy = fy, (width - 1) / 2.0, (height - 1) / 2.0
    else:
        missing = [k for k in ("fx", "fy", "cx", "cy") if k not in d]
        if missing:
            raise SceneError(f"camera: missing intrinsics {missing} (or give fov_y_deg)")
        fx, fy, cx, cy = d["fx"], d["fy"], d["cx"], d["cy"]
    if "pose" in d:
        if "position" in d or "look_at" in d:
            raise SceneError("camera: give either pose or position + look_at, not both")
        pose = _pose(d["pose"], "camera pose")
    else:
        if "position" not in d or "look_at" not in d:
            raise SceneError("camera: needs 'pose' or both 'position' and 'look_at'")
        position = _vec(d["position"], 3, "camera position")
        target = _vec(d["look_at"], 3, "camera look_at")
        up = _vec(d.get("up", [0.0, 0.0, 1.0]), 3, "camera up")
        pose = np.concatenate([position, _optical_quaternion_look_at(position, target, up)])
    frame_id = d.get("frame_id", "camera_color_optical_frame")
    if not isinstance(frame_id, str) or not frame_id:
        raise SceneError(f"camera frame_id: expected a non-empty string, got {frame_id!r}")
    return CameraSpec(
        width=width,
        height=height,
        fx=fx,
        fy=fy,
        cx=cx,
        cy=cy,
        pose=pose,
        near=d.get("near", 0.05),
        far=d.get("far", 4.0),
        rate_hz=d.get("rate_hz", 10.0),
        frame_id=frame_id,
    )


def _object_from_dict(
    d: Any, index: int, base_dir: Path, *, where: str | None = None
) -> SceneObject:
    where = where or f"objects[{index}]"
    if not isinstance(d, dict):
        raise SceneError(f"{where}: expected a mapping, got {type(d).__name__}")
    _check_keys(
        d,
        {
            "name",
            "shape",
            "size",
            "mass",
            "pose",
            "position",
            "color",
            "friction",
            "parts",
            "mesh",
            "mesh_scale",
            "texture",
        },
        where,
    )
    name = d.get("name")
    if name is None:
        raise SceneError(f"{where}: missing 'name'")
    where = f"{where} ({name})"
    shape = d.get("shape", "box")
    if "pose" in d and "position" in d:
        raise SceneError(f"{where}: give either pose or position, not both")
    if "pose" in d:
        pose = d["pose"]
    elif "position" in d:
        pose = list(_vec(d["position"], 3, f"{where} position")) + [0.0, 0.0, 0.0, 1.0]
    else:
        raise SceneError(f"{where}: missing 'pose'")
    parts: list[BoxPart] = []
    if shape == "compound":
        raw_parts = d.get("parts")
        if not isinstance(raw_parts, list) or not raw_parts:
            raise SceneError(f"{where}: a compound object needs a non-empty 'parts' list")
        for j, part in enumerate(raw_parts):
            pw = f"{where} parts[{j}]"
            if not isinstance(part, dict):
                raise SceneError(f"{pw}: expected a mapping")
            _check_keys(part, {"size", "pose", "position"}, pw)
            if "size" not in part:
                raise SceneError(f"{pw}: missing 'size'")
            ppose = part.get("pose")
            if ppose is None:
                ppose = list(_vec(part.get("position", [0.0, 0.0, 0.0]), 3, f"{pw} position")) + [
                    0,
                    0,
                    0,
                    1,
                ]
            try:
                parts.append(BoxPart(size=part["size"], pose=ppose))
            except SceneError as exc:
                raise SceneError(f"{pw}: {exc}") from exc
    elif "size" not in d and shape == "box":
        raise SceneError(f"{where}: a box needs 'size' (full extents x, y, z [m])")
    mesh = d.get("mesh")
    texture = d.get("texture")
    return SceneObject(
        name=name,
        shape=shape,
        pose=pose,
        mass=d.get("mass", 0.0),
        size=d.get("size", [0.0, 0.0, 0.0]) if shape == "box" else [0.0, 0.0, 0.0],
        color=d.get("color", list(_DEFAULT_COLOR)),
        friction=d.get("friction", 0.8),
        parts=tuple(parts),
        mesh_path=(base_dir / mesh) if mesh is not None else None,
        mesh_scale=d.get("mesh_scale", [1.0, 1.0, 1.0]),
        texture_path=(base_dir / texture) if texture is not None else None,
    )


def scene_from_dict(data: Any, base_dir: str | Path = ".", *, name: str | None = None) -> Scene:
    """Build a :class:`Scene` from a parsed scene mapping (see the module docstring).

    Parameters
    ----------
    data : dict
        The parsed YAML document.
    base_dir : path
        Directory that relative mesh/texture paths are resolved against.
    name : str, optional
        Scene name if the mapping has none.

    Raises
    ------
    SceneError
        Unknown keys, wrong types, bad poses, missing files, duplicate names...
    """
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise SceneError(f"scene: expected a mapping at the top level, got {type(data).__name__}")
    _check_keys(
        data,
        {"version", "name", "gravity", "table", "objects", "camera", "tags", "demo_gripper"},
        "scene",
    )
    version = data.get("version", SCENE_FILE_VERSION)
    if version != SCENE_FILE_VERSION:
        raise SceneError(
            f"scene: unsupported version {version!r} (supported: {SCENE_FILE_VERSION})"
        )
    base = Path(base_dir)
    table = None
    if data.get("table") is not None:
        t = data["table"]
        if not isinstance(t, dict):
            raise SceneError("table: expected a mapping")
        _check_keys(t, {"size", "position", "color", "friction"}, "table")
        if "size" not in t or "position" not in t:
            raise SceneError("table: needs 'size' and 'position'")
        table = SceneObject(
            name="table",
            shape="box",
            size=t["size"],
            pose=list(_vec(t["position"], 3, "table position")) + [0.0, 0.0, 0.0, 1.0],
            mass=0.0,
            color=t.get("color", [0.55, 0.42, 0.3, 1.0]),
            friction=t.get("friction", 0.8),
        )
    raw_objects = data.get("objects") or []
    if not isinstance(raw_objects, list):
        raise SceneError("objects: expected a list")
    objects = tuple(_object_from_dict(o, i, base) for i, o in enumerate(raw_objects))
    if any(o.name == "table" for o in objects) and table is not None:
        raise SceneError("objects: the name 'table' is reserved for the table")
    camera = _camera_from_dict(data["camera"]) if data.get("camera") is not None else None
    scene_name = data.get("name", name or "scene")
    if not isinstance(scene_name, str):
        raise SceneError(f"scene name: expected a string, got {scene_name!r}")
    tags = data.get("tags")
    if tags is not None and not isinstance(tags, str):
        raise SceneError(f"tags: expected a path to a tag config file, got {tags!r}")
    demo_gripper = None
    if data.get("demo_gripper") is not None:
        from .demonstrator import demo_gripper_from_dict

        demo_gripper = demo_gripper_from_dict(data["demo_gripper"])
    return Scene(
        name=scene_name,
        gravity=data.get("gravity", [0.0, 0.0, -9.81]),
        table=table,
        objects=objects,
        camera=camera,
        tags=(base / tags) if tags is not None else None,
        demo_gripper=demo_gripper,
    )


def load_scene(path: str | Path) -> Scene:
    """Load and validate a scene YAML file.

    Raises
    ------
    SceneError
        File missing, not valid YAML (the message has the line and column), or not a valid scene.
    """
    p = Path(path)
    if not p.is_file():
        raise SceneError(f"scene file not found: {p}")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        loc = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise SceneError(
            f"scene file {p}: invalid YAML{loc}: {getattr(exc, 'problem', exc)}"
        ) from exc
    try:
        scene = scene_from_dict(data, p.parent, name=p.stem)
    except SceneError as exc:
        raise SceneError(f"scene file {p}: {exc}") from exc
    return Scene(
        name=scene.name,
        gravity=scene.gravity,
        table=scene.table,
        objects=scene.objects,
        camera=scene.camera,
        source=p.resolve(),
        tags=scene.tags,
        demo_gripper=scene.demo_gripper,
    )


def default_scenes_dir() -> Path:
    """Directory of the bundled scenes: ``$EMP_SCENES_DIR`` or ``scenes/`` of the bundled
    configuration (:func:`emp_core.config_files.config_dir`: the checkout's ``config/`` or an
    install's ``share/emp_ros/config``)."""
    import os

    from emp_core.config_files import config_file

    env = os.environ.get("EMP_SCENES_DIR")
    if env:
        return Path(env)
    return config_file("scenes")


def resolve_scene_path(scene: str | Path) -> Path:
    """A scene file path from a path or a bundled scene name (``"empty"`` -> ``empty.yaml``).

    Raises
    ------
    SceneError
        Neither an existing file nor the name of a bundled scene.
    """
    s = str(scene)
    p = Path(s)
    if p.suffix in (".yaml", ".yml") or "/" in s:
        if not p.is_file():
            raise SceneError(f"scene file not found: {p}")
        return p
    cand = default_scenes_dir() / f"{s}.yaml"
    if cand.is_file():
        return cand
    known = sorted(q.stem for q in default_scenes_dir().glob("*.yaml"))
    raise SceneError(f"unknown scene {s!r}: not a file and not a bundled scene (bundled: {known})")

"""The typed description of a simulation scene: objects, camera, demonstration gripper.

Frozen value objects, validated in ``__post_init__`` (a :class:`SceneError` names the field);
stored arrays are read-only copies. :mod:`sim.scene` builds them from a scene file.

Every pose and position is expressed in the robot base frame ``fr3_link0``, the PyBullet world
frame of the simulator, unless a via-point names an object frame. Poses are (7,) = (x, y, z,
qx, qy, qz, qw) [m], quaternion scalar last. Lengths [m], masses [kg], colours RGBA in [0, 1].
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
from numpy.typing import NDArray

from emp_core._validate import readonly
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import check_pose
from emp_core.robot.fr3 import BASE_FRAME

__all__ = [
    "SceneError",
    "BoxPart",
    "SceneObject",
    "CameraSpec",
    "DemoNoise",
    "ViaPoint",
    "DemonstrationSpec",
    "DemoGripperSpec",
    "Scene",
    "empty_scene",
    "DEFAULT_COLOR",
    "START_MODES",
    "MAX_DEMO_GRIPPER_WIDTH",
]

_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_SHAPES = ("box", "mesh", "compound")
#: Colour (RGBA) of an object whose entry gives none.
DEFAULT_COLOR = (0.7, 0.7, 0.7, 1.0)
#: How a scripted demonstration starts: on ``sim/demonstrator/start`` or after a delay.
START_MODES = ("trigger", "auto")
MAX_DEMO_GRIPPER_WIDTH = 0.1  # [m]


class SceneError(InvalidInputError):
    """A scene file or scene description is malformed (the message says where)."""


# ============================================================================ field checks
# Shared with the scene file parser (sim.scene): every check raises SceneError naming ``where``.


def scene_vector(value: Any, n: int, where: str, *, positive: bool = False) -> NDArray[np.float64]:
    """A read-only (n,) array of finite numbers (all > 0 with ``positive``)."""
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
    return readonly(arr)


def scene_pose(value: Any, where: str) -> NDArray[np.float64]:
    """A read-only (7,) pose (unit quaternion, scalar last)."""
    try:
        return readonly(check_pose(value, name=where))
    except InvalidInputError as exc:
        raise SceneError(f"{where}: {exc}") from exc


def scene_number(
    value: Any, where: str, *, minimum: float | None = None, strict: bool = False
) -> float:
    """A finite number (not a bool), >= ``minimum`` (> with ``strict``) when given."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SceneError(f"{where}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise SceneError(f"{where}: expected a finite number, got {value!r}")
    if minimum is not None and (v < minimum or (strict and v == minimum)):
        op = ">" if strict else ">="
        raise SceneError(f"{where}: expected a number {op} {minimum}, got {value!r}")
    return v


def _color(value: Any, where: str) -> NDArray[np.float64]:
    c = scene_vector(value, 4, where)
    if np.any(c < 0.0) or np.any(c > 1.0):
        raise SceneError(f"{where}: RGBA components must lie in [0, 1], got {value!r}")
    return c


def _err(where: str, what: str) -> SceneError:
    return SceneError(f"{where}: {what}")


def _in_range(value: Any, where: str, lo: float = 0.0, hi: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise _err(where, f"expected a finite number, got {value!r}")
    v = float(value)
    if not lo <= v <= hi:
        raise _err(where, f"expected a number in [{lo}, {hi}], got {value!r}")
    return v


def _default_tcp2body() -> NDArray[np.float64]:
    # imported here: emp_perception.extract loads scipy.signal (seconds), needed only with a
    # demonstration gripper
    from emp_perception.extract import DEFAULT_TCP2GRIPPER

    return np.array(DEFAULT_TCP2GRIPPER)


# ============================================================================ objects and camera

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
        object.__setattr__(self, "size", scene_vector(self.size, 3, "part size", positive=True))
        object.__setattr__(self, "pose", scene_pose(self.pose, "part pose"))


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
    color: NDArray[np.float64] = field(default_factory=lambda: np.array(DEFAULT_COLOR))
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
        object.__setattr__(self, "pose", scene_pose(self.pose, f"{where} pose"))
        object.__setattr__(self, "mass", scene_number(self.mass, f"{where} mass", minimum=0.0))
        object.__setattr__(
            self, "friction", scene_number(self.friction, f"{where} friction", minimum=0.0)
        )
        object.__setattr__(self, "color", _color(self.color, f"{where} color"))
        object.__setattr__(
            self,
            "mesh_scale",
            scene_vector(self.mesh_scale, 3, f"{where} mesh_scale", positive=True),
        )
        if self.shape == "box":
            size = scene_vector(self.size, 3, f"{where} size", positive=True)
            object.__setattr__(self, "size", size)
        else:
            object.__setattr__(self, "size", scene_vector(self.size, 3, f"{where} size"))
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
                self,
                name,
                scene_number(getattr(self, name), f"camera {name}", minimum=0.0, strict=True),
            )
        for name in ("cx", "cy"):
            object.__setattr__(self, name, scene_number(getattr(self, name), f"camera {name}"))
        object.__setattr__(
            self, "far", scene_number(self.far, "camera far", minimum=self.near, strict=True)
        )
        object.__setattr__(self, "pose", scene_pose(self.pose, "camera pose"))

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


# ============================================================================ demonstration gripper


@dataclass(frozen=True)
class DemoNoise:
    """Human-like deviations of a scripted demonstration (standard deviations unless noted).

    Attributes
    ----------
    tremor_m, tremor_rad : float
        Physiological tremor (6-12 Hz), always on [m], [rad].
    drift_m, drift_rad : float
        Slow wander (0.3-1.5 Hz) while moving, vanishing at via-points [m], [rad].
    bulge_m : float
        Largest sideways bow of a move's path (a human's curved reach), drawn in
        [0.3, 1] x ``bulge_m`` [m] for moves of 0.3 m or more, proportionally less for shorter ones.
    placement_m, placement_rad : float
        Error of each via-point's actual placement [m], [rad] (part of the truth: the
        demonstration really ends there).
    timing : float
        Relative variation of each move's duration (uniform in ``1 +- timing``).
    """

    tremor_m: float = 0.0004
    tremor_rad: float = 0.002
    drift_m: float = 0.002
    drift_rad: float = 0.01
    bulge_m: float = 0.02
    placement_m: float = 0.002
    placement_rad: float = 0.01
    timing: float = 0.1

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            v = _in_range(getattr(self, name), f"noise {name}", 0.0, 1.0)
            object.__setattr__(self, name, v)

    @classmethod
    def none(cls) -> DemoNoise:
        """No noise at all (the script's exact via-points and timing)."""
        return cls(**{name: 0.0 for name in cls.__dataclass_fields__})


@dataclass(frozen=True)
class ViaPoint:
    """One via-point of a scripted demonstration (see the module docstring).

    Attributes
    ----------
    pose : (7,) TCP pose in ``frame``.
    frame : str
        ``fr3_link0`` or the name of a scene object (its initial pose).
    duration_s : float
        Travel time from the previous via-point [s] (> 0 except for the first).
    hold_s : float
        Still time after arriving [s].
    gripper_width : float or None
        Width [m] to move the gripper to during the hold.
    gripper_at_s : float
        When, after arriving [s].
    """

    pose: NDArray[np.float64]
    frame: str = BASE_FRAME
    duration_s: float = 1.0
    hold_s: float = 0.0
    gripper_width: float | None = None
    gripper_at_s: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "pose", scene_pose(self.pose, "via-point pose"))
        if not isinstance(self.frame, str) or not self.frame:
            raise _err("via-point frame", f"expected a frame name, got {self.frame!r}")
        object.__setattr__(
            self, "duration_s", _in_range(self.duration_s, "via-point duration_s", 0.0, 600.0)
        )
        object.__setattr__(self, "hold_s", _in_range(self.hold_s, "via-point hold_s", 0.0, 600.0))
        object.__setattr__(
            self, "gripper_at_s", _in_range(self.gripper_at_s, "via-point gripper_at_s", 0.0, 600.0)
        )
        if self.gripper_width is not None:
            object.__setattr__(
                self,
                "gripper_width",
                _in_range(
                    self.gripper_width, "via-point gripper_width", 0.0, MAX_DEMO_GRIPPER_WIDTH
                ),
            )


@dataclass(frozen=True)
class DemonstrationSpec:
    """A scripted demonstration: via-points, noise, start mode (see the module docstring)."""

    via_points: tuple[ViaPoint, ...]
    noise: DemoNoise = field(default_factory=DemoNoise)
    seed: int = 0
    start: str = "trigger"
    start_delay_s: float = 0.5
    gripper_speed: float = 0.1
    grasp_radius: float = 0.15
    rate_hz: float = 500.0

    def __post_init__(self) -> None:
        vps = tuple(self.via_points)
        if len(vps) < 2 or not all(isinstance(v, ViaPoint) for v in vps):
            raise _err("demonstration", "needs at least two via_points")
        for i, v in enumerate(vps[1:], start=1):
            if v.duration_s <= 0.0:
                raise _err(f"demonstration via_points[{i}]", "duration_s must be > 0")
        object.__setattr__(self, "via_points", vps)
        if self.start not in START_MODES:
            raise _err("demonstration start", f"expected one of {START_MODES}, got {self.start!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise _err("demonstration seed", f"expected an integer, got {self.seed!r}")
        object.__setattr__(
            self,
            "start_delay_s",
            _in_range(self.start_delay_s, "demonstration start_delay_s", 0.0, 3600.0),
        )
        object.__setattr__(
            self,
            "gripper_speed",
            _in_range(self.gripper_speed, "demonstration gripper_speed", 1e-3, 10.0),
        )
        object.__setattr__(
            self,
            "grasp_radius",
            _in_range(self.grasp_radius, "demonstration grasp_radius", 0.0, 10.0),
        )
        object.__setattr__(
            self, "rate_hz", _in_range(self.rate_hz, "demonstration rate_hz", 10.0, 10000.0)
        )

    @property
    def frames(self) -> tuple[str, ...]:
        """Object frames the via-points refer to (without ``fr3_link0``)."""
        return tuple(dict.fromkeys(v.frame for v in self.via_points if v.frame != BASE_FRAME))


@dataclass(frozen=True)
class DemoGripperSpec:
    """The demonstration gripper of a scene.

    Attributes
    ----------
    tag_body : str
        Body of the scene's tag config drawn on the cube.
    tcp2body : (7,)
        TCP frame in the tag-cube (body) frame.
    pose : (7,)
        TCP pose at rest in ``fr3_link0``.
    width : float
        Opening at rest [m].
    demonstration : DemonstrationSpec or None
    """

    tag_body: str = "demo_gripper"
    tcp2body: NDArray[np.float64] = field(default_factory=_default_tcp2body)
    pose: NDArray[np.float64] = field(
        default_factory=lambda: np.array([0.5, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0])
    )
    width: float = 0.08
    demonstration: DemonstrationSpec | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.tag_body, str) or not self.tag_body:
            raise _err("demo_gripper tag_body", f"expected a tag body name, got {self.tag_body!r}")
        object.__setattr__(self, "tcp2body", scene_pose(self.tcp2body, "demo_gripper tcp2body"))
        object.__setattr__(self, "pose", scene_pose(self.pose, "demo_gripper pose"))
        object.__setattr__(
            self, "width", _in_range(self.width, "demo_gripper width", 0.0, MAX_DEMO_GRIPPER_WIDTH)
        )
        if self.demonstration is not None and not isinstance(self.demonstration, DemonstrationSpec):
            raise _err("demo_gripper demonstration", "expected a DemonstrationSpec")


# ============================================================================ the scene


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
    demo_gripper: DemoGripperSpec | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "gravity", scene_vector(self.gravity, 3, "gravity"))
        if self.tags is not None:
            tags = Path(self.tags)
            if not tags.is_file():
                raise SceneError(f"tag config file not found: {tags}")
            object.__setattr__(self, "tags", tags)
        if self.demo_gripper is not None:
            if not isinstance(self.demo_gripper, DemoGripperSpec):
                raise SceneError("demo_gripper: expected a DemoGripperSpec")
            if self.tags is None:
                raise SceneError("demo_gripper: needs a tag config ('tags') for the cube's tags")
            names = {o.name for o in self.objects} | {BASE_FRAME}
            demo = self.demo_gripper.demonstration
            unknown = [] if demo is None else [f for f in demo.frames if f not in names]
            if unknown:
                raise SceneError(
                    f"demo_gripper demonstration: via-point frames {unknown} are not scene "
                    f"objects (objects: {sorted(names - {BASE_FRAME})})"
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

"""Scene files: YAML -> the validated :class:`~sim.scene_model.Scene` (its one parser).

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
    demo_gripper: {...}                  # optional tagged handheld demonstration gripper
                                         # and its scripted demonstration (below)

The camera pose is that of ``camera_color_optical_frame`` (z forward, x right, y down).

The ``demo_gripper`` entry (the gripper and script of :mod:`sim.demonstrator`; needs ``tags``)::

    demo_gripper:
      tag_body: demo_gripper           # body of the tag config drawn on the cube
      tcp2body: [0, 0, -0.11, 0.92388, 0.38268, 0, 0]  # optional (default shown)
      pose: [0.5, 0.2, 0.3, 1, 0, 0, 0]    # TCP pose at rest (before/without a script)
      width: 0.08                      # opening at rest [m]
      demonstration:                   # optional scripted demonstration
        start: trigger                 # trigger (sim/demonstrator/start) | auto
        start_delay_s: 0.5             # auto: sim time before the script starts [s]
        seed: 0
        gripper_speed: 0.1             # width rate [m/s]
        grasp_radius: 0.15             # closing picks up the nearest object within [m]
        noise: {tremor_m: 0.0004, tremor_rad: 0.002, drift_m: 0.002, drift_rad: 0.01,
                bulge_m: 0.02, placement_m: 0.002, placement_rad: 0.01, timing: 0.1}
        via_points:                    # the first one is where the script starts
          - {frame: book, pose: [...], hold_s: 1.0, gripper_width: 0.03, gripper_at_s: 0.3}
          - {pose: [...], duration_s: 1.2}
          - {frame: rack, pose: [...], duration_s: 1.5, hold_s: 1.0,
             gripper_width: 0.08, gripper_at_s: 0.6}

``duration_s`` is the travel time from the previous via-point (ignored for the first),
``hold_s`` the still time after arriving, ``gripper_width`` a width [m] to move to
``gripper_at_s`` after arriving (within the hold).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from emp_core._validate import check_keys
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import quaternion_from_matrix
from emp_core.robot.fr3 import BASE_FRAME

from .scene_model import (
    DEFAULT_COLOR,
    BoxPart,
    CameraSpec,
    DemoGripperSpec,
    DemoNoise,
    DemonstrationSpec,
    Scene,
    SceneError,
    SceneObject,
    ViaPoint,
    empty_scene,
    scene_number,
    scene_pose,
    scene_vector,
)

__all__ = [
    "SceneError",
    "BoxPart",
    "SceneObject",
    "CameraSpec",
    "Scene",
    "SCENE_FILE_VERSION",
    "load_scene",
    "scene_from_dict",
    "demo_gripper_from_dict",
    "default_scenes_dir",
    "resolve_scene_path",
    "empty_scene",
]

SCENE_FILE_VERSION = 1


def _check_keys(d: Any, allowed: set[str], where: str) -> None:
    check_keys(d, allowed, where, error=SceneError)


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
        fov = scene_number(d["fov_y_deg"], "camera fov_y_deg", minimum=0.0, strict=True)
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
        pose = scene_pose(d["pose"], "camera pose")
    else:
        if "position" not in d or "look_at" not in d:
            raise SceneError("camera: needs 'pose' or both 'position' and 'look_at'")
        position = scene_vector(d["position"], 3, "camera position")
        target = scene_vector(d["look_at"], 3, "camera look_at")
        up = scene_vector(d.get("up", [0.0, 0.0, 1.0]), 3, "camera up")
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
        pose = list(scene_vector(d["position"], 3, f"{where} position")) + [0.0, 0.0, 0.0, 1.0]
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
                position = scene_vector(part.get("position", [0.0, 0.0, 0.0]), 3, f"{pw} position")
                ppose = list(position) + [0, 0, 0, 1]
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
        color=d.get("color", list(DEFAULT_COLOR)),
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
            pose=list(scene_vector(t["position"], 3, "table position")) + [0.0, 0.0, 0.0, 1.0],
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


def demo_gripper_from_dict(d: Any, where: str = "demo_gripper") -> DemoGripperSpec:
    """Parse the ``demo_gripper`` entry of a scene file (raises SceneError saying where)."""
    _check_keys(d, {"tag_body", "tcp2body", "pose", "width", "demonstration"}, where)
    demo = None
    if d.get("demonstration") is not None:
        dd = d["demonstration"]
        w = f"{where} demonstration"
        _check_keys(
            dd,
            {
                "start",
                "start_delay_s",
                "seed",
                "gripper_speed",
                "grasp_radius",
                "rate_hz",
                "noise",
                "via_points",
            },
            w,
        )
        noise_d = dd.get("noise") or {}
        _check_keys(noise_d, set(DemoNoise.__dataclass_fields__), f"{w} noise")
        raw = dd.get("via_points")
        if not isinstance(raw, list):
            raise SceneError(f"{w}: needs a list 'via_points'")
        vps = []
        for i, v in enumerate(raw):
            vw = f"{w} via_points[{i}]"
            _check_keys(
                v, {"pose", "frame", "duration_s", "hold_s", "gripper_width", "gripper_at_s"}, vw
            )
            if "pose" not in v:
                raise SceneError(f"{vw}: missing 'pose'")
            try:
                vps.append(
                    ViaPoint(
                        pose=v["pose"],
                        frame=v.get("frame", BASE_FRAME),
                        duration_s=v.get("duration_s", 1.0),
                        hold_s=v.get("hold_s", 0.0),
                        gripper_width=v.get("gripper_width"),
                        gripper_at_s=v.get("gripper_at_s", 0.0),
                    )
                )
            except InvalidInputError as exc:
                raise SceneError(f"{vw}: {exc}") from exc
        kwargs = {
            k: dd[k]
            for k in ("start", "start_delay_s", "seed", "gripper_speed", "grasp_radius", "rate_hz")
            if k in dd
        }
        demo = DemonstrationSpec(via_points=tuple(vps), noise=DemoNoise(**noise_d), **kwargs)
    kwargs = {k: d[k] for k in ("tag_body", "tcp2body", "pose", "width") if k in d}
    return DemoGripperSpec(demonstration=demo, **kwargs)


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

"""Typed configuration of AprilTag bodies: rigid sets of tags with known tag-to-body offsets.

A *tag body* is a rigid object carrying one or more AprilTags (family 36h11): a tracked
object, the demonstration gripper's tag cube, or the robot-base reference tag (the paper's
"pseudo-robot base"). Each tag is known by its id, its size and the transform ``tag2body``
from the tag frame to the body frame.

Tag frame (OpenCV / ``cv2.aruco`` convention): origin at the centre of the tag, ``x`` to the
right and ``y`` up when the tag is read upright, ``z`` out of the printed face (towards a
viewer who can read it). The size [m] is the edge of the tag's black square (8 cells for
36h11, the white quiet zone not included). Corners, in the detector's order, are
``(-s/2, s/2), (s/2, s/2), (s/2, -s/2), (-s/2, -s/2)`` (top-left, top-right, bottom-right,
bottom-left).

File format (YAML, version 1; all poses (7,) = (x, y, z, qx, qy, qz, qw), lengths [m])::

    version: 1
    family: tag36h11
    base_frame: fr3_link0
    base_reference:                 # optional: a tag body fixed at a known pose in the base frame
      body: base_ref
      body2base: [0.1, -0.45, 0.03, 0, 0, 0, 1]
    camera2base: [x, y, z, qx, qy, qz, qw]   # optional fixed extrinsic (optical frame in base)
    bodies:
      - name: book                  # [A-Za-z][A-Za-z0-9_]*; unique
        role: object                # object | gripper | reference
        topic: objects/book/pose    # optional, relative or absolute; default by role
        tags:
          - {id: 0, size: 0.06, tag2body: [0, -0.0155, 0.05, -0.7071068, 0, 0, 0.7071068]}
          - {id: 1, size: 0.06, face: -y, position: [0, -0.0155, -0.05], spin_deg: 0}

A tag is placed either with ``tag2body`` (a pose) or with ``face`` (one of ``+x -x +y -y +z
-z``: the body axis the tag's ``z`` points along) plus ``position`` (tag centre in the body
frame) and an optional ``spin_deg`` about the tag's ``z``. Face orientations: on a side face
(``±x``, ``±y``) the tag's ``y`` is the body's ``+z`` (upright); on ``+z`` the tag axes are
the body's ``x``, ``y``; on ``-z`` they are ``x``, ``-y``.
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

from emp_core._validate import check_keys, readonly
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import check_pose, check_transform, transform_from_pose
from emp_core.robot.fr3 import BASE_FRAME

__all__ = [
    "TagConfigError",
    "TagSpec",
    "TagBody",
    "BaseReference",
    "TagConfig",
    "TAG_CONFIG_VERSION",
    "ROLES",
    "FACES",
    "tag2body_from_face",
    "tag_config_from_dict",
    "load_tag_config",
    "default_tag_config_path",
]

TAG_CONFIG_VERSION = 1
ROLES = ("object", "gripper", "reference")
_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_TOPIC_RE = re.compile(r"^/?[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$")
_MAX_TAG_ID = 586  # tag36h11 has 587 codes


class TagConfigError(InvalidInputError):
    """A tag configuration (file or value) is malformed; the message says where."""


# Rotation columns (tag x, tag y, tag z) expressed in the body frame, per face.
FACES: dict[str, NDArray[np.float64]] = {
    "+x": np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
    "-x": np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
    "+y": np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]),
    "-y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
    "+z": np.eye(3),
    "-z": np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]),
}
for _r in FACES.values():
    _r.setflags(write=False)


def tag2body_from_face(
    face: str, position: npt.ArrayLike, spin_deg: float = 0.0
) -> NDArray[np.float64]:
    """(4, 4) ``tag2body`` of a tag on a body face (see the module docstring).

    Parameters
    ----------
    face : {"+x", "-x", "+y", "-y", "+z", "-z"}
        Body axis along which the tag's ``z`` (out of the printed face) points.
    position : array-like, shape (3,)
        Tag centre in the body frame [m].
    spin_deg : float
        Rotation of the tag about its own ``z`` [deg] (counter-clockwise seen from the front).
    """
    if face not in FACES:
        raise TagConfigError(f"face must be one of {list(FACES)}, got {face!r}")
    p = np.array(position, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise TagConfigError(f"tag position: expected 3 finite numbers, got {position!r}")
    if not math.isfinite(float(spin_deg)):
        raise TagConfigError(f"spin_deg: expected a finite number, got {spin_deg!r}")
    a = math.radians(float(spin_deg))
    c, s = math.cos(a), math.sin(a)
    spin = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    out = np.eye(4)
    out[:3, :3] = FACES[face] @ spin
    out[:3, 3] = p
    return out


@dataclass(frozen=True)
class TagSpec:
    """One tag of a body.

    Attributes
    ----------
    id : int
        Tag id in the 36h11 family, 0..586.
    size : float
        Edge of the black square [m].
    tag2body : (4, 4)
        Transform from the tag frame to the body frame (read-only copy).
    """

    id: int
    size: float
    tag2body: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        if isinstance(self.id, bool) or not isinstance(self.id, int | np.integer):
            raise TagConfigError(f"tag id: expected an integer, got {self.id!r}")
        if not 0 <= int(self.id) <= _MAX_TAG_ID:
            raise TagConfigError(f"tag id: expected 0..{_MAX_TAG_ID} (tag36h11), got {self.id}")
        object.__setattr__(self, "id", int(self.id))
        if isinstance(self.size, bool) or not isinstance(self.size, int | float | np.floating):
            raise TagConfigError(f"tag {self.id} size: expected a number [m], got {self.size!r}")
        if not (math.isfinite(float(self.size)) and 0.0 < float(self.size) <= 2.0):
            raise TagConfigError(f"tag {self.id} size: expected 0 < size <= 2 m, got {self.size!r}")
        object.__setattr__(self, "size", float(self.size))
        try:
            T = check_transform(self.tag2body, name=f"tag {self.id} tag2body")
        except InvalidInputError as exc:
            raise TagConfigError(str(exc)) from exc
        object.__setattr__(self, "tag2body", readonly(T, float))

    @property
    def corners_tag(self) -> NDArray[np.float64]:
        """(4, 3) corners in the tag frame [m], detector order (TL, TR, BR, BL)."""
        h = 0.5 * self.size
        return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])

    @property
    def corners_body(self) -> NDArray[np.float64]:
        """(4, 3) corners in the body frame [m], detector order (TL, TR, BR, BL)."""
        return self.corners_tag @ self.tag2body[:3, :3].T + self.tag2body[:3, 3]


@dataclass(frozen=True)
class TagBody:
    """A rigid body carrying tags.

    Attributes
    ----------
    name : str
        Unique body name (a ROS name token, used in topics).
    tags : tuple of TagSpec
        At least one; ids unique within the body.
    role : {"object", "gripper", "reference"}
    topic : str
        Pose topic, a ROS topic name; relative names (the default: ``objects/<name>/pose`` for
        an object, ``<name>/pose`` for a gripper or reference) resolve in the tracker node's
        namespace, so ``__ns:=/arm`` moves them with the rest of the graph.
    """

    name: str
    tags: tuple[TagSpec, ...]
    role: str = "object"
    topic: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME_RE.match(self.name):
            raise TagConfigError(
                f"body name {self.name!r} is invalid: use letters, digits and '_', starting with a letter"
            )
        tags = tuple(self.tags)
        if not tags or not all(isinstance(t, TagSpec) for t in tags):
            raise TagConfigError(f"body {self.name!r}: needs a non-empty sequence of TagSpec")
        ids = [t.id for t in tags]
        dupes = sorted({i for i in ids if ids.count(i) > 1})
        if dupes:
            raise TagConfigError(f"body {self.name!r}: duplicate tag ids {dupes}")
        object.__setattr__(self, "tags", tags)
        if self.role not in ROLES:
            raise TagConfigError(
                f"body {self.name!r}: role must be one of {ROLES}, got {self.role!r}"
            )
        topic = self.topic or self.default_topic(self.name, self.role)
        if not isinstance(topic, str) or not _TOPIC_RE.match(topic):
            raise TagConfigError(
                f"body {self.name!r}: topic must be a ROS topic name (tokens of letters, digits "
                f"and '_' separated by '/', optionally starting with '/'), got {topic!r}"
            )
        object.__setattr__(self, "topic", topic)

    @staticmethod
    def default_topic(name: str, role: str) -> str:
        """``objects/<name>/pose`` for objects, ``<name>/pose`` otherwise (relative names)."""
        return f"objects/{name}/pose" if role == "object" else f"{name}/pose"

    @property
    def tag_ids(self) -> tuple[int, ...]:
        return tuple(t.id for t in self.tags)

    def tag(self, tag_id: int) -> TagSpec:
        """The tag with id ``tag_id`` (``KeyError`` otherwise)."""
        for t in self.tags:
            if t.id == tag_id:
                return t
        raise KeyError(f"body {self.name!r} has no tag {tag_id}; tags: {list(self.tag_ids)}")


@dataclass(frozen=True)
class BaseReference:
    """A tag body fixed at a known pose in the base frame.

    Attributes
    ----------
    body : str
        Name of the reference tag body.
    body2base : (4, 4)
        Its frame in the base frame (read-only copy).
    """

    body: str
    body2base: NDArray[np.float64]

    def __post_init__(self) -> None:
        try:
            T = check_transform(self.body2base, name="base_reference body2base")
        except InvalidInputError as exc:
            raise TagConfigError(str(exc)) from exc
        object.__setattr__(self, "body2base", readonly(T, float))


@dataclass(frozen=True)
class TagConfig:
    """All tag bodies of a set-up and how camera poses reach the base frame.

    Attributes
    ----------
    bodies : tuple of TagBody
        Unique names; tag ids unique across all bodies.
    family : str
        Only ``"tag36h11"``.
    base_frame : str
        Frame the tracker publishes in (``fr3_link0``).
    base_reference : BaseReference or None
        The reference body fixed in the base frame (its role must be ``"reference"``).
    camera2base : (4, 4) or None
        A fixed camera extrinsic (optical frame in the base frame), the alternative to the
        reference body.
    source : Path or None
        File it was loaded from.
    """

    bodies: tuple[TagBody, ...]
    family: str = "tag36h11"
    base_frame: str = BASE_FRAME
    base_reference: BaseReference | None = None
    camera2base: NDArray[np.float64] | None = None
    source: Path | None = None

    def __post_init__(self) -> None:
        bodies = tuple(self.bodies)
        if not all(isinstance(b, TagBody) for b in bodies):
            raise TagConfigError("bodies: expected a sequence of TagBody")
        object.__setattr__(self, "bodies", bodies)
        if self.family != "tag36h11":
            raise TagConfigError(f"family: only 'tag36h11' is supported, got {self.family!r}")
        if not isinstance(self.base_frame, str) or not self.base_frame:
            raise TagConfigError(
                f"base_frame: expected a non-empty string, got {self.base_frame!r}"
            )
        names = [b.name for b in bodies]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise TagConfigError(f"duplicate body names: {dupes}")
        owner: dict[int, str] = {}
        for b in bodies:
            for t in b.tags:
                if t.id in owner:
                    raise TagConfigError(
                        f"tag id {t.id} is used by both {owner[t.id]!r} and {b.name!r}"
                    )
                owner[t.id] = b.name
        topics = [b.topic for b in bodies]
        dupes = sorted({t for t in topics if topics.count(t) > 1})
        if dupes:
            raise TagConfigError(f"duplicate body topics: {dupes}")
        if self.base_reference is not None:
            if self.base_reference.body not in names:
                raise TagConfigError(
                    f"base_reference: unknown body {self.base_reference.body!r}; bodies: {names}"
                )
            if self.body(self.base_reference.body).role != "reference":
                raise TagConfigError(
                    f"base_reference: body {self.base_reference.body!r} must have role 'reference'"
                )
        if self.camera2base is not None:
            try:
                T = check_transform(self.camera2base, name="camera2base")
            except InvalidInputError as exc:
                raise TagConfigError(str(exc)) from exc
            object.__setattr__(self, "camera2base", readonly(T, float))

    @property
    def body_names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.bodies)

    def body(self, name: str) -> TagBody:
        """The body called ``name`` (``KeyError`` with the known names otherwise)."""
        for b in self.bodies:
            if b.name == name:
                return b
        raise KeyError(f"no tag body {name!r}; bodies: {list(self.body_names)}")

    def bodies_with_role(self, role: str) -> tuple[TagBody, ...]:
        return tuple(b for b in self.bodies if b.role == role)

    def owner_of(self) -> dict[int, tuple[str, TagSpec]]:
        """Map tag id -> (body name, TagSpec)."""
        return {t.id: (b.name, t) for b in self.bodies for t in b.tags}


# ---------------------------------------------------------------------------- loading


def _pose_T(value: Any, where: str) -> NDArray[np.float64]:
    try:
        return transform_from_pose(check_pose(value, name=where))
    except InvalidInputError as exc:
        raise TagConfigError(f"{where}: {exc}") from exc


def _tag_from_dict(d: Any, where: str) -> TagSpec:
    if not isinstance(d, dict):
        raise TagConfigError(f"{where}: expected a mapping, got {type(d).__name__}")
    check_keys(
        d,
        {"id", "size", "tag2body", "face", "position", "spin_deg"},
        where,
        error=TagConfigError,
    )
    for key in ("id", "size"):
        if key not in d:
            raise TagConfigError(f"{where}: missing {key!r}")
    if "tag2body" in d:
        if any(k in d for k in ("face", "position", "spin_deg")):
            raise TagConfigError(f"{where}: give either tag2body or face + position, not both")
        T = _pose_T(d["tag2body"], f"{where} tag2body")
    elif "face" in d:
        if "position" not in d:
            raise TagConfigError(f"{where}: 'face' needs 'position' (tag centre in the body frame)")
        try:
            T = tag2body_from_face(d["face"], d["position"], d.get("spin_deg", 0.0))
        except (TagConfigError, TypeError, ValueError) as exc:
            raise TagConfigError(f"{where}: {exc}") from exc
    else:
        raise TagConfigError(f"{where}: needs 'tag2body' or 'face' + 'position'")
    try:
        return TagSpec(id=d["id"], size=d["size"], tag2body=T)
    except TagConfigError as exc:
        raise TagConfigError(f"{where}: {exc}") from exc


def tag_config_from_dict(data: Any) -> TagConfig:
    """Build a :class:`TagConfig` from a parsed mapping (see the module docstring).

    Raises
    ------
    TagConfigError
        Unknown keys, wrong types, bad poses, duplicate names or tag ids...
    """
    if not isinstance(data, dict):
        raise TagConfigError(
            f"tag config: expected a mapping at the top level, got {type(data).__name__}"
        )
    check_keys(
        data,
        {"version", "family", "base_frame", "base_reference", "camera2base", "bodies"},
        "tag config",
        error=TagConfigError,
    )
    version = data.get("version", TAG_CONFIG_VERSION)
    if version != TAG_CONFIG_VERSION:
        raise TagConfigError(
            f"tag config: unsupported version {version!r} (supported: {TAG_CONFIG_VERSION})"
        )
    raw = data.get("bodies")
    if not isinstance(raw, list) or not raw:
        raise TagConfigError("bodies: expected a non-empty list")
    bodies = []
    for i, b in enumerate(raw):
        where = f"bodies[{i}]"
        if not isinstance(b, dict):
            raise TagConfigError(f"{where}: expected a mapping")
        check_keys(b, {"name", "role", "topic", "tags"}, where, error=TagConfigError)
        if "name" not in b:
            raise TagConfigError(f"{where}: missing 'name'")
        where = f"{where} ({b['name']})"
        tags = b.get("tags")
        if not isinstance(tags, list) or not tags:
            raise TagConfigError(f"{where}: 'tags' must be a non-empty list")
        specs = tuple(_tag_from_dict(t, f"{where} tags[{j}]") for j, t in enumerate(tags))
        try:
            bodies.append(
                TagBody(
                    name=b["name"],
                    tags=specs,
                    role=b.get("role", "object"),
                    topic=b.get("topic", "") or "",
                )
            )
        except TagConfigError as exc:
            raise TagConfigError(f"{where}: {exc}") from exc
    ref = None
    if data.get("base_reference") is not None:
        r = data["base_reference"]
        if not isinstance(r, dict):
            raise TagConfigError("base_reference: expected a mapping")
        check_keys(r, {"body", "body2base"}, "base_reference", error=TagConfigError)
        if "body" not in r or "body2base" not in r:
            raise TagConfigError("base_reference: needs 'body' and 'body2base'")
        ref = BaseReference(
            body=r["body"], body2base=_pose_T(r["body2base"], "base_reference body2base")
        )
    cam = None
    if data.get("camera2base") is not None:
        cam = _pose_T(data["camera2base"], "camera2base")
    return TagConfig(
        bodies=tuple(bodies),
        family=data.get("family", "tag36h11"),
        base_frame=data.get("base_frame", BASE_FRAME),
        base_reference=ref,
        camera2base=cam,
    )


def load_tag_config(path: str | Path) -> TagConfig:
    """Load and validate a tag configuration YAML file.

    Raises
    ------
    TagConfigError
        File missing, invalid YAML (with line and column), or an invalid configuration.
    """
    p = Path(path)
    if not p.is_file():
        raise TagConfigError(f"tag config file not found: {p}")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        loc = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise TagConfigError(
            f"tag config file {p}: invalid YAML{loc}: {getattr(exc, 'problem', exc)}"
        ) from exc
    try:
        cfg = tag_config_from_dict(data)
    except TagConfigError as exc:
        raise TagConfigError(f"tag config file {p}: {exc}") from exc
    return TagConfig(
        bodies=cfg.bodies,
        family=cfg.family,
        base_frame=cfg.base_frame,
        base_reference=cfg.base_reference,
        camera2base=cfg.camera2base,
        source=p.resolve(),
    )


def default_tag_config_path() -> Path:
    """``$EMP_TAG_CONFIG`` or the bundled ``tags.yaml`` (:func:`emp_core.config_files.config_dir`:
    the checkout's ``config/`` or an install's ``share/emp_ros/config``)."""
    import os

    from emp_core.config_files import config_file

    env = os.environ.get("EMP_TAG_CONFIG")
    if env:
        return Path(env)
    return config_file("tags.yaml")
